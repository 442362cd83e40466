// Held objects move rigidly with the hand; hands on a lid turn with it.
#include <gtest/gtest.h>
#include <torch/torch.h>

#include "hoi/core/error.h"
#include "hoi/hand/hand_model.h"
#include "hoi/hand/poses.h"
#include "hoi/objects/object.h"
#include "hoi/synth/hold.h"

using namespace hoi::synth;
namespace geo = hoi::geometry;

namespace {

geo::Posed some_grasp() { return {geo::rotation_about(geo::Vec3d{0.3, -1.1, 0.4}, 1.2), {0.05, -0.08, 0.02}}; }

geo::Posed some_object_pose(int k) {
  return {geo::rotation_about(geo::Vec3d{1.0 + k, -0.5, 0.7 * k}, 0.4 + 0.3 * k), {0.1 * k, -0.2 + 0.05 * k, 0.3}};
}

torch::Tensor mat_tensor(const geo::Mat3d& m) {
  auto t = torch::empty({3, 3}, torch::kFloat64);
  for (int i = 0; i < 9; ++i) t.data_ptr<double>()[i] = m.m[i / 3][i % 3];
  return t.to(torch::kFloat32);
}
torch::Tensor vec_tensor(const geo::Vec3d& v) {
  return torch::tensor({v.x, v.y, v.z}, torch::kFloat64).to(torch::kFloat32);
}

}  // namespace

TEST(Hold, HeldHandKeepsItsPoseInTheObjectsFrame) {
  auto hand = hoi::hand::load_hand_model("webxr", hoi::hand::Side::kRight);
  const auto g = some_grasp();
  const auto angles = hoi::hand::pose_angles("power");
  torch::Tensor first;
  for (int k = 0; k < 5; ++k) {
    const auto o = some_object_pose(k);
    const auto h = hand_world_pose(g, 0, o, 0.3 * k);  // the bottom part ignores the articulation
    auto rot = hand_joint_rotations(hand->anatomy(), angles, mat_tensor(h.R).unsqueeze(0));
    auto verts = hand->forward(rot, vec_tensor(h.t).view({1, 3})).vertices[0];  // [V,3]
    // Vertices in the object's frame, R^T (v - t), are the same for every object pose ...
    auto local = torch::matmul(verts - vec_tensor(o.t), mat_tensor(o.R));
    if (k == 0) first = local;
    EXPECT_LT((local - first).abs().max().item<float>(), 2e-5) << k;
  }
  // ... and are the grasp applied at the identity pose.
  auto rot = hand_joint_rotations(hand->anatomy(), angles, mat_tensor(g.R).unsqueeze(0));
  auto v0 = hand->forward(rot, vec_tensor(g.t).view({1, 3})).vertices[0];
  EXPECT_LT((first - v0).abs().max().item<float>(), 2e-5);
}

TEST(Hold, HandOnTheLidTurnsWithTheHinge) {
  const auto g = some_grasp();
  const geo::Posed still{};  // the object at the identity pose
  geo::Posed first{}, last{};
  for (int i = 0; i < 5; ++i) {
    const double angle = 0.3 * i;
    const auto h = hand_world_pose(g, 1, still, angle);
    const auto A = geo::mat_cast<double>(hoi::objects::articulation_rotation(static_cast<float>(angle)));
    const auto R = A * g.R;
    const auto t = A * g.t;
    for (int r = 0; r < 3; ++r) {
      for (int c = 0; c < 3; ++c) EXPECT_NEAR(h.R.m[r][c], R.m[r][c], 1e-12);
      EXPECT_NEAR(h.t[r], t[r], 1e-12);
    }
    // The hinge is the z axis: the wrist keeps its height and its distance from the axis.
    EXPECT_NEAR(h.t.z, g.t.z, 1e-7);
    EXPECT_NEAR(std::hypot(h.t.x, h.t.y), std::hypot(g.t.x, g.t.y), 1e-7);
    if (i == 0) first = h;
    last = h;
  }
  EXPECT_GT(geo::norm(last.t - first.t), 0.05);
  // At angle 0 the lid is where the bottom part is.
  const auto o = some_object_pose(2);
  const auto closed = hand_world_pose(g, 1, o, 0.0), bottom = hand_world_pose(g, 0, o, 0.0);
  EXPECT_LT(geo::norm(closed.t - bottom.t), 1e-7);
  EXPECT_LT(geo::angle_between(closed.R, bottom.R), 1e-6);
  try {
    part_world_pose(2, o, 0.0);
    FAIL() << "part 2 accepted";
  } catch (const hoi::Error& e) {
    EXPECT_NE(std::string(e.what()).find("part must be 0 (bottom) or 1 (top), got 2"), std::string::npos) << e.what();
  }
}
