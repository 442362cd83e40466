// Minimum-jerk timing and rigid paths of the data engine.
#include <gtest/gtest.h>

#include "hoi/core/error.h"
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
  double prev = 0, first_step = 0, mid_step = 0;
  for (int i = 1; i <= 20; ++i) {
    const double p = min_jerk(i / 20.0), d = p - prev;
    EXPECT_GE(d, 0.0) << i;
    if (i == 1) first_step = d;
    if (i == 11) mid_step = d;
    prev = p;
  }
  EXPECT_LT(first_step, mid_step / 10);  // starts ten times slower than mid-way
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

TEST(RigidBetween, EndsAtBothPosesAndStaysRigid) {
  namespace geo = hoi::geometry;
  const geo::Posed a{geo::Mat3d{}, {0, 0, 0}};
  const geo::Posed b{geo::rotation_z(1.5), {0.3, 0, 0.2}};
  const auto start = rigid_between(a, b, 0.0), end = rigid_between(a, b, 1.0), mid = rigid_between(a, b, 0.5);
  EXPECT_LT(geo::angle_between(start.R, a.R), 1e-7);
  EXPECT_LT(geo::angle_between(end.R, b.R), 1e-7);
  EXPECT_LT(geo::norm(end.t - b.t), 1e-12);
  EXPECT_LT(geo::norm(mid.t - geo::Vec3d{0.15, 0, 0.1}), 1e-12);
  // Half-way is half the angle about z, and the rotation stays orthonormal.
  EXPECT_NEAR(geo::angle_between(a.R, mid.R), 0.75, 1e-9);
  EXPECT_NEAR(mid.R.m[2][2], 1.0, 1e-12);
  const auto rtr = mid.R.transposed() * mid.R;
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 3; ++c) EXPECT_NEAR(rtr.m[r][c], r == c ? 1.0 : 0.0, 1e-12);
  // The shorter way round: from +170° to -170° about z passes 180°, not 0°.
  const auto w = rigid_between({geo::rotation_z(3.0), {}}, {geo::rotation_z(-3.0), {}}, 0.5);
  EXPECT_NEAR(geo::angle_between(w.R, geo::rotation_z(3.14159265358979323846)), 0.0, 1e-6);
}
