// HOI frame layout, conversions, sequence files and dataset folders, with each validation error.
#include <gtest/gtest.h>
#include <torch/torch.h>

#include <filesystem>
#include <fstream>

#include "hoi/core/error.h"
#include "hoi/core/files.h"
#include "hoi/data/dataset.h"
#include "hoi/data/hoi_sequence.h"
#include "hoi/geometry/rotation.h"
#include "hoi/io/safetensors.h"
#include "test_support.h"

namespace fs = std::filesystem;
using namespace hoi::data;

using hoi::test_support::message_of;

namespace {

std::string temp_dir(const std::string& name) { return hoi::test_support::scratch_dir("data", name).string(); }

torch::Tensor random_rotations(std::vector<int64_t> shape) {
  shape.push_back(3);
  return hoi::geometry::axis_angle_to_matrix(torch::randn(shape) * 0.8);
}

HoiSequence random_sequence(int64_t T, const std::string& object = "mug") {
  torch::manual_seed(T);
  return HoiSequence::from_components(random_rotations({T, 16}), torch::randn({T, 3}), random_rotations({T, 16}),
                                      torch::randn({T, 3}), torch::rand({T}), random_rotations({T}),
                                      torch::randn({T, 3}) + 1.0, object);
}

SequenceInfo info_for(const std::string& id, const std::string& split = "train") {
  SequenceInfo info;
  info.id = id;
  info.split = split;
  info.captions = {"The right hand picks up the mug.", "A right hand lifts the mug."};
  info.actions = {{"grasp", {"right"}, 0, 5}, {"lift", {"right"}, 5, 10}};
  info.contact_right = true;
  return info;
}

}  // namespace

TEST(HoiLayout, OffsetsMatchDesign) {
  EXPECT_EQ(layout::kHandDim, 99);
  EXPECT_EQ(layout::kFrameDim, 208);
  EXPECT_EQ(layout::kRight, 99);
  EXPECT_EQ(layout::kObject, 198);
  HoiSequence s;
  s.frames = torch::arange(208, torch::kFloat32).unsqueeze(0);  // one frame, value = column
  EXPECT_EQ(s.hand_rot6d(Side::kLeft)[0][1][0].item<float>(), 6.f);
  EXPECT_EQ(s.hand_translation(Side::kLeft)[0][0].item<float>(), 96.f);
  EXPECT_EQ(s.hand_rot6d(Side::kRight)[0][0][0].item<float>(), 99.f);
  EXPECT_EQ(s.hand_translation(Side::kRight)[0][2].item<float>(), 197.f);
  EXPECT_EQ(s.object_articulation()[0].item<float>(), 198.f);
  EXPECT_EQ(s.object_rot6d()[0][0].item<float>(), 199.f);
  EXPECT_EQ(s.object_translation()[0][0].item<float>(), 205.f);
}

TEST(HoiSequence, ComponentsRoundTripThroughMatrices) {
  torch::manual_seed(1);
  const int64_t T = 12;
  auto lr = random_rotations({T, 16}), rr = random_rotations({T, 16}), orot = random_rotations({T});
  auto lt = torch::randn({T, 3}), rt = torch::randn({T, 3}), ot = torch::randn({T, 3}), ang = torch::rand({T});
  auto s = HoiSequence::from_components(lr, lt, rr, rt, ang, orot, ot, "mug");
  EXPECT_EQ(s.frames.sizes(), (std::vector<int64_t>{T, 208}));
  EXPECT_LT((s.hand_rotations(Side::kLeft) - lr).abs().max().item<float>(), 1e-5);
  EXPECT_LT((s.hand_rotations(Side::kRight) - rr).abs().max().item<float>(), 1e-5);
  EXPECT_LT((s.object_rotation() - orot).abs().max().item<float>(), 1e-5);
  EXPECT_LT((s.object_articulation() - ang).abs().max().item<float>(), 1e-6);
  // Translations are relative to the first-frame object position.
  EXPECT_LT(s.object_translation()[0].abs().max().item<float>(), 1e-7);
  EXPECT_LT((s.hand_translation(Side::kLeft) + s.origin - lt).abs().max().item<float>(), 1e-5);
  EXPECT_LT((s.origin - ot[0]).abs().max().item<float>(), 1e-7);
}

TEST(HoiSequence, FromComponentsRejectsWrongShapes) {
  auto r = random_rotations({4, 16});
  std::string msg = message_of([&] {
    HoiSequence::from_components(r, torch::zeros({4, 3}), r, torch::zeros({4, 2}), torch::zeros({4}),
                                 random_rotations({4}), torch::zeros({4, 3}), "mug");
  });
  EXPECT_NE(msg.find("right_trans"), std::string::npos) << msg;
  EXPECT_NE(msg.find("[4,3]"), std::string::npos) << msg;
}

