// Scoring the completion tasks: the produced spans, the baselines (exact on motion they model:
// constant velocity for "velocity", constant-rate motion for "linear"), and ADE / FDE with the
// errors for generations that answer nothing or have another length.
#include <gtest/gtest.h>
#include <torch/torch.h>

#include <filesystem>

#include "hoi/tasks/completion.h"
#include "hoi/tasks/corpus.h"
#include "test_support.h"

namespace fs = std::filesystem;
using namespace hoi;
using namespace hoi::tasks;
using test_support::message_of;

namespace {

torch::Tensor rot_z(const torch::Tensor& a) {  // [T] -> [T,3,3]
  auto c = a.cos(), s = a.sin(), z = torch::zeros_like(a), o = torch::ones_like(a);
  return torch::stack({torch::stack({c, -s, z}, 1), torch::stack({s, c, z}, 1), torch::stack({z, z, o}, 1)}, 1);
}

// Everything moves at a constant rate: translations linearly, the object, the wrists and one
// finger joint turn about z at constant angular speed, the lid opens linearly.
data::HoiSequence steady_sequence(int64_t T) {
  auto t = torch::arange(T, torch::kFloat32) / 20.0f;
  auto hand_rot = [&](float rate) {
    auto r = torch::eye(3).expand({T, 16, 3, 3}).clone();
    r.select(1, 0).copy_(rot_z(rate * t));
    r.select(1, 2).copy_(rot_z(0.5f * rate * t));
    return r;
  };
  auto line = [&](float x, float vx, float vy) {
    return torch::stack({x + vx * t, vy * t, torch::full({T}, 0.1f)}, 1);
  };
  return data::HoiSequence::from_components(hand_rot(0.4f), line(-0.2f, 0.05f, 0.02f), hand_rot(-0.3f),
                                            line(0.2f, -0.04f, 0.01f), 0.3f * t, rot_z(0.6f * t),
                                            line(0.0f, 0.03f, -0.02f), "box", 20.0);
}

double max_error(const data::HoiSequence& a, const data::HoiSequence& b, int64_t begin, int64_t end) {
  return (a.frames - b.frames).narrow(0, begin, end - begin).abs().max().item<double>();
}

}  // namespace

TEST(Completion, ProducedFramesFollowTheTaskWindows) {
  auto p = produced_frames(Task::kPredict, 80);  // 20 windows: 4 given
  EXPECT_EQ(p.begin, 16);
  EXPECT_EQ(p.end, 80);
  auto i = produced_frames(Task::kInterpolate, 80);  // windows 5..14 hidden
  EXPECT_EQ(i.begin, 20);
  EXPECT_EQ(i.end, 60);
  auto h = produced_frames(Task::kHandGen, 79);
  EXPECT_EQ(h.begin, 0);
  EXPECT_EQ(h.end, 79);
  EXPECT_EQ(produced_frames(Task::kPredict, 78).begin, prediction_windows(20) * 4);  // partial last window
  EXPECT_NE(message_of([] { produced_frames(Task::kPredict, 8); }).find("at least 3"), std::string::npos);
  EXPECT_NE(message_of([] { produced_frames(Task::kTextToHoi, 80); }).find("t2hoi"), std::string::npos);
}

TEST(Completion, BaselinesKeepTheGivenFramesAndModelWhatTheyClaim) {
  const auto truth = steady_sequence(80);
  const auto p = produced_frames(Task::kPredict, 80);
  auto hold = complete_baseline(truth, Task::kPredict, "hold");
  EXPECT_LT(max_error(hold, truth, 0, p.begin), 1e-5);
  EXPECT_LT((hold.frames.narrow(0, p.begin, 80 - p.begin) - hold.frames[p.begin - 1]).abs().max().item<double>(), 1e-5);
  EXPECT_GT(max_error(hold, truth, p.begin, 80), 0.01);
  // Constant velocity reproduces motion that has constant velocity.
  auto velocity = complete_baseline(truth, Task::kPredict, "velocity");
  EXPECT_LT(max_error(velocity, truth, 0, 80), 2e-4);
  // Linear interpolation reproduces constant-rate motion across the gap.
  const auto i = produced_frames(Task::kInterpolate, 80);
  auto linear = complete_baseline(truth, Task::kInterpolate, "linear");
  EXPECT_LT(max_error(linear, truth, 0, 80), 2e-4);
  EXPECT_EQ(linear.object, "box");
  EXPECT_GT(i.end - i.begin, 0);
  EXPECT_NE(message_of([&] { complete_baseline(truth, Task::kInterpolate, "hold"); }).find("'hold'"),
            std::string::npos);
  EXPECT_NE(message_of([&] { complete_baseline(truth, Task::kPredict, "mean"); }).find("hold or velocity"),
            std::string::npos);
}

TEST(Completion, AdeFdeOnTheProducedFramesAndBadGenerations) {
  REQUIRE_WEBXR_ASSETS();
  const auto dir = test_support::scratch_dir("completion", "eval");
  auto write = [&](const std::string& name, const std::vector<std::pair<std::string, data::HoiSequence>>& seqs) {
    data::DatasetWriter w((dir / name).string());
    for (const auto& [id, s] : seqs) {
      data::SequenceInfo info;
      info.id = id;
      info.split = "test";
      info.captions = {"Both hands move the box."};
      w.add(info, s);
    }
    w.finish();
    return data::Dataset::open((dir / name).string(), {"box"});
  };
  const auto truth = steady_sequence(80);
  auto real = write("real", {{"test_000000", truth}});
  const auto& L = test_support::webxr(hand::Side::kLeft);
  const auto& R = test_support::webxr(hand::Side::kRight);
  auto same = evaluate_completion(real, real, Task::kPredict, L, R);
  EXPECT_NEAR(same["ade_mm"]["mean"].get<double>(), 0.0, 1e-3);
  EXPECT_EQ(same["frames"].get<int64_t>(), 64);
  // A copy whose produced frames are shifted 1 cm in x, both hands and object: ADE = FDE = 10 mm.
  auto shifted = truth;
  shifted.frames = truth.frames.clone();
  const int64_t b = produced_frames(Task::kPredict, 80).begin;
  for (int64_t col : {96, 195, 205}) shifted.frames.narrow(0, b, 80 - b).select(1, col).add_(0.01f);
  auto gen = write("shifted", {{"test_000000__0", shifted}, {"test_000000__1", truth}});
  auto j = evaluate_completion(real, gen, Task::kPredict, L, R);
  EXPECT_EQ(j["generations"].get<int64_t>(), 2);
  EXPECT_EQ(j["sequences"].get<int64_t>(), 1);
  EXPECT_NEAR(j["ade_mm"]["mean"].get<double>(), 5.0, 0.05);  // (10 + 0) / 2
  EXPECT_NEAR(j["fde_mm"]["mean"].get<double>(), 5.0, 0.05);
  EXPECT_NEAR(j["object_translation_mm"]["mean"].get<double>(), 5.0, 0.05);
  EXPECT_FALSE(evaluate_completion(real, gen, Task::kHandGen, L, R).contains("object_translation_mm"));
  auto stray = write("stray", {{"test_000007", truth}});
  EXPECT_NE(
      message_of([&] { evaluate_completion(real, stray, Task::kPredict, L, R); }).find("'test_000007' answers no"),
      std::string::npos);
  auto short_one = write("short", {{"test_000000", steady_sequence(60)}});
  EXPECT_NE(message_of([&] { evaluate_completion(real, short_one, Task::kPredict, L, R); }).find("has 60 frames"),
            std::string::npos);
  fs::remove_all(dir);
}
