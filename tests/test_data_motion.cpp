// Motion statistics on hand-made frames with known speeds: a wrist at constant speed, a
// minimum-jerk reach, an object that moves in two bouts, an articulation ramp, sequences of
// known lengths; edge cases (T < 3, nothing moves, NaN) and the `data stats` integration.
#include <gtest/gtest.h>
#include <torch/torch.h>
#include <nlohmann/json.hpp>

#include <cmath>
#include <filesystem>

#include "hoi/data/dataset.h"
#include "hoi/data/motion.h"
#include "hoi/measure/stats.h"
#include "hoi/objects/library.h"
#include "test_support.h"

using namespace hoi::data;
using namespace hoi::measure;
using hoi::test_support::message_of;
using hoi::test_support::webxr;
namespace mc = hoi::data::motion_columns;

namespace {

// T frames, every value 0 except what the test sets.
torch::Tensor still(int64_t T) { return torch::zeros({T, layout::kFrameDim}); }

// The x coordinate of the point at column c in frame t.
void set_x(torch::Tensor& f, int c, int64_t t, float x) { f[t][c] = x; }

MotionSamples samples(const torch::Tensor& f, double fps = 20.0, const std::string& id = "s") {
  HoiSequence seq;
  seq.frames = f;
  seq.fps = fps;
  return motion_samples(id, seq);
}

// Minimum-jerk position of a move of amplitude A over D seconds, at time t (clamped).
double min_jerk(double A, double D, double t) {
  const double s = std::clamp(t / D, 0.0, 1.0);
  return A * (10 * std::pow(s, 3) - 15 * std::pow(s, 4) + 6 * std::pow(s, 5));
}

}  // namespace

TEST(Quantile, LinearInterpolationLikeNumpy) {
  EXPECT_DOUBLE_EQ(quantile({4, 1, 3, 2}, 0.5), 2.5);
  EXPECT_DOUBLE_EQ(quantile({4, 1, 3, 2}, 0.9), 3.7);  // h = 2.7: 3 + 0.7 (4 - 3)
  EXPECT_DOUBLE_EQ(quantile({4, 1, 3, 2}, 0.0), 1.0);
  EXPECT_DOUBLE_EQ(quantile({4, 1, 3, 2}, 1.0), 4.0);
  EXPECT_DOUBLE_EQ(quantile({7}, 0.9), 7.0);
  EXPECT_DOUBLE_EQ(quantile({}, 0.5), 0.0);
  EXPECT_NE(message_of([] { quantile({1}, 1.5); }).find("must be in [0, 1]"), std::string::npos);
}

TEST(MotionColumns, MatchTheFrameLayout) {
  EXPECT_EQ(mc::kLeftWrist, 96);
  EXPECT_EQ(mc::kRightWrist, 195);
  EXPECT_EQ(mc::kArticulation, 198);
  EXPECT_EQ(mc::kObjectTranslation, 205);
  // The same columns as HoiSequence's views.
  auto f = torch::arange(3 * layout::kFrameDim, torch::kFloat32).view({3, layout::kFrameDim});
  HoiSequence seq;
  seq.frames = f;
  EXPECT_EQ(seq.hand_translation(Side::kLeft)[0][0].item<float>(), float(mc::kLeftWrist));
  EXPECT_EQ(seq.hand_translation(Side::kRight)[0][0].item<float>(), float(mc::kRightWrist));
  EXPECT_EQ(seq.object_articulation()[0].item<float>(), float(mc::kArticulation));
  EXPECT_EQ(seq.object_translation()[0][0].item<float>(), float(mc::kObjectTranslation));
}