TEST(HoiSequence, ValidationErrors) {
  auto s = random_sequence(6);
  EXPECT_NO_THROW(s.validate("ok"));
  auto nan = s;
  nan.frames = s.frames.clone();
  nan.frames[3][100] = std::numeric_limits<float>::quiet_NaN();
  std::string msg = message_of([&] { nan.validate("seq.safetensors"); });
  EXPECT_NE(msg.find("frame 3, column 100"), std::string::npos) << msg;
  auto wide = s;
  wide.frames = torch::zeros({6, 207});
  EXPECT_NE(message_of([&] { wide.validate("w"); }).find("207 values per frame"), std::string::npos);
  auto degenerate = s;
  degenerate.frames = s.frames.clone();
  degenerate.frames.narrow(1, layout::kObject + 1, 6).zero_();
  EXPECT_NE(message_of([&] { degenerate.validate("d"); }).find("object has a degenerate 6D"), std::string::npos);
}

TEST(HoiSequence, ResampleHalvesFramesAndKeepsEndpoints) {
  auto s = random_sequence(21);
  s.fps = 40.0;
  auto r = s.resampled(20.0);
  EXPECT_EQ(r.n_frames(), 11);
  EXPECT_EQ(r.fps, 20.0);
  EXPECT_LT((r.frames[0] - s.frames[0]).abs().max().item<float>(), 1e-5);
  EXPECT_LT((r.frames[10] - s.frames[20]).abs().max().item<float>(), 1e-5);
  EXPECT_LT((r.frames[5] - s.frames[10]).abs().max().item<float>(), 1e-5);
}

TEST(HoiSequence, FileRoundTrip) {
  auto s = random_sequence(9, "bunny");
  std::string path = temp_dir("seqfile") + "/a.safetensors";
  save_sequence(path, s, "a");
  auto r = load_sequence(path);
  EXPECT_TRUE(torch::equal(r.frames, s.frames));
  EXPECT_TRUE(torch::equal(r.origin, s.origin));
  EXPECT_EQ(r.object, "bunny");
  EXPECT_DOUBLE_EQ(r.fps, 20.0);
}

TEST(Dataset, RoundTripAndSplits) {
  std::string dir = temp_dir("roundtrip");
  {
    DatasetWriter w(dir);
    w.add_object("mug", {{"points", torch::rand({1024, 3})}});
    w.add(info_for("train_000"), random_sequence(10));
    w.add(info_for("test_000", "test"), random_sequence(14));
    w.finish();
  }
  auto d = Dataset::open(dir);
  ASSERT_EQ(d.sequences().size(), 2u);
  EXPECT_EQ(d.split("test").size(), 1u);
  const auto& info = d.info("test_000");
  EXPECT_EQ(info.n_frames, 14);
  EXPECT_EQ(info.object, "mug");
  ASSERT_EQ(info.actions.size(), 2u);
  EXPECT_EQ(info.actions[1].name, "lift");
  EXPECT_EQ(info.actions[1].start, 5);
  EXPECT_TRUE(info.contact_right);
  EXPECT_FALSE(info.contact_left);
  EXPECT_TRUE(torch::equal(d.load("test_000").frames, random_sequence(14).frames));
  EXPECT_EQ(d.validate_all(), 2u);
  EXPECT_EQ(d.stored_objects(), std::set<std::string>{"mug"});
}

TEST(Dataset, UnknownObjectNamed) {
  std::string dir = temp_dir("unknown");
  DatasetWriter w(dir);
  w.add(info_for("a"), random_sequence(10, "spaceship"));
  w.finish();
  std::string msg = message_of([&] { Dataset::open(dir, {"mug", "bunny"}); });
  EXPECT_NE(msg.find("unknown object 'spaceship'"), std::string::npos) << msg;
  EXPECT_NE(msg.find("manifest.jsonl:1"), std::string::npos) << msg;
  EXPECT_NO_THROW(Dataset::open(dir, {"spaceship"}));
}

TEST(Dataset, WriterRefusesAnEmptyFolderPath) {
  // An empty path would put manifest.jsonl and seq/ into the working folder.
  const auto before = std::filesystem::exists("seq");
  std::string msg = message_of([&] { DatasetWriter w(""); });
  EXPECT_NE(msg.find("dataset folder to write is empty"), std::string::npos) << msg;
  EXPECT_EQ(std::filesystem::exists("seq"), before);
}

