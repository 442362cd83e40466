// Minimum-jerk timing and rigid paths of the data engine.
#include <gtest/gtest.h>
#include <torch/torch.h>

#include "hoi/core/error.h"
#include "hoi/geometry/rotation.h"
#include "hoi/synth/trajectory.h"

using namespace hoi::synth;

TEST(MinJerk, EndpointsMidpointAndPeakSpeed) {
  EXPECT_DOUBLE_EQ(min_jerk(0.0), 0.0);
  EXPECT_DOUBLE_EQ(min_jerk(1.0), 1.0);
  EXPECT_DOUBLE_EQ(min_jerk(0.5), 0.5);
  EXPECT_DOUBLE_EQ(min_jerk(-1.0), 0.0);
  EXPECT_DOUBLE_EQ(min_jerk(2.0), 1.0);
  EXPECT_NEAR(min_jerk_velocity(0.5), 1.875, 1e-12);
  EXPECT_DOUBLE_EQ(min_jerk_velocity(0.0), 0.0);
  // The velocity is the derivative of the progress.
  for (double t : {0.1, 0.3, 0.7, 0.9})
    EXPECT_NEAR((min_jerk(t + 1e-6) - min_jerk(t - 1e-6)) / 2e-6, min_jerk_velocity(t), 1e-6);
}

TEST(MinJerk, ProgressIsMonotoneWithSlowEnds) {
  auto p = min_jerk_progress(21);
  ASSERT_EQ(p.size(0), 21);
  EXPECT_EQ(p[0].item<double>(), 0.0);
  EXPECT_EQ(p[20].item<double>(), 1.0);
  auto d = p.slice(0, 1) - p.slice(0, 0, 20);  // [20]
  EXPECT_TRUE((d >= 0).all().item<bool>());
  EXPECT_LT(d[0].item<double>(), d[10].item<double>() / 10);  // starts ten times slower than mid-way
  EXPECT_THROW(min_jerk_progress(1), hoi::Error);
}

TEST(MinJerk, DurationsAndFrameCounts) {
  // A 0.6 m reach at a 1.2 m/s peak lasts 1.875 * 0.6 / 1.2 = 0.9375 s.
  EXPECT_NEAR(duration_for(0.6, 1.2, 0.3, 2.0), 0.9375, 1e-12);
  EXPECT_DOUBLE_EQ(duration_for(0.01, 1.2, 0.3, 2.0), 0.3);
  EXPECT_DOUBLE_EQ(duration_for(5.0, 1.2, 0.3, 2.0), 2.0);
  EXPECT_EQ(frames_for(1.0, 20.0), 21);
  EXPECT_EQ(frames_for(0.0, 20.0), 2);
  EXPECT_THROW(frames_for(1.0, 0.0), hoi::Error);
}

TEST(RigidPath, EndsAtBothPosesAndStaysRigid) {
  auto R0 = torch::eye(3);
  auto R1 = hoi::geometry::axis_angle_to_matrix(torch::tensor({0.0f, 0.0f, 1.5f}));
  auto t0 = torch::tensor({0.0f, 0.0f, 0.0f}), t1 = torch::tensor({0.3f, 0.0f, 0.2f});
  auto path = rigid_path(R0, t0, R1, t1, min_jerk_progress(11));
  ASSERT_EQ(path.rotations.sizes(), (std::vector<int64_t>{11, 3, 3}));
  EXPECT_LT((path.rotations[0] - R0).abs().max().item<float>(), 1e-6);
  EXPECT_LT((path.rotations[10] - R1).abs().max().item<float>(), 1e-5);
  EXPECT_LT((path.positions[10] - t1).abs().max().item<float>(), 1e-6);
  EXPECT_LT((path.positions[5] - (t0 + t1) / 2).abs().max().item<float>(), 1e-6);  // s(½) = ½
  auto rtr = torch::matmul(path.rotations, path.rotations.transpose(1, 2));
  EXPECT_LT((rtr - torch::eye(3)).abs().max().item<float>(), 1e-5);
  // Half-way in progress is half the angle about z.
  auto mid = hoi::geometry::matrix_to_axis_angle(path.rotations[5]);
  EXPECT_NEAR(mid[2].item<float>(), 0.75f, 1e-4);
  EXPECT_THROW(rigid_path(R0, t0, R1, t1, torch::zeros({2, 2})), hoi::Error);
}
