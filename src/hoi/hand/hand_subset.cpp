#include "hoi/hand/hand_subset.h"

#include <torch/torch.h>

#include <algorithm>

#include "hoi/core/error.h"
#include "hoi/geometry/sdf.h"
#include "hoi/hand/skinning.h"
#include "hoi/hand/topology.h"

namespace hoi::hand {

namespace {
constexpr float kMinSphereRadius = 0.003f;  // thinner spheres add little volume; they are left out

// The inscribed spheres of `model`'s rest mesh along its bones (HandSubset::sphere_*): 3 per bone
// at u = 0, 1/3, 2/3, and on the wrist's five bones at u = 1/4, 1/2, 3/4 (the wrist itself once),
// each kept when its centre lies inside the mesh at least kMinSphereRadius deep.
void add_spheres(const HandModel& model, HandSubset& s) {
  const auto kp = model.rest_keypoints().to(torch::kFloat32).contiguous();
  const float* k = kp.data_ptr<float>();
  std::vector<std::array<int, 2>> bones;
  const auto& parents = mano_parents();
  for (int j = 1; j < kNumJoints; ++j) bones.push_back({parents[static_cast<size_t>(j)], j});
  for (int t = 0; t < kNumTips; ++t) bones.push_back({tip_parents()[static_cast<size_t>(t)], kNumJoints + t});
  std::vector<int64_t> a, b;
  std::vector<float> u;
  a.push_back(kWrist), b.push_back(kWrist), u.push_back(0.f);
  for (const auto& [p, c] : bones) {
    const bool from_wrist = p == kWrist;
    for (int i = 0; i < 3; ++i) {
      a.push_back(p), b.push_back(c);
      u.push_back(from_wrist ? 0.25f * static_cast<float>(i + 1) : static_cast<float>(i) / 3.f);
    }
  }
  const geometry::TriMesh mesh = model.mesh(model.template_vertices());
  std::vector<geometry::Vec3f> centres(a.size());
  for (size_t i = 0; i < a.size(); ++i)
    for (int d = 0; d < 3; ++d) centres[i][d] = (1 - u[i]) * k[3 * a[i] + d] + u[i] * k[3 * b[i] + d];
  const auto w = geometry::winding_numbers(mesh, centres);
  std::vector<int64_t> ka, kb;
  std::vector<float> ku, kr;
  for (size_t i = 0; i < a.size(); ++i) {
    const float r = geometry::unsigned_distance(mesh, centres[i]);
    if (w[i] < 0.5f || r < kMinSphereRadius) continue;
    ka.push_back(a[i]), kb.push_back(b[i]), ku.push_back(u[i]), kr.push_back(r);
  }
  const auto n = static_cast<int64_t>(ka.size());
  s.sphere_a = torch::tensor(ka, torch::kLong);
  s.sphere_b = torch::tensor(kb, torch::kLong);
  s.sphere_u = torch::tensor(ku, torch::kFloat32).view({n});
  s.sphere_radius = torch::tensor(kr, torch::kFloat32).view({n});
}
}  // namespace

HandSubset make_hand_subset(const HandModel& model, int n) {
  const int64_t V = model.num_vertices();
  check(n > 0, "make_hand_subset: needs at least one vertex");
  HandSubset s;
  s.vertex_ids = torch::linspace(0, static_cast<double>(V - 1), std::min<int64_t>(n, V)).round().to(torch::kLong);
  s.rest_vertices = model.template_vertices().index_select(0, s.vertex_ids).to(torch::kFloat32);
  s.weights = model.skinning_weights().index_select(0, s.vertex_ids).to(torch::kFloat32);
  s.rest_joints = model.rest_joints().to(torch::kFloat32);
  s.rest_tips = model.rest_keypoints().narrow(0, 16, 5).to(torch::kFloat32);
  const auto v = model.template_vertices().to(torch::kFloat64);
  const auto f = model.faces();
  auto a = v.index_select(0, f.select(1, 0)), b = v.index_select(0, f.select(1, 1)),
       c = v.index_select(0, f.select(1, 2));
  const double area = 0.5 * torch::cross(b - a, c - a, 1).norm(2, 1).sum().item<double>();
  s.vertex_area_m2 = area / static_cast<double>(s.vertex_ids.size(0));
  add_spheres(model, s);
  return s;
}

HandPoints pose_subset(const HandSubset& h, const torch::Tensor& rotations, const torch::Tensor& translation) {
  auto fk = forward_kinematics(rotations, h.rest_joints);
  HandPoints p;
  auto t = translation.unsqueeze(1);
  p.vertices = skin_vertices(fk, h.rest_joints, h.rest_vertices, h.weights) + t;
  p.keypoints = torch::cat({fk.positions, attach_tips(fk, h.rest_joints, h.rest_tips)}, 1) + t;
  return p;
}

torch::Tensor sphere_centres(const HandSubset& h, const torch::Tensor& keypoints) {
  auto u = h.sphere_u.to(keypoints.options()).view({1, -1, 1});
  return keypoints.index_select(1, h.sphere_a) * (1 - u) + keypoints.index_select(1, h.sphere_b) * u;
}

HandPoints pose_both_hands(const HandSubset hands[2], const torch::Tensor rotations[2],
                           const torch::Tensor translations[2]) {
  auto l = pose_subset(hands[0], rotations[0], translations[0]);
  auto r = pose_subset(hands[1], rotations[1], translations[1]);
  return {torch::cat({l.vertices, r.vertices}, 1), torch::cat({l.keypoints, r.keypoints}, 1)};
}

}  // namespace hoi::hand