TEST(MotionSamples, ConstantWristSpeed) {
  // Left wrist at 0.5 m/s along x, right wrist at 0.3 m/s along y+z (0.3 m/s in norm), 41 frames.
  const int64_t T = 41;
  auto f = still(T);
  const double r = 0.3 / std::sqrt(2.0);
  for (int64_t t = 0; t < T; ++t) {
    set_x(f, mc::kLeftWrist, t, float(0.5 * t / 20.0));
    f[t][mc::kRightWrist + 1] = float(r * t / 20.0);
    f[t][mc::kRightWrist + 2] = float(r * t / 20.0);
  }
  auto m = samples(f);
  EXPECT_EQ(m.n_frames, T);
  EXPECT_DOUBLE_EQ(m.seconds(), 2.05);
  // t = 1, 3, ..., 39: 20 frames per hand.
  ASSERT_EQ(m.hand_speeds_mps.size(), 40u);
  for (int i = 0; i < 20; ++i) EXPECT_NEAR(m.hand_speeds_mps[i], 0.5, 1e-5);
  for (int i = 20; i < 40; ++i) EXPECT_NEAR(m.hand_speeds_mps[i], 0.3, 1e-5);
  EXPECT_NEAR(m.hand_peak_mps[0], 0.5, 1e-5);
  EXPECT_NEAR(m.hand_peak_mps[1], 0.3, 1e-5);
  EXPECT_EQ(m.object_peak_mps, 0.0);
  EXPECT_TRUE(m.object_bouts.empty());
  EXPECT_EQ(m.object_first_moving, -1);

  auto s = motion_stats({m});
  EXPECT_EQ(s.hand_speed_samples, 40);
  EXPECT_NEAR(s.hand_speed_median_mps, 0.4, 1e-5);  // 20 values 0.3, 20 values 0.5
  EXPECT_NEAR(s.hand_speed_p90_mps, 0.5, 1e-5);
  EXPECT_EQ(s.hand_peak_pairs, 2);
  EXPECT_NEAR(s.hand_peak_speed_median_mps, 0.4, 1e-5);

  // Both wrists at 0.5 m/s: the pooled median is 0.5.
  auto g = f.clone();
  for (int64_t t = 0; t < T; ++t) {
    g[t][mc::kRightWrist] = float(0.5 * t / 20.0);
    g[t][mc::kRightWrist + 1] = 0.f;
    g[t][mc::kRightWrist + 2] = 0.f;
  }
  EXPECT_NEAR(motion_stats({samples(g)}).hand_speed_median_mps, 0.5, 1e-5);
}

TEST(MotionSamples, UsesTheSequenceFps) {
  // 0.5 m/s sampled at 30 fps: 0.5 m/s, and 600 frames at 30 fps are 20 s (not over 20 s).
  const int64_t T = 600;
  auto f = still(T);
  for (int64_t t = 0; t < T; ++t) set_x(f, mc::kLeftWrist, t, float(0.5 * t / 30.0));
  auto m = samples(f, 30.0);
  EXPECT_NEAR(m.hand_peak_mps[0], 0.5, 1e-4);
  auto s = motion_stats({m});
  EXPECT_NEAR(s.length_median_s, 20.0, 1e-12);
  EXPECT_EQ(s.share_over_20s, 0.0);
}

TEST(MotionSamples, MinimumJerkPeak) {
  // A 0.6 m reach over 1 s starting at frame 10: peak 1.875 A / D = 1.125 m/s at mid-move; the
  // centred difference at 20 fps is about 0.7 % below it (h^2/6 |x'''| = 0.0075 m/s).
  const double A = 0.6, D = 1.0, fps = 20.0;
  const int64_t T = 60;
  auto f = still(T);
  for (int64_t t = 0; t < T; ++t) set_x(f, mc::kRightWrist, t, float(min_jerk(A, D, (t - 10) / fps)));
  auto m = samples(f);
  EXPECT_NEAR(m.hand_peak_mps[1], 1.875 * A / D, 0.01);
  EXPECT_LT(m.hand_peak_mps[1], 1.875 * A / D);
  EXPECT_NEAR(m.hand_peak_mps[1], 1.1175, 1e-3);
  EXPECT_EQ(m.hand_peak_mps[0], 0.0);
  // The left hand is still: the per-(sequence, hand) median is the mean of 0 and the peak.
  EXPECT_NEAR(motion_stats({m}).hand_peak_speed_median_mps, m.hand_peak_mps[1] / 2, 1e-12);
}

