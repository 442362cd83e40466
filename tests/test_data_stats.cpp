// Dataset statistics on a tiny hand-made dataset: a right hand sunk 3 cm into the cube for some
// frames and far away for others, a "held" span over far frames (slip), a wrong contact flag.
#include <gtest/gtest.h>
#include <torch/torch.h>
#include <nlohmann/json.hpp>

#include <filesystem>

#include "hoi/data/dataset.h"
#include "hoi/measure/stats.h"
#include "hoi/objects/library.h"
#include "test_support.h"

namespace fs = std::filesystem;
using namespace hoi::data;
using namespace hoi::measure;
using hoi::test_support::message_of;
using hoi::test_support::webxr;

namespace {

std::string temp_dir(const std::string& name) { return hoi::test_support::scratch_dir("data_stats", name).string(); }

// Canonical palm (-y) to world -z: +90 degrees about x.
torch::Tensor palm_down() { return torch::tensor({1.f, 0.f, 0.f, 0.f, 0.f, -1.f, 0.f, 1.f, 0.f}).view({3, 3}); }

// The wrist that puts the palm-down right hand's lowest vertex at (0, 0, z).
torch::Tensor wrist_with_lowest_vertex_at(float z) {
  auto v = torch::matmul(webxr(Side::kRight).template_vertices(), palm_down().t());  // [V,3]
  return torch::tensor({0.f, 0.f, z}) - v[v.select(1, 2).argmin()];
}

// T frames of the cube at rest, the left hand 1 m away, the right hand palm down with its lowest
// vertex at the cube's centre (3 cm deep) in frames [0, sunk) and 0.5 m away afterwards.
HoiSequence cube_sequence(int64_t T, int64_t sunk, const std::string& object = "cube") {
  auto eye = torch::eye(3).expand({T, 16, 3, 3}).clone();
  auto rrot = eye.clone();
  rrot.select(1, 0).copy_(palm_down().expand({T, 3, 3}));
  auto rtrans = torch::tensor({0.5f, 0.5f, 0.5f}).repeat({T, 1});
  if (sunk > 0) rtrans.narrow(0, 0, sunk).copy_(wrist_with_lowest_vertex_at(0.03f).expand({sunk, 3}));
  auto ltrans = torch::ones({T, 3});
  auto ct = torch::tensor({0.f, 0.f, 0.03f}).repeat({T, 1});  // the 6 cm cube rests on z = 0
  return HoiSequence::from_components(eye, ltrans, rrot, rtrans, torch::zeros({T}), torch::eye(3).expand({T, 3, 3}), ct,
                                      object);
}

nlohmann::json held(int64_t start, int64_t end) {
  nlohmann::json span = nlohmann::json::object();
  span["start"] = start;
  span["end"] = end;
  span["hands"] = nlohmann::json::array({"right"});
  return nlohmann::json::array({span});
}

// train_a: 10 frames, sunk in 0-3, held 2-8 (slips in 4-7); val_b: 6 far frames flagged as contact.
std::string tiny_dataset() {
  const std::string dir = temp_dir("tiny");
  DatasetWriter w(dir);
  SequenceInfo a;
  a.id = "train_a";
  a.split = "train";
  a.captions = {"The right hand picks up the cube.", "A right hand lifts the cube."};
  a.actions = {{"grasp", {"right"}, 0, 4}, {"lift", {"right"}, 4, 10}};
  a.contact_right = true;
  a.extra["held"] = held(2, 8);
  w.add(a, cube_sequence(10, 4));
  SequenceInfo b;
  b.id = "val_b";
  b.split = "val";
  b.captions = {"Both hands wave near the cube."};
  b.actions = {{"grasp", {"right"}, 0, 6}};
  b.contact_right = true;  // wrong: the hands never come near
  w.add(b, cube_sequence(6, 0));
  w.finish();
  return dir;
}

}  // namespace

TEST(CaptionWords, LowerCasedDistinctWords) {
  auto w = caption_words({"The right hand picks up the mug.", "A right hand lifts the mug", "It's the MUG!"});
  EXPECT_EQ(w, (std::vector<std::string>{"a", "hand", "it's", "lifts", "mug", "picks", "right", "the", "up"}));
}

TEST(HeldSpans, ParsedAndCheckedAgainstTheSequence) {
  SequenceInfo info;
  info.id = "s1";
  info.n_frames = 10;
  EXPECT_TRUE(held_spans(info).empty());
  info.extra["held"] = held(2, 8);
  auto spans = held_spans(info);
  ASSERT_EQ(spans.size(), 1u);
  EXPECT_EQ(spans[0].start, 2);
  EXPECT_EQ(spans[0].end, 8);
  EXPECT_EQ(spans[0].hands, std::vector<std::string>{"right"});
  info.extra["held"] = held(4, 12);
  auto msg = message_of([&] { held_spans(info); });
  EXPECT_NE(msg.find("sequence 's1': field 'held' entry held[0] spans frames [4, 12)"), std::string::npos) << msg;
  info.extra["held"] = "yes";
  msg = message_of([&] { held_spans(info); });
  EXPECT_NE(msg.find("must be an array"), std::string::npos) << msg;
}

