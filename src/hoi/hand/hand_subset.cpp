#include "hoi/hand/hand_subset.h"

#include <torch/torch.h>

#include <algorithm>

#include "hoi/core/error.h"
#include "hoi/hand/skinning.h"

namespace hoi::hand {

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

HandPoints pose_both_hands(const HandSubset hands[2], const torch::Tensor rotations[2],
                           const torch::Tensor translations[2]) {
  auto l = pose_subset(hands[0], rotations[0], translations[0]);
  auto r = pose_subset(hands[1], rotations[1], translations[1]);
  return {torch::cat({l.vertices, r.vertices}, 1), torch::cat({l.keypoints, r.keypoints}, 1)};
}

}  // namespace hoi::hand
