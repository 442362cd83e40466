// Tests of the hand module: loading both WebXR hands, MANO-semantics kinematics and skinning,
// the canonical frame and its mirror symmetry, anatomy and limits, named poses, the MANO loader.
#include <gtest/gtest.h>
#include <tiny_gltf.h>
#include <torch/torch.h>

#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <map>
#include <memory>
#include <string>

#include "fake_mano.h"
#include "hoi/core/assets.h"
#include "hoi/core/error.h"
#include "hoi/core/files.h"
#include "hoi/geometry/rotation.h"
#include "hoi/hand/hand_model.h"
#include "hoi/hand/mano_convert.h"
#include "hoi/hand/mano_hand.h"
#include "hoi/hand/poses.h"
#include "hoi/hand/webxr_hand.h"
#include "hoi/io/npy.h"
#include "hoi/io/pickle.h"
#include "hoi/io/safetensors.h"
#include "test_support.h"

namespace {

using namespace hoi::hand;
constexpr double kPi = 3.14159265358979323846;

using hoi::test_support::fake_mano_arrays;
using hoi::test_support::webxr;

torch::Tensor identity_pose(int64_t B, torch::Dtype dtype = torch::kFloat) {
  return torch::eye(3, dtype).expand({B, kNumJoints, 3, 3}).clone();  // [B, 16, 3, 3]
}

// Runs `fn` and returns the hoi::Error message it throws ("" when it does not throw).
template <typename Fn>
std::string error_of(Fn fn) {
  try {
    fn();
  } catch (const hoi::Error& e) {
    return e.what();
  }
  return "";
}

// A naive MANO reference: 4x4 transforms joint by joint, then per-joint blending.
torch::Tensor reference_lbs(const torch::Tensor& R, const torch::Tensor& J, const torch::Tensor& v,
                            const torch::Tensor& w) {
  auto T = [](const torch::Tensor& rot, const torch::Tensor& t) {
    auto m = torch::eye(4, torch::kDouble);
    m.slice(0, 0, 3).slice(1, 0, 3).copy_(rot);
    m.slice(0, 0, 3).select(1, 3).copy_(t);
    return m;
  };
  std::vector<torch::Tensor> G(kNumJoints);
  for (int j = 0; j < kNumJoints; ++j) {
    const int p = mano_parents()[static_cast<size_t>(j)];
    G[static_cast<size_t>(j)] = p < 0 ? T(R[j], J[j]) : torch::matmul(G[static_cast<size_t>(p)], T(R[j], J[j] - J[p]));
  }
  auto vh = torch::cat({v, torch::ones({v.size(0), 1}, torch::kDouble)}, 1);  // [V, 4]
  auto out = torch::zeros({v.size(0), 4}, torch::kDouble);
  for (int j = 0; j < kNumJoints; ++j) {
    auto A = torch::matmul(G[static_cast<size_t>(j)], T(torch::eye(3, torch::kDouble), -J[j]));
    out += w.select(1, j).unsqueeze(1) * torch::matmul(vh, A.t());
  }
  return out.slice(1, 0, 3);
}

// ---- WebXR hand --------------------------------------------------------------------------

TEST(WebxrHand, BothSidesLoadWithManoTopology) {
  REQUIRE_WEBXR_ASSETS();
  for (Side side : {Side::kLeft, Side::kRight}) {
    const HandModel& m = webxr(side);
    EXPECT_EQ(m.kind(), "webxr");
    EXPECT_EQ(m.side(), side);
    EXPECT_EQ(m.num_vertices(), 1360);
    EXPECT_EQ(m.num_faces(), 2314);
    EXPECT_EQ(m.template_vertices().sizes(), (std::vector<int64_t>{1360, 3}));
    EXPECT_EQ(m.faces().scalar_type(), torch::kLong);
    EXPECT_EQ(m.skinning_weights().sizes(), (std::vector<int64_t>{1360, 16}));
    EXPECT_EQ(m.rest_joints().sizes(), (std::vector<int64_t>{16, 3}));
    EXPECT_EQ(m.rest_keypoints().sizes(), (std::vector<int64_t>{21, 3}));
    EXPECT_LT((m.skinning_weights().sum(1) - 1).abs().max().item<float>(), 1e-5);
    EXPECT_GE(m.faces().min().item<int64_t>(), 0);
    EXPECT_LT(m.faces().max().item<int64_t>(), 1360);
    // Every MANO joint drives some vertices (the metacarpals folded into the wrist).
    EXPECT_GT(m.skinning_weights().sum(0).min().item<float>(), 10.0f);
    auto o = m.forward(identity_pose(1));
    EXPECT_EQ(o.keypoints.sizes(), (std::vector<int64_t>{1, 21, 3}));
    EXPECT_EQ(o.joints.sizes(), (std::vector<int64_t>{1, 16, 3}));
  }
}

TEST(WebxrHand, RestPoseReproducesTemplate) {
  REQUIRE_WEBXR_ASSETS();
  for (Side side : {Side::kLeft, Side::kRight}) {
    const HandModel& m = webxr(side);
    auto o = m.forward(identity_pose(2));
    EXPECT_LE((o.vertices - m.template_vertices()).abs().max().item<float>(), 1e-6);
    EXPECT_LE((o.joints - m.rest_joints()).abs().max().item<float>(), 1e-6);
    EXPECT_LE((o.keypoints - m.rest_keypoints()).abs().max().item<float>(), 1e-6);
  }
}

TEST(WebxrHand, TemplateIsTheDisplayedMeshInTheCanonicalFrame) {
  REQUIRE_WEBXR_ASSETS();
  // The asset's bind matrices invert its joint nodes, so the displayed mesh is POSITION itself:
  // the template must be POSITION moved rigidly by canonical_from_file.
  tinygltf::Model g;
  tinygltf::TinyGLTF loader;
  std::string err, warn;
  const std::string path = hoi::asset_path("hand/right.glb");
  ASSERT_TRUE(loader.LoadBinaryFromFile(&g, &err, &warn, path)) << err;
  const tinygltf::Accessor& acc = g.accessors[static_cast<size_t>(g.meshes[0].primitives[0].attributes.at("POSITION"))];
  const tinygltf::BufferView& view = g.bufferViews[static_cast<size_t>(acc.bufferView)];
  ASSERT_EQ(acc.componentType, TINYGLTF_COMPONENT_TYPE_FLOAT);
  auto raw = torch::from_blob(const_cast<unsigned char*>(g.buffers[0].data.data() + view.byteOffset + acc.byteOffset),
                              {static_cast<int64_t>(acc.count), 3}, torch::kFloat)
                 .clone();  // [V, 3]
  auto* m = dynamic_cast<const WebxrHandModel*>(&webxr(Side::kRight));
  ASSERT_NE(m, nullptr);
  auto R = m->canonical_from_file_rotation();
  EXPECT_LT((torch::matmul(R, R.t()) - torch::eye(3)).abs().max().item<float>(), 1e-6);
  EXPECT_NEAR(torch::det(R).item<float>(), 1.0f, 1e-6);  // a rotation, not a reflection
  auto expected = torch::matmul(raw - m->file_wrist(), R.t());
  EXPECT_LE((m->template_vertices() - expected).abs().max().item<float>(), 1e-6);
  EXPECT_NEAR(m->file_wrist()[1].item<float>(), 0.0558f, 1e-3);  // the file's wrist node
}

TEST(WebxrHand, CanonicalFrameMatchesManoOrientation) {
  REQUIRE_WEBXR_ASSETS();
  const HandModel& m = webxr(Side::kRight);
  auto kp = m.rest_keypoints();
  EXPECT_LT(kp[kWrist].abs().max().item<float>(), 1e-7);  // wrist at the origin
  const float span = (kp[kMiddleTip] - kp[kWrist]).norm().item<float>();
  EXPECT_GT(span, 0.15f);
  EXPECT_LT(span, 0.22f);
  EXPECT_LT(kp[kMiddleTip][0].item<float>(), -0.15f);  // fingers along -x
  EXPECT_LT(std::abs(kp[kMiddleMcp][1].item<float>()), 1e-6);
  EXPECT_LT(std::abs(kp[kMiddleMcp][2].item<float>()), 1e-6);
  EXPECT_GT(kp[kThumbTip][2].item<float>(), 0.05f);   // thumb on the +z side
  EXPECT_LT(kp[kThumbTip][1].item<float>(), -0.03f);  // and in front of the palm (-y)
  EXPECT_GT(kp[kIndexMcp][2].item<float>(), kp[kPinkyMcp][2].item<float>());
  const HandModel& l = webxr(Side::kLeft);
  EXPECT_GT(l.rest_keypoints()[kMiddleTip][0].item<float>(), 0.15f);  // left fingers along +x
}

TEST(WebxrHand, TranslationIsTheWristPosition) {
  REQUIRE_WEBXR_ASSETS();
  const HandModel& m = webxr(Side::kRight);
  auto aa = torch::randn({3, 16, 3}) * 0.3;
  auto t = torch::tensor({{0.1f, 0.2f, 0.3f}, {-1.f, 0.f, 0.5f}, {0.f, 0.f, 0.f}});
  auto a = m.forward_axis_angle(aa, t);
  auto b = m.forward_axis_angle(aa);
  EXPECT_LE((a.joints.select(1, kWrist) - t).abs().max().item<float>(), 1e-6);
  EXPECT_LE((a.vertices - b.vertices - t.unsqueeze(1)).abs().max().item<float>(), 1e-6);
  // Frames are independent: frame 1 alone gives the same result as in the batch.
  auto one = m.forward_axis_angle(aa.narrow(0, 1, 1), t.narrow(0, 1, 1));
  EXPECT_LE((one.vertices[0] - a.vertices[1]).abs().max().item<float>(), 1e-6);
}

TEST(WebxrHand, IndexMcpBendRotatesTheFingerTowardThePalm) {
  REQUIRE_WEBXR_ASSETS();
  const HandModel& m = webxr(Side::kRight);
  auto angles = torch::zeros({1, 16, 3});
  angles[0][kIndexMcp][2] = kPi / 2;
  auto o = m.forward_angles(angles);
  auto rest = m.rest_keypoints();
  auto kp = o.keypoints[0];
  EXPECT_LE((kp[kIndexMcp] - rest[kIndexMcp]).norm().item<float>(), 1e-6);  // pivot stays
  for (int k : {kIndexPip, kIndexDip, kIndexTip})
    EXPECT_NEAR((kp[k] - kp[kIndexMcp]).norm().item<float>(), (rest[k] - rest[kIndexMcp]).norm().item<float>(), 1e-6);
  auto before = rest[kIndexPip] - rest[kIndexMcp], after = kp[kIndexPip] - kp[kIndexMcp];
  const float cos = (before * after).sum().item<float>() / (before.norm() * after.norm()).item<float>();
  EXPECT_NEAR(cos, 0.0f, 1e-5);  // the bend axis is perpendicular to the bone: exactly 90°
  EXPECT_LT(kp[kIndexTip][1].item<float>(), rest[kIndexMcp][1].item<float>() - 0.06f);  // palm side
  EXPECT_GT(kp[kIndexTip][0].item<float>(), rest[kIndexPip][0].item<float>());          // curled back
  // Other fingers do not move.
  EXPECT_LE((kp[kMiddleTip] - rest[kMiddleTip]).norm().item<float>(), 1e-6);
  EXPECT_LE((kp[kThumbTip] - rest[kThumbTip]).norm().item<float>(), 1e-6);
}

TEST(WebxrHand, LeftIsTheMirrorImageOfRight) {
  REQUIRE_WEBXR_ASSETS();
  const HandModel& r = webxr(Side::kRight);
  const HandModel& l = webxr(Side::kLeft);
  auto mirror = torch::tensor({-1.f, 1.f, 1.f});
  // Rest meshes: nearest-neighbour distance of the mirrored right hand to the left hand.
  auto d = torch::cdist(r.template_vertices() * mirror, l.template_vertices());  // [V, V]
  EXPECT_LT(std::get<0>(d.min(1)).max().item<float>(), 1e-3);
  EXPECT_LT(std::get<0>(d.min(0)).max().item<float>(), 1e-3);
  // Skeletons agree within a few millimetres (the two files' rigs differ slightly).
  EXPECT_LT((r.rest_keypoints() * mirror - l.rest_keypoints()).norm(2, 1).max().item<float>(), 5e-3);
  // The anatomy is mirror-consistent: equal angles give mirror-image poses.
  for (const auto& pose : pose_names()) {
    auto a = pose_angles(pose).unsqueeze(0);
    auto kr = r.forward_angles(a).keypoints[0], kl = l.forward_angles(a).keypoints[0];
    EXPECT_LT((kr * mirror - kl).norm(2, 1).max().item<float>(), 8e-3) << pose;
  }
}

TEST(WebxrHand, LoadingTheOtherSideIsRejected) {
  REQUIRE_WEBXR_ASSETS();
  const std::string msg = error_of([] { WebxrHandModel::load(hoi::asset_path("hand/left.glb"), Side::kRight); });
  EXPECT_NE(msg.find("left hand"), std::string::npos) << msg;
  EXPECT_NE(msg.find("left.glb"), std::string::npos) << msg;
  const std::string missing = error_of([] { WebxrHandModel::load("/nonexistent/hand.glb", Side::kRight); });
  EXPECT_NE(missing.find("/nonexistent/hand.glb"), std::string::npos) << missing;
}

TEST(WebxrHand, GradientsFlowFromVerticesToRotations) {
  REQUIRE_WEBXR_ASSETS();
  const HandModel& m = webxr(Side::kRight);
  auto aa = (torch::randn({2, 16, 3}) * 0.2).requires_grad_(true);
  auto t = torch::zeros({2, 3}, torch::requires_grad());
  auto o = m.forward_axis_angle(aa, t);
  (o.vertices.pow(2).sum() + o.keypoints.sum()).backward();
  ASSERT_TRUE(aa.grad().defined());
  EXPECT_TRUE(torch::isfinite(aa.grad()).all().item<bool>());
  EXPECT_GT(aa.grad().abs().min().item<float>(), 0.0f);  // every joint of every frame matters
  EXPECT_TRUE(torch::isfinite(t.grad()).all().item<bool>());

  // The analytic gradient matches central differences (float64).
  auto x = (torch::randn({1, 16, 3}, torch::kDouble) * 0.3).requires_grad_(true);
  auto P = torch::randn({1, m.num_vertices(), 3}, torch::kDouble);
  auto f = [&](const torch::Tensor& a) { return (m.forward_angles(a).vertices * P).sum(); };
  f(x).backward();
  for (int j : {kWrist, kIndexMcp, kRingPip, kThumbCmc}) {
    for (int c = 0; c < 3; ++c) {
      auto e = torch::zeros_like(x);
      e[0][j][c] = 1e-6;
      const double num = (f(x.detach() + e) - f(x.detach() - e)).item<double>() / 2e-6;
      EXPECT_NEAR(x.grad()[0][j][c].item<double>(), num, 1e-6) << "joint " << j << " axis " << c;
    }
  }
}

// ---- anatomy, limits and poses ---------------------------------------------------------

TEST(Anatomy, AxesFollowTheDocumentedConventions) {
  REQUIRE_WEBXR_ASSETS();
  for (Side side : {Side::kLeft, Side::kRight}) {
    const HandModel& m = webxr(side);
    const auto& axes = m.anatomy().axes();  // [16, 3, 3]
    auto eye = torch::eye(3).expand({16, 3, 3});
    EXPECT_LT((torch::matmul(axes.transpose(1, 2), axes) - eye).abs().max().item<float>(), 1e-5);
    const float s = side == Side::kRight ? 1.f : -1.f;
    // Finger flexion turns about +z on the right hand and -z on the left (MANO's convention).
    for (int j : {kIndexMcp, kMiddlePip, kRingDip, kPinkyMcp})
      EXPECT_GT(s * axes[j][2][2].item<float>(), 0.9f) << side_name(side) << " joint " << j;
    auto rest = m.rest_keypoints();
    // Positive spread moves the index toward the thumb side (+z) on both hands.
    auto a = torch::zeros({1, 16, 3});
    a[0][kIndexMcp][1] = 0.2;
    EXPECT_GT((m.forward_angles(a).keypoints[0][kIndexTip][2] - rest[kIndexTip][2]).item<float>(), 0.005f);
    // Positive thumb CMC spread moves the thumb out of the palm plane, toward -y.
    a = torch::zeros({1, 16, 3});
    a[0][kThumbCmc][1] = 0.5;
    EXPECT_LT((m.forward_angles(a).keypoints[0][kThumbTip][1] - rest[kThumbTip][1]).item<float>(), -0.01f);
    // Positive thumb bend moves the thumb tip across the palm, toward the pinky (-z).
    a = torch::zeros({1, 16, 3});
    a[0][kThumbMcp][2] = 0.8;
    EXPECT_LT((m.forward_angles(a).keypoints[0][kThumbTip][2] - rest[kThumbTip][2]).item<float>(), -0.01f);
  }
}

TEST(Anatomy, AnglesRoundTripThroughRotations) {
  REQUIRE_WEBXR_ASSETS();
  const HandAnatomy& an = webxr(Side::kRight).anatomy();
  auto angles = torch::rand({4, 16, 3}) * 1.2 - 0.4;  // |angle| well below pi
  auto back = an.from_rotations(an.to_rotations(angles));
  EXPECT_LT((back - angles).abs().max().item<float>(), 1e-4);
  // Joint 0 is the global orientation as a plain axis-angle.
  auto R0 = an.to_rotations(angles).select(1, 0);
  EXPECT_LT((R0 - hoi::geometry::axis_angle_to_matrix(angles.select(1, 0))).abs().max().item<float>(), 1e-6);
}

TEST(Anatomy, ClampEnforcesTheJointLimits) {
  REQUIRE_WEBXR_ASSETS();
  const HandAnatomy& an = webxr(Side::kRight).anatomy();
  const double deg = kPi / 180;
  EXPECT_NEAR(an.upper()[kIndexMcp][2].item<float>(), 90 * deg, 1e-6);
  EXPECT_NEAR(an.lower()[kIndexMcp][2].item<float>(), 0, 1e-6);
  EXPECT_NEAR(an.upper()[kThumbCmc][1].item<float>(), 45 * deg, 1e-6);
  EXPECT_NEAR(an.lower()[kThumbCmc][1].item<float>(), -15 * deg, 1e-6);
  EXPECT_NEAR(an.upper()[kThumbCmc][0].item<float>(), 45 * deg, 1e-6);
  EXPECT_NEAR(an.upper()[kMiddleMcp][1].item<float>(), 5 * deg, 1e-6);

  auto a = torch::zeros({16, 3});
  a[kIndexMcp][2] = -0.5;  // bent backwards
  a[kIndexPip][2] = 2.0;   // past 90°
  a[kIndexPip][0] = 0.3;   // a hinge does not twist
  a[kThumbCmc][1] = 0.2;   // inside the limits
  a[kWrist][0] = 3.0;      // global orientation is free
  auto c = an.clamp(a);
  EXPECT_FLOAT_EQ(c[kIndexMcp][2].item<float>(), 0.f);
  EXPECT_NEAR(c[kIndexPip][2].item<float>(), 90 * deg, 1e-6);
  EXPECT_FLOAT_EQ(c[kIndexPip][0].item<float>(), 0.f);
  EXPECT_FLOAT_EQ(c[kThumbCmc][1].item<float>(), 0.2f);
  EXPECT_FLOAT_EQ(c[kWrist][0].item<float>(), 3.f);
  EXPECT_NEAR(an.limit_violation(a).item<float>(), 0.5 + (2.0 - 90 * deg) + 0.3, 1e-5);
  EXPECT_FLOAT_EQ(an.limit_violation(c).item<float>(), 0.f);
  // The violation is a usable energy: its gradient pushes back inside.
  auto x = a.clone().requires_grad_(true);
  an.limit_violation(x).backward();
  EXPECT_FLOAT_EQ(x.grad()[kIndexMcp][2].item<float>(), -1.f);
  EXPECT_FLOAT_EQ(x.grad()[kIndexPip][2].item<float>(), 1.f);
  EXPECT_FLOAT_EQ(x.grad()[kThumbCmc][1].item<float>(), 0.f);
}

TEST(Poses, NamedPosesAreWithinLimitsAndLookRight) {
  REQUIRE_WEBXR_ASSETS();
  for (Side side : {Side::kLeft, Side::kRight}) {
    const HandModel& m = webxr(side);
    for (const auto& name : pose_names())
      EXPECT_FLOAT_EQ(m.anatomy().limit_violation(pose_angles(name)).item<float>(), 0.f) << name;
    auto rest = m.rest_keypoints();

    auto pinch = m.forward_angles(pose_angles("pinch").unsqueeze(0)).keypoints[0];
    EXPECT_LT((pinch[kThumbTip] - pinch[kIndexTip]).norm().item<float>(), 0.015f);

    auto fist = m.forward_angles(pose_angles("fist").unsqueeze(0));
    auto kp = fist.keypoints[0];
    // Fingertips end near the palm, on its front (-y) side, close to the knuckles' line.
    for (int tip : {kIndexTip, kMiddleTip, kRingTip, kPinkyTip}) {
      EXPECT_LT(kp[tip][1].item<float>(), -0.02f) << tip;
      EXPECT_LT(std::abs(kp[tip][0].item<float>()), std::abs(rest[kIndexMcp][0].item<float>())) << tip;
    }
    const auto palm = (kp[kWrist] + kp[kIndexMcp] + kp[kMiddleMcp] + kp[kRingMcp] + kp[kPinkyMcp]) / 5;
    for (int tip : {kMiddleTip, kRingTip, kPinkyTip}) EXPECT_LT((kp[tip] - palm).norm().item<float>(), 0.045f) << tip;
    // The thumb lies across the curled index and middle fingers, not beside them.
    EXPECT_LT((kp[kThumbTip] - (kp[kMiddlePip] + kp[kMiddleDip]) / 2).norm().item<float>(), 0.03f);

    auto power = m.forward_angles(pose_angles("power").unsqueeze(0)).keypoints[0];
    EXPECT_LT((power[kThumbTip] - power[kMiddleTip]).norm().item<float>(), 0.03f);
  }
  const std::string msg = error_of([] { pose_angles("wave"); });
  EXPECT_NE(msg.find("wave"), std::string::npos);
  EXPECT_NE(msg.find("fist"), std::string::npos);
}

// ---- MANO loader ---------------------------------------------------------------------------

std::string write_mano(const std::string& name, const std::map<std::string, torch::Tensor>& arrays) {
  const std::string path = (std::filesystem::path(testing::TempDir()) / name).string();
  hoi::io::save_safetensors(path, arrays);
  return path;
}

TEST(ManoHand, LoadsAndMatchesMano) {
  const auto arrays = fake_mano_arrays();
  auto m = load_hand_model("mano", "right", write_mano("mano_ok.safetensors", arrays));
  ASSERT_EQ(m->kind(), "mano");
  EXPECT_EQ(m->num_vertices(), 778);
  EXPECT_EQ(m->num_faces(), 1538);
  EXPECT_EQ(m->num_betas(), 10);
  const auto& v_template = arrays.at("v_template");

  // Rest pose with betas 0 is the template; joints are the regressed ones, tips are vertices.
  auto o = m->forward(identity_pose(2), {}, torch::zeros({2, 10}));
  EXPECT_LE((o.vertices - v_template).abs().max().item<float>(), 1e-6);
  EXPECT_LE((o.joints[0] - v_template.narrow(0, 0, 16)).abs().max().item<float>(), 1e-6);
  EXPECT_LE((o.keypoints[0][kThumbTip] - v_template[745]).abs().max().item<float>(), 1e-6);
  EXPECT_LE((o.keypoints[0][kPinkyTip] - v_template[673]).abs().max().item<float>(), 1e-6);

  // Shape blend shapes at the rest pose.
  auto betas = torch::randn({1, 10});
  auto shaped = v_template + torch::einsum("vck,k->vc", {arrays.at("shapedirs").to(torch::kFloat), betas[0]});
  EXPECT_LE((m->forward(identity_pose(1), {}, betas).vertices[0] - shaped).abs().max().item<float>(), 1e-5);

  // A full pose against a naive reference with pose blend shapes and 4x4 transforms.
  auto aa = torch::randn({1, 16, 3}, torch::kDouble) * 0.4;
  auto R = hoi::geometry::axis_angle_to_matrix(aa);  // [1, 16, 3, 3]
  auto betas64 = betas.to(torch::kDouble);
  auto vs = v_template.to(torch::kDouble) + torch::einsum("vck,k->vc", {arrays.at("shapedirs"), betas64[0]});
  auto feature = (R[0].narrow(0, 1, 15) - torch::eye(3, torch::kDouble)).reshape({135});
  auto vp = vs + torch::einsum("vck,k->vc", {arrays.at("posedirs").to(torch::kDouble), feature});
  auto J = torch::matmul(arrays.at("J_regressor").to(torch::kDouble), vs);
  auto expected = reference_lbs(R[0], J, vp, arrays.at("weights").to(torch::kDouble));
  auto t = torch::tensor({{0.3, -0.2, 0.1}}, torch::kDouble);
  auto got = m->forward(R, t, betas64);
  EXPECT_LE((got.vertices[0] - t[0] - expected).abs().max().item<double>(), 1e-7);
  EXPECT_LE((got.keypoints[0][kIndexTip] - got.vertices[0][317]).abs().max().item<double>(), 1e-12);

  const std::string msg = error_of([&] { m->forward(identity_pose(1), {}, torch::zeros({1, 11})); });
  EXPECT_NE(msg.find("betas must have shape [1, <=10]"), std::string::npos) << msg;

  // The PCA pose space: coefficients times components plus the mean.
  auto* mano = dynamic_cast<ManoHandModel*>(m.get());
  ASSERT_NE(mano, nullptr);
  auto coeffs = torch::randn({2, 6});
  auto pose = mano->pca_to_axis_angle(coeffs);
  auto want = torch::matmul(coeffs, arrays.at("hands_components").narrow(0, 0, 6)) + arrays.at("hands_mean");
  EXPECT_LE((pose.reshape({2, 45}) - want).abs().max().item<float>(), 1e-5);
}

TEST(ManoHand, MalformedFilesAreRejectedByName) {
  auto arrays = fake_mano_arrays();
  arrays["shapedirs"] = torch::zeros({778, 3, 9});
  std::string msg = error_of([&] { ManoHandModel::load(write_mano("bad_shape.safetensors", arrays), Side::kRight); });
  EXPECT_NE(msg.find("bad_shape.safetensors"), std::string::npos) << msg;
  EXPECT_NE(msg.find("'shapedirs'"), std::string::npos) << msg;
  EXPECT_NE(msg.find("[778, 3, 10]"), std::string::npos) << msg;

  arrays = fake_mano_arrays();
  arrays.erase("posedirs");
  msg = error_of([&] { ManoHandModel::load(write_mano("missing.safetensors", arrays), Side::kRight); });
  EXPECT_NE(msg.find("'posedirs'"), std::string::npos) << msg;

  arrays = fake_mano_arrays();
  arrays["kintree_table"][0][5] = 0;
  msg = error_of([&] { ManoHandModel::load(write_mano("tree.safetensors", arrays), Side::kRight); });
  EXPECT_NE(msg.find("kintree_table"), std::string::npos) << msg;

  arrays = fake_mano_arrays();
  msg = error_of([&] { ManoHandModel::load(write_mano("side.safetensors", arrays), Side::kLeft); });
  EXPECT_NE(msg.find("right hand"), std::string::npos) << msg;
}

// ---- factory -----------------------------------------------------------------------------

TEST(HandFactory, RejectsUnknownKindsAndSides) {
  std::string msg = error_of([] { load_hand_model("smplx", Side::kRight); });
  EXPECT_NE(msg.find("unknown hand model 'smplx'"), std::string::npos) << msg;
  msg = error_of([] { load_hand_model("webxr", "middle"); });
  EXPECT_NE(msg.find("'middle'"), std::string::npos) << msg;
  msg = error_of([] { load_hand_model("mano", Side::kRight); });
  EXPECT_NE(msg.find("MANO_RIGHT"), std::string::npos) << msg;
}

TEST(WebxrHand, ForwardRejectsBadInputs) {
  REQUIRE_WEBXR_ASSETS();
  std::string msg = error_of([] { webxr(Side::kRight).forward(torch::zeros({2, 15, 3, 3})); });
  EXPECT_NE(msg.find("[B, 16, 3, 3]"), std::string::npos) << msg;
  msg = error_of([] { webxr(Side::kRight).forward(identity_pose(1), {}, torch::zeros({1, 10})); });
  EXPECT_NE(msg.find("no shape space"), std::string::npos) << msg;
  msg = error_of([] { webxr(Side::kRight).forward(identity_pose(2), torch::zeros({3, 3})); });
  EXPECT_NE(msg.find("translation must have shape [2, 3]"), std::string::npos) << msg;
}


// MANO's pickles hold chumpy and scipy.sparse objects; a look-alike built by real pickle (with
// stand-in classes of those names) converts to the arrays it was made from, in protocols 0 and 2.
TEST(ManoHand, ConvertsManoPicklesWithoutRunningThem) {
  const std::string python = hoi::test_support::python_with_numpy();
  if (python.empty()) GTEST_SKIP() << "no python3 with numpy to write the stand-in MANO pickle";
  const auto dir = std::filesystem::path(testing::TempDir()) / "mano_pkl";
  std::filesystem::create_directories(dir);
  const auto arrays = fake_mano_arrays();
  for (const auto& [k, v] : arrays) hoi::io::save_npy((dir / (k + ".npy")).string(), v);
  const std::string script =
      "import numpy as np, pickle, sys, types\n"
      "d, proto, out = sys.argv[1], int(sys.argv[2]), sys.argv[3]\n"
      "def module(name, cls):\n"
      "    parts = name.split('.')\n"
      "    for i in range(1, len(parts) + 1): sys.modules.setdefault('.'.join(parts[:i]), types.ModuleType('.'.join(parts[:i])))\n"
      "    c = type(cls, (object,), {}); c.__module__ = name; c.__qualname__ = cls\n"
      "    setattr(sys.modules[name], cls, c); return c\n"
      "Ch = module('chumpy.ch', 'Ch'); Csc = module('scipy.sparse.csc', 'csc_matrix')\n"
      "a = {k: np.load(d + '/' + k + '.npy') for k in ['v_template', 'shapedirs', 'posedirs', 'J_regressor', 'weights',\n"
      "     'kintree_table', 'f', 'hands_components', 'hands_mean']}\n"
      "m = {k: a[k].astype(np.float64) for k in ['v_template', 'posedirs', 'weights', 'hands_components', 'hands_mean']}\n"
      "m['kintree_table'] = a['kintree_table'].astype(np.int64); m['f'] = a['f'].astype(np.uint32)\n"
      "s = Ch(); s.x = a['shapedirs']; s._dirty_vars = set(); m['shapedirs'] = s\n"
      "J = a['J_regressor'].astype(np.float64); j = Csc(); data, idx, ptr = [], [], [0]\n"
      "for c in range(J.shape[1]):\n"
      "    nz = np.nonzero(J[:, c])[0]; idx += list(nz); data += list(J[nz, c]); ptr.append(len(idx))\n"
      "j.data = np.array(data); j.indices = np.array(idx, np.int32); j.indptr = np.array(ptr, np.int32)\n"
      "j._shape = J.shape; j.maxprint = 50; m['J_regressor'] = j; m['bs_style'] = 'lbs'\n"
      "pickle.dump(m, open(out, 'wb'), protocol=proto)\n"
      "if proto == 2:\n"
      "    bad = list(ptr); bad[1] = len(idx) + 1000; j.indptr = np.array(bad, np.int32)\n"
      "    pickle.dump(m, open(d + '/badptr.pkl', 'wb'), protocol=2); j.indptr = np.array(ptr, np.int32)\n"
      "    Evil = module('evil', 'Thing'); e = Evil(); e.x = 1; m['J_regressor'] = e\n"
      "    pickle.dump(m, open(d + '/evil.pkl', 'wb'), protocol=2)\n";
  hoi::write_file_atomic((dir / "make.py").string(), script);
  for (int proto : {0, 2}) {
    const auto pkl = dir / ("MANO_RIGHT_" + std::to_string(proto) + ".pkl");
    ASSERT_EQ(std::system((python + " " + (dir / "make.py").string() + " " + dir.string() + " " + std::to_string(proto) +
                           " " + pkl.string())
                              .c_str()),
              0);
    const auto out = dir / ("out" + std::to_string(proto));
    const auto r = convert_mano_pickle(pkl.string(), out.string());
    EXPECT_EQ(r.side, "right");
    const auto file = hoi::io::load_safetensors(r.path);
    for (const auto& [k, v] : arrays)
      EXPECT_TRUE(torch::allclose(file.at(k).to(torch::kDouble), v.to(torch::kDouble), 1e-5, 1e-6)) << k << " proto " << proto;
    EXPECT_EQ(load_hand_model("mano", "right", r.path)->num_vertices(), 778);
  }
  // A class that is neither chumpy's nor scipy's is refused by name, and nothing is written.
  const auto msg = error_of([&] { convert_mano_pickle((dir / "evil.pkl").string(), (dir / "out_evil").string()); });
  EXPECT_NE(msg.find("refuses the global 'evil.Thing'"), std::string::npos) << msg;
  EXPECT_FALSE(std::filesystem::exists(dir / "out_evil" / "MANO_RIGHT.safetensors"));
  // A sparse matrix whose column pointers run past its data is refused before anything is read there.
  const auto ptr_msg = error_of([&] { convert_mano_pickle((dir / "badptr.pkl").string(), (dir / "out_bad").string()); });
  EXPECT_NE(ptr_msg.find("J_regressor"), std::string::npos) << ptr_msg;
  EXPECT_NE(ptr_msg.find("runs past its data"), std::string::npos) << ptr_msg;
  EXPECT_FALSE(std::filesystem::exists(dir / "out_bad" / "MANO_RIGHT.safetensors"));
  // The same pickle without the record classes asked for is refused too.
  const auto plain = error_of([&] { hoi::io::load_pickle((dir / "MANO_RIGHT_2.pkl").string()); });
  EXPECT_NE(plain.find("chumpy.ch.Ch"), std::string::npos) << plain;
}

}  // namespace
