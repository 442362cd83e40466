// Held objects move rigidly with the hand; hands on a lid turn with it.
#include <gtest/gtest.h>
#include <torch/torch.h>

#include "hoi/core/error.h"
#include "hoi/geometry/rotation.h"
#include "hoi/hand/hand_model.h"
#include "hoi/hand/poses.h"
#include "hoi/objects/object.h"
#include "hoi/synth/hold.h"

using namespace hoi::synth;
namespace geo = hoi::geometry;

namespace {

HandGrasp some_grasp(int part) {
  HandGrasp g;
  g.part = part;
  g.angles = hoi::hand::pose_angles("power");
  g.rotation = geo::axis_angle_to_matrix(torch::tensor({0.3f, -1.1f, 0.4f}));
  g.translation = torch::tensor({0.05f, -0.08f, 0.02f});
  return g;
}

struct Motion {
  torch::Tensor R, t, angle;
};

Motion random_motion(int64_t n) {
  torch::manual_seed(5);
  return {geo::axis_angle_to_matrix(torch::randn({n, 3})), torch::randn({n, 3}) * 0.3, torch::rand({n}) * 1.5};
}

}  // namespace

TEST(Hold, HeldObjectKeepsItsPoseRelativeToTheHand) {
  auto hand = hoi::hand::load_hand_model("webxr", hoi::hand::Side::kRight);
  auto g = some_grasp(0);
  auto m = random_motion(8);
  auto pose = hand_from_object(g, m.R, m.t, m.angle);
  auto rot = hand_joint_rotations(hand->anatomy(), g.angles, pose.rotation);  // [8,16,3,3]
  auto verts = hand->forward(rot, pose.wrist).vertices;                      // [8,V,3]
  // Hand vertices in the object's frame: R^T (v - t), the same in every frame.
  auto local = torch::matmul(verts - m.t.unsqueeze(1), m.R);  // [8,V,3] (row vectors times R = R^T v)
  EXPECT_LT((local - local[0]).abs().max().item<float>(), 1e-5);
  // ... and equal to the grasp applied at the identity pose.
  auto ident = hand_from_object(g, torch::eye(3).unsqueeze(0), torch::zeros({1, 3}), torch::zeros({1}));
  auto v0 = hand->forward(hand_joint_rotations(hand->anatomy(), g.angles, ident.rotation), ident.wrist).vertices;
  EXPECT_LT((local[3] - v0[0]).abs().max().item<float>(), 1e-5);
}

TEST(Hold, ObjectFromHandInvertsHandFromObject) {
  auto g = some_grasp(0);
  auto m = random_motion(6);
  auto back = object_from_hand(g, hand_from_object(g, m.R, m.t, m.angle));
  EXPECT_LT((back.rotation - m.R).abs().max().item<float>(), 1e-5);
  EXPECT_LT((back.translation - m.t).abs().max().item<float>(), 1e-5);
  EXPECT_THROW(object_from_hand(some_grasp(1), hand_from_object(some_grasp(1), m.R, m.t, m.angle)), hoi::Error);
}

TEST(Hold, HandOnTheLidTurnsWithTheHinge) {
  auto g = some_grasp(1);
  const int64_t n = 5;
  auto R = torch::eye(3).expand({n, 3, 3}).contiguous(), t = torch::zeros({n, 3});
  auto angle = torch::linspace(0, 1.2, n);
  auto pose = hand_from_object(g, R, t, angle);
  for (int64_t i = 0; i < n; ++i) {
    auto A = hoi::objects::articulation_rotation(angle.narrow(0, i, 1))[0];  // [3,3]
    EXPECT_LT((pose.rotation[i] - A.matmul(g.rotation)).abs().max().item<float>(), 1e-5);
    EXPECT_LT((pose.wrist[i] - A.matmul(g.translation)).abs().max().item<float>(), 1e-5);
    // The hinge is the z axis: the wrist keeps its height and distance from the axis.
    EXPECT_NEAR(pose.wrist[i][2].item<float>(), g.translation[2].item<float>(), 1e-6);
  }
  EXPECT_GT((pose.wrist[n - 1] - pose.wrist[0]).norm().item<float>(), 0.05f);
  EXPECT_THROW(part_world_pose(2, R, t, angle), hoi::Error);
  EXPECT_THROW(hand_from_object(g, R, t, torch::zeros({n + 1})), hoi::Error);
}