TEST(MotionSamples, ObjectBoutsAndActiveSpan) {
  // The object moves at 0.5 m/s between frames 10 and 30 and between 50 and 60 (piecewise linear,
  // still otherwise). Centred speeds: 0.5 inside, 0.25 at the corner frames, so frames 10..30
  // (21 frames, 1.05 s) and 50..60 (11 frames, 0.55 s) move; the active span is 10..60, 2.55 s.
  const int64_t T = 80;
  auto f = still(T);
  double x = 0;
  for (int64_t t = 0; t < T; ++t) {
    if (t > 0 && ((t > 10 && t <= 30) || (t > 50 && t <= 60))) x += 0.5 / 20.0;
    set_x(f, mc::kObjectTranslation, t, float(x));
  }
  auto m = samples(f);
  EXPECT_EQ(m.object_bouts, (std::vector<int64_t>{21, 11}));
  EXPECT_EQ(m.object_first_moving, 10);
  EXPECT_EQ(m.object_last_moving, 60);
  EXPECT_NEAR(m.object_peak_mps, 0.5, 1e-5);

  // With a second, still sequence: it adds no bout, no active span, and a 0 peak.
  auto s = motion_stats({m, samples(still(40))});
  EXPECT_EQ(s.object_bouts, 2);
  EXPECT_NEAR(s.object_bout_median_s, (1.05 + 0.55) / 2, 1e-12);
  EXPECT_EQ(s.object_active_sequences, 1);
  EXPECT_NEAR(s.object_active_span_median_s, 2.55, 1e-12);
  EXPECT_NEAR(s.object_peak_speed_median_mps, 0.25, 1e-5);  // median of 0.5 and 0

  // A bout that runs to the last interior frame is closed there.
  auto g = still(20);
  for (int64_t t = 0; t < 20; ++t) set_x(g, mc::kObjectTranslation, t, t < 10 ? 0.f : float(0.5 * (t - 10) / 20.0));
  auto mg = samples(g);
  EXPECT_EQ(mg.object_bouts, (std::vector<int64_t>{9}));  // frames 10..18
  EXPECT_EQ(mg.object_last_moving, 18);
}

TEST(MotionSamples, ArticulationRamp) {
  // Ramp 0 -> 1.5 rad over 31 frames, a second sequence with a tiny wobble (not articulated),
  // a third ramp 0.5 -> 2.5 rad.
  auto a = still(31), b = still(31), c = still(31);
  for (int64_t t = 0; t < 31; ++t) {
    a[t][mc::kArticulation] = float(1.5 * t / 30.0);
    b[t][mc::kArticulation] = float(5e-4 * (t % 2));
    c[t][mc::kArticulation] = float(2.5 - 2.0 * t / 30.0);
  }
  EXPECT_NEAR(samples(a).articulation_range_rad, 1.5, 1e-6);
  EXPECT_NEAR(samples(b).articulation_range_rad, 5e-4, 1e-7);
  auto one = motion_stats({samples(a), samples(b)});
  EXPECT_EQ(one.articulation_sequences, 1);
  EXPECT_NEAR(one.articulation_range_median_rad, 1.5, 1e-6);
  auto two = motion_stats({samples(a), samples(b), samples(c)});
  EXPECT_EQ(two.articulation_sequences, 2);
  EXPECT_NEAR(two.articulation_range_median_rad, 1.75, 1e-6);
  auto none = motion_stats({samples(b), samples(still(10))});
  EXPECT_EQ(none.articulation_sequences, 0);
  EXPECT_EQ(none.articulation_range_median_rad, 0.0);
}

TEST(MotionStats, Lengths) {
  // 100, 300, 500, 700 frames at 20 fps: 5, 15, 25, 35 s.
  std::vector<MotionSamples> seqs;
  for (int64_t T : {500, 100, 700, 300}) seqs.push_back(samples(still(T)));
  auto s = motion_stats(seqs);
  EXPECT_EQ(s.sequences, 4);
  EXPECT_DOUBLE_EQ(s.length_median_s, 20.0);
  EXPECT_DOUBLE_EQ(s.length_p90_s, 32.0);  // h = 2.7: 25 + 0.7 * 10
  EXPECT_DOUBLE_EQ(s.length_max_s, 35.0);
  EXPECT_DOUBLE_EQ(s.share_over_20s, 0.5);
  EXPECT_DOUBLE_EQ(s.share_over_30s, 0.25);
}

