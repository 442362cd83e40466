#include "hoi/importers/mano_params.h"

#include <ATen/ATen.h>

#include <filesystem>

#include "hoi/core/error.h"
#include "hoi/geometry/rotation.h"
#include "hoi/hand/mano_hand.h"

namespace hoi::importers {

namespace geo = hoi::geometry;

namespace {
int index_of(Side s) { return s == Side::kLeft ? 0 : 1; }

void check_shape(const torch::Tensor& t, std::vector<int64_t> shape, const std::string& what) {
  check(t.defined(), what + " is missing");
  check(t.sizes().vec() == shape, what + " has shape " + c10::str(t.sizes()) + ", expected " + c10::str(shape));
  check(t.isfinite().all().item<bool>(), what + " holds NaN or infinite values");
}

// [T, 10] from [10] or [T, 10].
torch::Tensor shape_per_frame(const torch::Tensor& shape, int64_t T, const std::string& what) {
  check(shape.defined(), what + " is missing");
  if (shape.dim() == 1) {
    check(shape.size(0) == 10, what + " has " + std::to_string(shape.size(0)) + " betas, expected 10");
    return shape.to(torch::kFloat).unsqueeze(0).expand({T, 10});
  }
  check_shape(shape, {T, 10}, what);
  return shape.to(torch::kFloat);
}
}  // namespace

torch::Tensor mean_shape_rest_wrist(Side side) {
  const float x = side == Side::kRight ? 0.09566994f : -0.09566994f;
  return torch::tensor({x, 0.00638343f, 0.0061863f});
}

ManoConversion ManoConversion::load(const std::string& mano_dir) {
  ManoConversion c;
  if (mano_dir.empty()) return c;
  std::error_code ec;
  check(std::filesystem::is_directory(mano_dir, ec),
        "--mano '" + mano_dir + "' is not a folder; give the folder holding MANO_RIGHT.safetensors and "
        "MANO_LEFT.safetensors (docs/hand-model.md, The MANO file)");
  for (Side s : {Side::kLeft, Side::kRight}) {
    const auto path = hand::mano_file(mano_dir, s);
    check(std::filesystem::exists(path, ec), "'" + path + "' does not exist; convert MANO's " +
                                                 (s == Side::kLeft ? "MANO_LEFT.pkl" : "MANO_RIGHT.pkl") +
                                                 " into it as docs/hand-model.md shows");
    c.models_[index_of(s)] = hand::ManoHandModel::load(path, s);
  }
  return c;
}

torch::Tensor ManoConversion::rest_wrist(Side side, const torch::Tensor& shape, int64_t frames) const {
  const auto& model = models_[index_of(side)];
  if (!model) return mean_shape_rest_wrist(side).unsqueeze(0).expand({frames, 3}).clone();
  auto betas = shape_per_frame(shape, frames, "MANO shape");
  // Joints of the rest pose: MANO's J = J_regressor (v_template + shapedirs betas); J_0 is the wrist.
  auto eye = torch::eye(3).expand({frames, 16, 3, 3}).contiguous();
  return model->forward(eye, {}, betas).joints.select(1, 0).contiguous();
}

torch::Tensor ManoConversion::hands_mean(Side side) const {
  const auto& model = models_[index_of(side)];
  if (!model) return {};
  return model->hands_mean();
}

HandTrack hand_from_mano(const ManoParams& p, Side side, const ManoConversion& mano, bool add_hands_mean,
                         const std::string& source) {
  check(p.rot.defined() && p.rot.dim() == 2, source + ": 'rot' must be [frames, 3]");
  const int64_t T = p.rot.size(0);
  check(T > 0, source + ": the hand has no frames");
  check_shape(p.rot, {T, 3}, source + ": 'rot'");
  check_shape(p.pose, {T, 45}, source + ": 'pose'");
  check_shape(p.trans, {T, 3}, source + ": 'trans'");
  auto pose = p.pose.to(torch::kFloat);
  if (add_hands_mean && mano.exact()) pose = pose + mano.hands_mean(side).to(torch::kFloat).unsqueeze(0);
  auto aa = torch::cat({p.rot.to(torch::kFloat).unsqueeze(1), pose.view({T, 15, 3})}, 1);  // [T, 16, 3]
  HandTrack h;
  h.rotations = geo::axis_angle_to_matrix(aa).contiguous();
  h.wrist = (p.trans.to(torch::kFloat) + mano.rest_wrist(side, p.shape, T)).contiguous();
  return h;
}

ManoParams mano_from_hand(const HandTrack& h, Side side, const ManoConversion& mano, bool subtract_hands_mean,
                          const torch::Tensor& shape) {
  const int64_t T = h.rotations.size(0);
  auto aa = geo::matrix_to_axis_angle(h.rotations.to(torch::kFloat));  // [T, 16, 3]
  ManoParams p;
  p.rot = aa.select(1, 0).contiguous();
  p.pose = aa.narrow(1, 1, 15).reshape({T, 45}).contiguous();
  if (subtract_hands_mean && mano.exact()) p.pose = p.pose - mano.hands_mean(side).to(torch::kFloat).unsqueeze(0);
  p.shape = shape.defined() ? shape_per_frame(shape, T, "MANO shape").contiguous() : torch::zeros({T, 10});
  p.trans = (h.wrist.to(torch::kFloat) - mano.rest_wrist(side, p.shape, T)).contiguous();
  return p;
}

}  // namespace hoi::importers
