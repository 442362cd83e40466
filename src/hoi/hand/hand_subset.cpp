#include "hoi/hand/hand_subset.h"

#include <torch/torch.h>

#include <algorithm>
#include <cmath>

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

PosedSkeleton pose_skeleton_values(const HandSubset& h, const torch::Tensor& rot6d, const torch::Tensor& translation) {
  check(rot6d.dim() == 3 && rot6d.size(1) == kNumJoints && rot6d.size(2) == 6 && translation.dim() == 2 &&
            translation.size(0) == rot6d.size(0) && translation.size(1) == 3,
        "pose_skeleton_values: expects rot6d [N, 16, 6] and translation [N, 3], got " + c10::str(rot6d.sizes()) +
            " and " + c10::str(translation.sizes()));
  for (const auto* x : {&rot6d, &translation})
    check(x->device().is_cpu() && x->scalar_type() == torch::kFloat,
          "pose_skeleton_values: takes CPU float32 tensors; use pose_subset for other devices and dtypes");
  const int64_t N = rot6d.size(0);
  const auto r6 = rot6d.contiguous(), tr = translation.contiguous();
  const auto J = h.rest_joints.contiguous(), tips = h.rest_tips.contiguous();
  PosedSkeleton out;
  out.keypoints = torch::empty({N, kNumKeypoints, 3}, torch::kFloat);
  out.transforms = torch::empty({N, kNumJoints, 12}, torch::kFloat);
  const float *r = r6.data_ptr<float>(), *t = tr.data_ptr<float>(), *j = J.data_ptr<float>(),
              *tp = tips.data_ptr<float>();
  float *kp = out.keypoints.data_ptr<float>(), *A = out.transforms.data_ptr<float>();
  const auto& parents = mano_parents();
  const auto& tip_parent = tip_parents();
  float R[kNumJoints][9], p[kNumJoints][3];
  for (int64_t n = 0; n < N; ++n) {
    const float* tn = t + n * 3;
    for (int q = 0; q < kNumJoints; ++q) {
      // 6D -> matrix (rot6d_to_matrix): the two columns Gram-Schmidt orthonormalised, then their cross.
      const float* c = r + (n * kNumJoints + q) * 6;
      float a1[3] = {c[0], c[2], c[4]}, a2[3] = {c[1], c[3], c[5]};
      float l1 = std::max(std::sqrt(a1[0] * a1[0] + a1[1] * a1[1] + a1[2] * a1[2]), 1e-12f);
      float b1[3] = {a1[0] / l1, a1[1] / l1, a1[2] / l1};
      const float d = b1[0] * a2[0] + b1[1] * a2[1] + b1[2] * a2[2];
      float u[3] = {a2[0] - d * b1[0], a2[1] - d * b1[1], a2[2] - d * b1[2]};
      float l2 = std::max(std::sqrt(u[0] * u[0] + u[1] * u[1] + u[2] * u[2]), 1e-12f);
      float b2[3] = {u[0] / l2, u[1] / l2, u[2] / l2};
      float b3[3] = {b1[1] * b2[2] - b1[2] * b2[1], b1[2] * b2[0] - b1[0] * b2[2], b1[0] * b2[1] - b1[1] * b2[0]};
      float local[9] = {b1[0], b2[0], b3[0], b1[1], b2[1], b3[1], b1[2], b2[2], b3[2]};
      const int par = parents[static_cast<size_t>(q)];
      if (par < 0) {
        std::copy(local, local + 9, R[q]);
        for (int i = 0; i < 3; ++i) p[q][i] = j[q * 3 + i];
      } else {
        // G_q = G_parent T(J_q - J_parent) R_q
        for (int i = 0; i < 3; ++i)
          for (int k = 0; k < 3; ++k)
            R[q][i * 3 + k] =
                R[par][i * 3] * local[k] + R[par][i * 3 + 1] * local[3 + k] + R[par][i * 3 + 2] * local[6 + k];
        for (int i = 0; i < 3; ++i) {
          float s = p[par][i];
          for (int k = 0; k < 3; ++k) s += R[par][i * 3 + k] * (j[q * 3 + k] - j[par * 3 + k]);
          p[q][i] = s;
        }
      }
      float* kq = kp + (n * kNumKeypoints + q) * 3;
      float* Aq = A + (n * kNumJoints + q) * 12;
      for (int i = 0; i < 3; ++i) {
        kq[i] = p[q][i] + tn[i];
        float off = p[q][i] + tn[i];
        for (int k = 0; k < 3; ++k) {
          Aq[i * 4 + k] = R[q][i * 3 + k];
          off -= R[q][i * 3 + k] * j[q * 3 + k];
        }
        Aq[i * 4 + 3] = off;
      }
    }
    for (int e = 0; e < kNumTips; ++e) {
      const int par = tip_parent[static_cast<size_t>(e)];
      float* ke = kp + (n * kNumKeypoints + kNumJoints + e) * 3;
      for (int i = 0; i < 3; ++i) {
        float s = p[par][i] + tn[i];
        for (int k = 0; k < 3; ++k) s += R[par][i * 3 + k] * (tp[e * 3 + k] - j[par * 3 + k]);
        ke[i] = s;
      }
    }
  }
  return out;
}

void skin_vertex_values(const HandSubset& h, int64_t v, const float* transforms, float out[3]) {
  const float* w = h.weights.data_ptr<float>() + v * kNumJoints;
  const float* x = h.rest_vertices.data_ptr<float>() + v * 3;
  float T[12] = {0};
  for (int q = 0; q < kNumJoints; ++q) {
    if (w[q] == 0.f) continue;
    for (int i = 0; i < 12; ++i) T[i] += w[q] * transforms[q * 12 + i];
  }
  for (int i = 0; i < 3; ++i) out[i] = T[i * 4] * x[0] + T[i * 4 + 1] * x[1] + T[i * 4 + 2] * x[2] + T[i * 4 + 3];
}

}  // namespace hoi::hand