TEST(Dataset, FrameCountMismatchNamed) {
  std::string dir = temp_dir("mismatch");
  DatasetWriter w(dir);
  w.add(info_for("a"), random_sequence(10));
  w.finish();
  save_sequence(dir + "/seq/a.safetensors", random_sequence(12), "a");
  auto d = Dataset::open(dir, {"mug"});
  std::string msg = message_of([&] { d.load("a"); });
  EXPECT_NE(msg.find("12 frames but manifest.jsonl says 10"), std::string::npos) << msg;
}

TEST(Dataset, ManifestErrorsNameLineAndField) {
  std::string dir = temp_dir("badmanifest");
  auto write = [&](const std::string& text) { std::ofstream(dir + "/manifest.jsonl") << text; };
  auto good = to_json(info_for("a"));
  good["object"] = "mug";
  good["n_frames"] = 10;
  write(good.dump() + "\n{not json\n");
  EXPECT_NE(message_of([&] { Dataset::open(dir, {"mug"}); }).find("manifest.jsonl:2: not valid JSON"),
            std::string::npos);
  auto missing = good;
  missing.erase("captions");
  write(missing.dump() + "\n");
  EXPECT_NE(message_of([&] { Dataset::open(dir, {"mug"}); }).find("field 'captions' is missing"), std::string::npos);
  auto span = good;
  span["actions"][0]["end"] = 50;
  write(span.dump() + "\n");
  EXPECT_NE(message_of([&] { Dataset::open(dir, {"mug"}); }).find("outside the sequence's 10 frames"),
            std::string::npos);
  write(good.dump() + "\n" + good.dump() + "\n");
  EXPECT_NE(message_of([&] { Dataset::open(dir, {"mug"}); }).find("appears twice"), std::string::npos);
  auto extra = good;
  extra["source"] = "synth";
  write(extra.dump() + "\n");
  auto d = Dataset::open(dir, {"mug"});
  EXPECT_EQ(d.info("a").extra["source"], "synth");
  EXPECT_NE(message_of([&] { d.load("a"); }).find("is missing"), std::string::npos);
  EXPECT_NE(message_of([&] { Dataset::open(dir + "/nope"); }).find("does not exist"), std::string::npos);
}

TEST(Dataset, TruncatedSequenceFileNamed) {
  std::string dir = temp_dir("truncated");
  DatasetWriter w(dir);
  w.add(info_for("a"), random_sequence(10));
  w.finish();
  std::string path = dir + "/seq/a.safetensors";
  std::string bytes = hoi::read_file(path);
  hoi::write_file_atomic(path, bytes.substr(0, bytes.size() / 2));
  auto d = Dataset::open(dir, {"mug"});
  std::string msg = message_of([&] { d.load("a"); });
  EXPECT_NE(msg.find("a.safetensors"), std::string::npos) << msg;
  EXPECT_NE(msg.find("truncated"), std::string::npos) << msg;
}

TEST(Dataset, InfoLinesSkipBlanksDropCorpusKeysAndNameTheLine) {
  std::string dir = temp_dir("infolines");
  auto ia = info_for("a"), ib = info_for("b");
  ia.object = ib.object = "mug";
  ia.n_frames = ib.n_frames = 10;
  auto a = to_json(ia), b = to_json(ib);
  b["tokens"] = "<hoi> </hoi>";  // a corpus's own field, not a manifest one
  std::ofstream(dir + "/lines.jsonl") << a.dump() << "\n\n" << b.dump() << "\n";
  auto lines = read_info_lines(dir + "/lines.jsonl", {"tokens"});
  ASSERT_EQ(lines.size(), 2u);
  EXPECT_EQ(lines[1].info.id, "b");
  EXPECT_EQ(lines[1].where, dir + "/lines.jsonl:3");
  EXPECT_FALSE(lines[1].info.extra.contains("tokens"));
  std::ofstream(dir + "/bad.jsonl") << a.dump() << "\n{oops\n";
  auto msg = message_of([&] { read_info_lines(dir + "/bad.jsonl", {}, "; rebuild the corpus"); });
  EXPECT_NE(msg.find("bad.jsonl:2: not valid JSON"), std::string::npos) << msg;
  EXPECT_NE(msg.find("; rebuild the corpus"), std::string::npos) << msg;
  EXPECT_NE(message_of([&] { read_info_lines(dir + "/none.jsonl"); }).find("none.jsonl"), std::string::npos);
}