TEST(MotionStats, EdgeCases) {
  // T < 3: no speeds, but the length and the articulation range count.
  auto two = still(2);
  two[1][mc::kArticulation] = 0.7f;
  two[1][mc::kLeftWrist] = 1.0f;
  auto m2 = samples(two);
  EXPECT_FALSE(m2.has_speeds());
  EXPECT_TRUE(m2.hand_speeds_mps.empty());
  EXPECT_EQ(m2.hand_peak_mps[0], 0.0);
  auto s = motion_stats({m2, samples(still(1))});
  EXPECT_EQ(s.sequences, 2);
  EXPECT_EQ(s.speed_sequences, 0);
  EXPECT_EQ(s.hand_speed_samples, 0);
  EXPECT_EQ(s.hand_speed_median_mps, 0.0);
  EXPECT_EQ(s.hand_peak_pairs, 0);
  EXPECT_EQ(s.object_bouts, 0);
  EXPECT_EQ(s.object_active_sequences, 0);
  EXPECT_EQ(s.articulation_sequences, 1);
  EXPECT_NEAR(s.articulation_range_median_rad, 0.7, 1e-6);
  EXPECT_DOUBLE_EQ(s.length_median_s, 0.075);  // 0.1 s and 0.05 s

  // An empty group: every statistic 0, every key present.
  auto e = motion_stats(std::vector<MotionSamples>{});
  EXPECT_EQ(e.sequences, 0);
  EXPECT_EQ(e.share_over_20s, 0.0);
  auto j = to_json(e);
  for (const auto& r : motion_references()) {
    ASSERT_TRUE(j.contains(r.key)) << r.key;
    EXPECT_EQ(j[r.key].get<double>(), 0.0) << r.key;
  }

  // Nothing moves: speeds 0, no bouts.
  auto z = motion_stats({samples(still(50))});
  EXPECT_EQ(z.hand_speed_samples, 48);  // t = 1, 3, ..., 47 for both hands
  EXPECT_EQ(z.hand_speed_p90_mps, 0.0);
  EXPECT_EQ(z.object_bouts, 0);
}

TEST(MotionSamples, BadFramesNamed) {
  auto f = still(10);
  f[3][mc::kRightWrist + 1] = std::nanf("");
  auto msg = message_of([&] { samples(f, 20.0, "train_007"); });
  EXPECT_NE(msg.find("sequence 'train_007': frame 3 column 196 is NaN or infinite"), std::string::npos) << msg;
  f[3][mc::kRightWrist + 1] = 0.f;
  f[9][0] = INFINITY;
  msg = message_of([&] { samples(f, 20.0, "train_008"); });
  EXPECT_NE(msg.find("sequence 'train_008': frame 9 column 0"), std::string::npos) << msg;
  msg = message_of([&] { samples(still(10), 0.0, "train_009"); });
  EXPECT_NE(msg.find("sequence 'train_009': fps = 0"), std::string::npos) << msg;
  msg = message_of([&] { samples(torch::zeros({4, 207}), 20.0, "train_010"); });
  EXPECT_NE(msg.find("sequence 'train_010': frames must be [T, 208]"), std::string::npos) << msg;
}

TEST(MotionReferences, KeysAndRanges) {
  const auto& refs = motion_references();
  ASSERT_EQ(refs.size(), 8u);
  auto j = to_json(MotionStats{});
  for (const auto& r : refs) {
    EXPECT_TRUE(j.contains(r.key)) << r.key;
    EXPECT_LT(r.lo, r.hi) << r.key;
  }
  auto rj = motion_reference_json();
  EXPECT_DOUBLE_EQ(rj["hand_speed_median_mps"]["lo"].get<double>(), 0.08);
  EXPECT_DOUBLE_EQ(rj["hand_speed_median_mps"]["hi"].get<double>(), 0.25);
  EXPECT_DOUBLE_EQ(rj["hand_speed_p90_mps"]["hi"].get<double>(), 1.2);
  EXPECT_DOUBLE_EQ(rj["hand_peak_speed_median_mps"]["lo"].get<double>(), 1.1);
  EXPECT_DOUBLE_EQ(rj["object_peak_speed_median_mps"]["hi"].get<double>(), 1.3);
  EXPECT_DOUBLE_EQ(rj["articulation_range_median_rad"]["lo"].get<double>(), 1.3);
  EXPECT_DOUBLE_EQ(rj["object_bout_median_s"]["hi"].get<double>(), 1.5);
  EXPECT_DOUBLE_EQ(rj["object_active_span_median_s"]["lo"].get<double>(), 3.0);
  EXPECT_DOUBLE_EQ(rj["length_median_s"]["hi"].get<double>(), 25.0);
  EXPECT_EQ(rj["length_median_s"]["note"], "long sequences");
}

