#include "hoi/tokenizer/geometry_loss.h"

#include <torch/torch.h>

#include "hoi/core/error.h"
#include "hoi/data/hoi_sequence.h"
#include "hoi/geometry/rotation.h"
#include "hoi/hand/skinning.h"

namespace hoi::tokenizer {

namespace L = data::layout;

namespace {
constexpr double kCm = 100.0;

// Mean of values over mask; zero (with the graph) when the mask is empty.
torch::Tensor masked_mean(const torch::Tensor& values, const torch::Tensor& mask) {
  auto m = mask.to(values.dtype());
  return (values * m).sum() / m.sum().clamp_min(1.0);
}
}  // namespace

HandSubset make_hand_subset(const hand::HandModel& model, int n) {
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
  auto a = v.index_select(0, f.select(1, 0)), b = v.index_select(0, f.select(1, 1)), c = v.index_select(0, f.select(1, 2));
  const double area = 0.5 * torch::cross(b - a, c - a, 1).norm(2, 1).sum().item<double>();
  s.vertex_area_m2 = area / static_cast<double>(s.vertex_ids.size(0));
  return s;
}

HandPoints pose_subset(const HandSubset& h, const torch::Tensor& rotations, const torch::Tensor& translation) {
  auto fk = hand::forward_kinematics(rotations, h.rest_joints);
  HandPoints p;
  auto t = translation.unsqueeze(1);
  p.vertices = hand::skin_vertices(fk, h.rest_joints, h.rest_vertices, h.weights) + t;
  p.keypoints = torch::cat({fk.positions, hand::attach_tips(fk, h.rest_joints, h.rest_tips)}, 1) + t;
  return p;
}

FramePose split_frames(const torch::Tensor& f) {
  check(f.dim() == 2 && f.size(1) == L::kFrameDim, "split_frames: expects frames [N, 208], got " + c10::str(f.sizes()));
  FramePose p;
  for (int s = 0; s < 2; ++s) {
    const int64_t o = s == 0 ? L::kLeft : L::kRight;
    p.hand_rot[s] = geometry::rot6d_to_matrix(f.narrow(1, o, L::kHandTrans).reshape({-1, L::kJoints, 6}));
    p.hand_trans[s] = f.narrow(1, o + L::kHandTrans, 3);
  }
  p.angle = f.select(1, L::kObject);
  p.rot = geometry::rot6d_to_matrix(f.narrow(1, L::kObject + 1, 6));
  p.trans = f.narrow(1, L::kObject + 7, 3);
  return p;
}

HandPoints pose_both_hands(const HandSubset hands[2], const FramePose& p) {
  auto l = pose_subset(hands[0], p.hand_rot[0], p.hand_trans[0]);
  auto r = pose_subset(hands[1], p.hand_rot[1], p.hand_trans[1]);
  return {torch::cat({l.vertices, r.vertices}, 1), torch::cat({l.keypoints, r.keypoints}, 1)};
}

torch::Tensor keypoint_error_cm(const torch::Tensor& pred, const torch::Tensor& gt) {
  check(pred.sizes() == gt.sizes() && pred.dim() == 3 && pred.size(2) == 3,
        "keypoint_error_cm: decoded and true keypoints must both be [N, J, 3], got " + c10::str(pred.sizes()) +
            " and " + c10::str(gt.sizes()));
  // The norm's gradient is undefined at zero distance; a 1e-12 m² floor keeps it finite there.
  return ((pred - gt).square().sum(2) + 1e-12).sqrt().mean() * kCm;
}

GeometryTerms geometry_losses(const HandPoints& pred, const HandPoints& gt, const SdfFn& pred_sdf,
                              const SdfFn& gt_sdf, double phi_m, double tau_m) {
  check(pred.vertices.sizes() == gt.vertices.sizes() && pred.keypoints.sizes() == gt.keypoints.sizes(),
        "geometry_losses: decoded and ground-truth hand points differ in shape");
  GeometryTerms g;
  // Penetration: decoded vertices inside the decoded object.
  auto d_pred_v = pred_sdf(pred.vertices) * kCm;  // [N, K]
  g.penetration = masked_mean(d_pred_v.pow(2), d_pred_v < 0);

  // Contact approach: keypoints near the surface keep the true distance.
  auto d_pred_k = pred_sdf(pred.keypoints) * kCm;  // [N, 21]
  torch::Tensor d_gt_k, d_gt_v;
  {
    torch::NoGradGuard ng;
    d_gt_k = gt_sdf(gt.keypoints) * kCm;
    d_gt_v = gt_sdf(gt.vertices) * kCm;
  }
  const double phi = phi_m * kCm, tau = tau_m * kCm;
  auto near_k = (d_gt_k.abs() <= phi) | (d_pred_k.detach().abs() <= phi);
  auto e = (d_pred_k - d_gt_k).abs();  // Huber with a 1 cm knee: squared near, linear far
  g.contact = masked_mean(torch::where(e < 1.0, 0.5 * e.pow(2), e - 0.5), near_k);

  // Contact region: true contact vertices stay in place and on the surface.
  auto contact_v = d_gt_v.abs() < tau;
  auto offset = ((pred.vertices - gt.vertices.detach()) * kCm).pow(2).sum(-1).add(1e-12).sqrt();
  g.region = masked_mean(offset + torch::relu(d_pred_v.abs() - tau), contact_v);
  return g;
}

}  // namespace hoi::tokenizer
