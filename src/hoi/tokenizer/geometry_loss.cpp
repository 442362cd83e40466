#include "hoi/tokenizer/geometry_loss.h"

#include <torch/torch.h>

#include "hoi/core/error.h"

namespace hoi::tokenizer {

namespace {
constexpr double kCm = 100.0;

// Mean of values over mask; zero (with the graph) when the mask is empty.
torch::Tensor masked_mean(const torch::Tensor& values, const torch::Tensor& mask) {
  auto m = mask.to(values.dtype());
  return (values * m).sum() / m.sum().clamp_min(1.0);
}
}  // namespace

torch::Tensor keypoint_error_cm(const torch::Tensor& pred, const torch::Tensor& gt) {
  check(pred.sizes() == gt.sizes() && pred.dim() == 3 && pred.size(2) == 3,
        "keypoint_error_cm: decoded and true keypoints must both be [N, J, 3], got " + c10::str(pred.sizes()) +
            " and " + c10::str(gt.sizes()));
  // The norm's gradient is undefined at zero distance; a 1e-12 m² floor keeps it finite there.
  return ((pred - gt).square().sum(2) + 1e-12).sqrt().mean() * kCm;
}

GeometryTerms geometry_losses(const HandPoints& pred, const HandPoints& gt, const SdfFn& pred_sdf, const SdfFn& gt_sdf,
                              double phi_m, double tau_m) {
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
