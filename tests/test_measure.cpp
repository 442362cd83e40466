// What is measured on a posed sequence: penetration depth, closest distance, contact and
// interpenetration volume, on a hand placed by hand against a cube.
#include <gtest/gtest.h>
#include <torch/torch.h>

#include "hoi/core/error.h"
#include "hoi/data/hoi_sequence.h"
#include "hoi/geometry/mesh.h"
#include "hoi/geometry/sdf.h"
#include "hoi/hand/hand_model.h"
#include "hoi/measure/contact.h"
#include "hoi/objects/library.h"
#include "test_support.h"

using namespace hoi::data;
using namespace hoi::measure;

// ---- geometry of a sequence: penetration, distance, contact, interpenetration volume ----------

namespace {

struct CubeScene {
  std::unique_ptr<hoi::hand::HandModel> left, right;
  std::shared_ptr<const hoi::objects::Object> cube;
  torch::Tensor palm_down;  // [3,3] canonical palm (-y) to world -z: +90 degrees about x

  CubeScene() {
    left = hoi::hand::load_hand_model("webxr", hoi::hand::Side::kLeft);
    right = hoi::hand::load_hand_model("webxr", hoi::hand::Side::kRight);
    hoi::objects::ObjectLibrary lib;
    cube = lib.get("cube");
    palm_down = torch::tensor({1.f, 0.f, 0.f, 0.f, 0.f, -1.f, 0.f, 1.f, 0.f}).view({3, 3});
  }

  // One frame: right hand palm down with its wrist at `wrist`, left hand 1 m away, cube at rest.
  HoiSequence frame(const torch::Tensor& wrist) const {
    auto eye = torch::eye(3).expand({1, 16, 3, 3}).clone();
    auto rrot = eye.clone();
    rrot[0][0] = palm_down;
    auto crot = torch::eye(3).unsqueeze(0);
    auto ct = torch::tensor({0.f, 0.f, cube->rest_height()}).unsqueeze(0);
    return HoiSequence::from_components(eye, torch::tensor({{1.f, 1.f, 1.f}}), rrot, wrist.view({1, 3}),
                                        torch::zeros({1}), crot, ct, "cube");
  }

  // The wrist position that puts the palm-down hand's lowest vertex at (0, 0, z).
  torch::Tensor wrist_with_lowest_vertex_at(float z) const {
    auto v = torch::matmul(right->template_vertices(), palm_down.t());  // [V,3], wrist at the origin
    auto lowest = v[v.select(1, 2).argmin()];                           // [3]
    return torch::tensor({0.f, 0.f, z}) - lowest;
  }
};

}  // namespace

TEST(SequenceGeometry, FarHandsNeitherTouchNorPenetrate) {
  CubeScene scene;
  auto posed = pose_sequence(scene.frame(torch::tensor({0.5f, 0.5f, 0.5f})), *scene.left, *scene.right);
  EXPECT_EQ(posed.vertices[1].sizes(), (std::vector<int64_t>{1, 1360, 3}));
  auto m = measure_frames(posed, *scene.cube);
  EXPECT_EQ(m.penetration_m[1][0].item<float>(), 0.f);
  EXPECT_GT(m.distance_m[1][0].item<float>(), 0.3f);
  EXPECT_FALSE(m.contact[0][0].item<bool>());
  EXPECT_FALSE(m.contact[1][0].item<bool>());
  EXPECT_EQ(interpenetration_volume(posed, *scene.right, Side::kRight, 0, *scene.cube), 0.0);
}

TEST(SequenceGeometry, PalmResting2mmAboveTheCubeTouchesWithoutPenetrating) {
  CubeScene scene;
  const float top = 0.06f;  // the 6 cm cube rests on z = 0
  auto wrist = scene.wrist_with_lowest_vertex_at(top + 0.002f);
  auto posed = pose_sequence(scene.frame(wrist), *scene.left, *scene.right);
  auto m = measure_frames(posed, *scene.cube);
  EXPECT_NEAR(m.distance_m[1][0].item<float>(), 0.002f, 3e-4f);
  EXPECT_EQ(m.penetration_m[1][0].item<float>(), 0.f);
  EXPECT_TRUE(m.contact[1][0].item<bool>());
  EXPECT_FALSE(m.contact[0][0].item<bool>());
}

TEST(SequenceGeometry, HandSunkIntoTheCubePenetratesWithVolume) {
  CubeScene scene;
  // The lowest hand point 2 cm below the centre of the cube's top face.
  auto wrist = scene.wrist_with_lowest_vertex_at(0.04f);
  auto posed = pose_sequence(scene.frame(wrist), *scene.left, *scene.right);
  auto m = measure_frames(posed, *scene.cube);
  EXPECT_NEAR(m.penetration_m[1][0].item<float>(), 0.02f, 2e-3f);
  EXPECT_TRUE(m.contact[1][0].item<bool>());
  double v = interpenetration_volume(posed, *scene.right, Side::kRight, 0, *scene.cube);
  EXPECT_GT(v, 5e-7);    // more than 0.5 cm^3 of the hand is inside the cube
  EXPECT_LT(v, 7.2e-5);  // and less than the 6 x 6 x 2 cm slab it sank into
  EXPECT_THROW(interpenetration_volume(posed, *scene.right, Side::kRight, 3, *scene.cube), hoi::Error);
}

TEST(SequenceGeometry, HandMeshIsClosedForTheVolumeTest) {
  CubeScene scene;
  // interpenetration_volume tests "inside the hand" by winding number: the mesh must be closed
  // (its texture seams split vertices, which boundary_edges welds).
  auto mesh = scene.right->mesh(scene.right->template_vertices());
  EXPECT_TRUE(hoi::geometry::boundary_edges(mesh).empty());
  auto kp = scene.right->rest_keypoints();
  auto palm = (kp[0] + kp[hoi::hand::kMiddleMcp]) * 0.5f;  // between the wrist and the middle MCP
  hoi::geometry::Vec3f p{palm[0].item<float>(), palm[1].item<float>(), palm[2].item<float>()};
  EXPECT_GT(hoi::geometry::winding_number(mesh, p), 0.5);
  hoi::geometry::Vec3f behind{0.05f, 0, 0};  // forearm side of the right wrist
  EXPECT_LT(hoi::geometry::winding_number(mesh, behind), 0.5);
}