TEST(DatasetStats, MotionPerSplit) {
  REQUIRE_WEBXR_ASSETS();
  // train: the left wrist at 0.5 m/s for 41 frames; test: the right wrist at 0.2 m/s for 21
  // frames; the hands 1 m either side of the cube, which stays still.
  const std::string dir = hoi::test_support::scratch_dir("data_motion", "ds").string();
  {
    DatasetWriter w(dir);
    auto make = [](int64_t T, int side, double v) {
      auto f = still(T);
      const int c = side == 0 ? mc::kLeftWrist : mc::kRightWrist;
      for (int64_t t = 0; t < T; ++t) {
        f[t][mc::kLeftWrist] = 1.0f;  // the hands away from the cube
        f[t][mc::kRightWrist] = -1.0f;
        f[t][c + 1] = float(v * t / 20.0);
      }
      f.narrow(1, 0, 96).view({T, 16, 6}).select(2, 0).fill_(1.f);  // 6D identity (R00 = R11 = 1)
      f.narrow(1, 0, 96).view({T, 16, 6}).select(2, 3).fill_(1.f);
      f.narrow(1, 99, 96).view({T, 16, 6}).select(2, 0).fill_(1.f);
      f.narrow(1, 99, 96).view({T, 16, 6}).select(2, 3).fill_(1.f);
      f.select(1, 199).fill_(1.f);
      f.select(1, 202).fill_(1.f);
      HoiSequence seq;
      seq.frames = f;
      seq.object = "cube";
      seq.origin = torch::zeros({3});
      return seq;
    };
    SequenceInfo a;
    a.id = "train_a";
    a.split = "train";
    a.captions = {"A left hand waves."};
    w.add(a, make(41, 0, 0.5));
    SequenceInfo b;
    b.id = "test_b";
    b.split = "test";
    b.captions = {"A right hand waves."};
    w.add(b, make(21, 1, 0.2));
    w.finish();
  }
  hoi::objects::ObjectLibrary lib;
  StatsOptions opt;
  opt.iv_frames = 0;
  opt.workers = 2;
  auto s = dataset_stats(Dataset::open(dir, {"cube"}), webxr(Side::kLeft), webxr(Side::kRight), lib, opt);
  const MotionStats& tr = s.splits.at("train").motion;
  EXPECT_EQ(tr.hand_speed_samples, 40);
  EXPECT_NEAR(tr.hand_speed_p90_mps, 0.5, 1e-5);
  EXPECT_NEAR(tr.hand_peak_speed_median_mps, 0.25, 1e-5);  // 0.5 and the still right hand
  const MotionStats& te = s.splits.at("test").motion;
  EXPECT_EQ(te.hand_speed_samples, 20);
  EXPECT_NEAR(te.hand_peak_speed_median_mps, 0.1, 1e-5);
  EXPECT_DOUBLE_EQ(te.length_max_s, 1.05);
  EXPECT_EQ(s.all.motion.sequences, 2);
  EXPECT_EQ(s.all.motion.hand_speed_samples, 60);
  EXPECT_DOUBLE_EQ(s.all.motion.length_max_s, 2.05);
  EXPECT_NEAR(s.all.motion.hand_peak_speed_median_mps, 0.1, 1e-5);  // 0, 0, 0.2, 0.5: (0 + 0.2) / 2
  EXPECT_EQ(s.all.motion.object_bouts, 0);
  EXPECT_EQ(s.all.motion.object_peak_speed_median_mps, 0.0);

  auto j = to_json(s);
  EXPECT_EQ(j["all"]["motion"]["hand_speed_samples"], 60);
  EXPECT_EQ(j["splits"]["test"]["motion"]["sequences"], 1);
  EXPECT_DOUBLE_EQ(j["motion_reference"]["hand_speed_p90_mps"]["lo"].get<double>(), 0.45);
  EXPECT_DOUBLE_EQ(j["options"]["object_moving_mps"].get<double>(), 0.05);
}