TEST(DatasetStats, TinyDataset) {
  REQUIRE_WEBXR_ASSETS();
  auto d = Dataset::open(tiny_dataset(), {"cube"});
  hoi::objects::ObjectLibrary lib;
  StatsOptions opt;
  opt.iv_frames = 2;
  opt.workers = 2;
  size_t measured = 0;
  opt.progress = [&](const std::string& pass, size_t done, size_t total) {
    if (pass == "measure") {
      EXPECT_EQ(total, 2u);
      measured = std::max(measured, done);
    }
  };
  auto s = dataset_stats(d, webxr(Side::kLeft), webxr(Side::kRight), lib, opt);
  EXPECT_EQ(measured, 2u);

  EXPECT_EQ(s.all.sequences, 2);
  EXPECT_EQ(s.all.frames, 16);
  EXPECT_EQ(s.all.min_frames, 6);
  EXPECT_EQ(s.all.max_frames, 10);
  EXPECT_EQ(s.all.length_histogram[0], 2);
  EXPECT_EQ(s.all.actions, (std::map<std::string, int64_t>{{"grasp", 2}, {"lift", 1}}));
  EXPECT_EQ(s.all.objects, (std::map<std::string, int64_t>{{"cube", 2}}));
  EXPECT_EQ(s.all.vocabulary, 12);  // the right hand picks up cube a lifts + both hands wave near
  EXPECT_EQ(s.all.captions, 3);
  ASSERT_EQ(s.splits.size(), 2u);
  EXPECT_EQ(s.splits.at("train").vocabulary, 8);
  EXPECT_EQ(s.splits.at("val").vocabulary, 6);
  EXPECT_EQ(s.splits.at("val").frames, 6);

  // 4 of 32 hand-frames sunk 30 mm deep.
  EXPECT_NEAR(s.all.penetration_max_mm, 30.0, 0.5);
  EXPECT_NEAR(s.all.penetration_mean_mm, 30.0 * 4 / 32, 0.1);
  EXPECT_NEAR(s.all.penetration_p99_mm, 30.0, 0.5);
  EXPECT_EQ(s.all.penetration_max_at.id, "train_a");
  EXPECT_EQ(s.all.penetration_max_at.hand, "right");
  EXPECT_LT(s.all.penetration_max_at.frame, 4);
  EXPECT_EQ(s.splits.at("val").penetration_max_mm, 0.0);

  EXPECT_EQ(s.all.iv_candidates, 4);
  EXPECT_EQ(s.all.iv_evaluated, 2);
  EXPECT_GT(s.all.iv_mean_cm3, 0.5);
  EXPECT_LT(s.all.iv_max_cm3, 108.0);  // the 6 x 6 x 3 cm the hand sank into
  EXPECT_EQ(s.all.iv_max_at.id, "train_a");
  EXPECT_EQ(s.splits.at("val").iv_evaluated, 0);

  EXPECT_DOUBLE_EQ(s.all.contact_ratio(Side::kRight), 4.0 / 16);
  EXPECT_DOUBLE_EQ(s.splits.at("train").contact_ratio(Side::kRight), 0.4);
  EXPECT_DOUBLE_EQ(s.all.contact_ratio(Side::kLeft), 0.0);

  EXPECT_EQ(s.all.held_frames, 6);
  EXPECT_EQ(s.all.slip_frames, 4);  // frames 4-7: held, both hands far
  EXPECT_EQ(s.all.slip_sequences, 1);

  EXPECT_EQ(s.all.contact_flag_disagreements[0], 0);
  EXPECT_EQ(s.all.contact_flag_disagreements[1], 1);
  EXPECT_EQ(s.all.contact_flag_examples, std::vector<std::string>{"val_b"});

  auto j = to_json(s);
  EXPECT_EQ(j["all"]["held"]["slip_frames"], 4);
  EXPECT_EQ(j["splits"]["train"]["sequences"], 1);
  EXPECT_EQ(j["all"]["length_histogram"].size(), size_t(kLengthBins));
  EXPECT_TRUE(j["all"]["length_histogram"].back()["to"].is_null());
  EXPECT_EQ(j["all"]["penetration_mm"]["max_at"]["id"], "train_a");
}

TEST(DatasetStats, ObjectOutsideTheLibraryNamed) {
  REQUIRE_WEBXR_ASSETS();
  const std::string dir = temp_dir("foreign");
  {
    DatasetWriter w(dir);
    w.add_object("clay", {{"points", torch::zeros({4, 3})}});
    SequenceInfo a;
    a.id = "train_clay";
    a.split = "train";
    a.captions = {"A hand holds clay."};
    w.add(a, cube_sequence(3, 0, "clay"));
    w.finish();
  }
  hoi::objects::ObjectLibrary lib;
  auto msg = message_of([&] { dataset_stats(Dataset::open(dir), webxr(Side::kLeft), webxr(Side::kRight), lib); });
  EXPECT_NE(msg.find("'train_clay' is of object 'clay'"), std::string::npos) << msg;
}
