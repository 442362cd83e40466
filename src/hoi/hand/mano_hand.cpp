// Loads MANO from safetensors, validating every array, and evaluates it: blend shapes, then the
// shared kinematics and skinning of skinning.h.
#include "hoi/hand/mano_hand.h"

#include <filesystem>

#include <vector>

#include "hoi/core/error.h"
#include "hoi/hand/skinning.h"
#include "hoi/io/safetensors.h"

namespace hoi::hand {
namespace {

std::string shape_string(c10::IntArrayRef s) { return std::string(c10::str(s)); }

// The array `name` of `file`, checked for shape and converted to float32 (or int64 when
// `integral`); throws hoi::Error naming file, array and the expected shape.
torch::Tensor array(const io::SafetensorsFile& file, const std::string& path, const std::string& name,
                    std::vector<int64_t> shape, bool integral = false) {
  check(file.has(name), path + ": no array '" + name + "' (expected shape " + shape_string(shape) +
                            "); convert every array of MANO's .pkl, see docs/hand-model.md");
  const torch::Tensor& t = file.tensors.at(name);
  check(t.sizes().vec() == shape,
        path + ": array '" + name + "' has shape " + shape_string(t.sizes()) + ", expected " + shape_string(shape));
  if (integral) {
    check(!t.is_floating_point() && t.scalar_type() != torch::kBool, path + ": array '" + name +
                                                                         "' must hold integers (I64/I32), got " +
                                                                         std::string(c10::toString(t.scalar_type())));
    return t.to(torch::kLong).contiguous();
  }
  check(t.is_floating_point(),
        path + ": array '" + name + "' must hold floats (F32/F64), got " + std::string(c10::toString(t.scalar_type())));
  auto f = t.to(torch::kFloat).contiguous();
  check(torch::isfinite(f).all().item<bool>(), path + ": array '" + name + "' has NaN or infinite values");
  return f;
}

}  // namespace

const std::array<int64_t, kNumTips>& ManoHandModel::tip_vertices() {
  static const std::array<int64_t, kNumTips> tips = {745, 317, 444, 556, 673};
  return tips;
}

std::unique_ptr<ManoHandModel> ManoHandModel::load(const std::string& path, Side side, Anchor anchor) {
  const io::SafetensorsFile file = io::load_safetensors(path);
  const int64_t V = kVertices;
  std::unique_ptr<ManoHandModel> m(new ManoHandModel());
  m->side_ = side;
  m->kind_ = "mano";
  m->source_ = path;
  m->template_vertices_ = array(file, path, "v_template", {V, 3});  // [778, 3]
  m->shapedirs_ =
      array(file, path, "shapedirs", {V, 3, kBetas}).reshape({V * 3, kBetas}).t().contiguous();  // [10, V*3]
  m->posedirs_ =
      array(file, path, "posedirs", {V, 3, kPoseBasis}).reshape({V * 3, kPoseBasis}).t().contiguous();  // [135, V*3]
  m->j_regressor_ = array(file, path, "J_regressor", {kNumJoints, V});                                  // [16, 778]
  auto weights = array(file, path, "weights", {V, kNumJoints});                                         // [778, 16]
  auto kintree = array(file, path, "kintree_table", {2, kNumJoints}, true);                             // [2, 16]
  m->faces_ = array(file, path, "f", {kFaces, 3}, true);                                                // [1538, 3]
  m->hands_components_ = array(file, path, "hands_components", {kPcaComponents, kPcaComponents});
  m->hands_mean_ = array(file, path, "hands_mean", {kPcaComponents});

  auto kt = kintree.accessor<int64_t, 2>();
  for (int j = 0; j < kNumJoints; ++j) {
    check(kt[1][j] == j, path + ": kintree_table row 1 must list the joints 0..15 in order");
    check(j == 0 || kt[0][j] == mano_parents()[static_cast<size_t>(j)],
          path + ": kintree_table gives joint " + std::to_string(j) + " the parent " + std::to_string(kt[0][j]) +
              ", MANO's tree has " + std::to_string(mano_parents()[static_cast<size_t>(j)]));
  }
  check(m->faces_.min().item<int64_t>() >= 0 && m->faces_.max().item<int64_t>() < V,
        path + ": array 'f' indexes vertices outside 0.." + std::to_string(V - 1));
  check(weights.min().item<float>() >= 0, path + ": array 'weights' has negative weights");
  auto sums = weights.sum(1);  // [778]
  check(((sums - 1).abs() < 1e-3).all().item<bool>(), path + ": array 'weights' has rows that do not sum to 1");
  m->skinning_weights_ = weights / sums.unsqueeze(1);

  m->tip_index_ = torch::tensor(std::vector<int64_t>(tip_vertices().begin(), tip_vertices().end()));
  if (anchor == Anchor::kWrist)  // the rest wrist to the origin
    m->template_vertices_ = m->template_vertices_ - torch::matmul(m->j_regressor_[0], m->template_vertices_);
  m->rest_joints_ = torch::matmul(m->j_regressor_, m->template_vertices_);                                   // [16, 3]
  m->rest_keypoints_ = torch::cat({m->rest_joints_, m->template_vertices_.index_select(0, m->tip_index_)});  // [21, 3]

  // MANO's right hand points its fingers along -x, the left along +x.
  const float forward = m->rest_joints_[kMiddleMcp][0].item<float>() - m->rest_joints_[kWrist][0].item<float>();
  check(side == Side::kRight ? forward < 0 : forward > 0,
        path + ": this looks like MANO's " + side_name(side == Side::kRight ? Side::kLeft : Side::kRight) +
            " hand, but it was loaded as the " + side_name(side) + " one; pass the matching side or file");
  m->anatomy_ =
      HandAnatomy::build(side, m->rest_keypoints_, HandAnatomy::skeleton_pad_directions(side, m->rest_keypoints_));
  return m;
}

std::string mano_file(const std::string& dir, Side side) {
  return (std::filesystem::path(dir) / (side == Side::kLeft ? "MANO_LEFT.safetensors" : "MANO_RIGHT.safetensors"))
      .string();
}

HandOutput ManoHandModel::forward(const torch::Tensor& rotations, const torch::Tensor& translation,
                                  const torch::Tensor& betas) const {
  const int64_t B = check_forward_inputs(rotations, translation, betas);
  const auto opt = rotations.options();
  const int64_t V = kVertices;
  auto shaped = template_vertices_.to(opt);  // [V, 3]
  auto J = rest_joints_.to(opt);             // [16, 3]
  if (betas.defined() && betas.numel() > 0) {
    const int64_t k = betas.size(1);
    auto offsets = torch::matmul(betas.to(opt), shapedirs_.narrow(0, 0, k).to(opt));  // [B, V*3]
    shaped = shaped + offsets.reshape({B, V, 3});                                     // [B, V, 3]
    J = torch::matmul(j_regressor_.to(opt), shaped);                                  // [B, 16, 3]
  }
  auto eye = torch::eye(3, opt);
  auto pose_feature = (rotations.narrow(1, 1, kNumJoints - 1) - eye).reshape({B, kPoseBasis});  // [B, 135]
  auto posed = shaped + torch::matmul(pose_feature, posedirs_.to(opt)).reshape({B, V, 3});      // [B, V, 3]

  Kinematics fk = forward_kinematics(rotations, J);
  HandOutput out;
  out.vertices = skin_vertices(fk, J, posed, skinning_weights_.to(opt));  // [B, V, 3]
  out.joints = fk.positions;                                              // [B, 16, 3]
  out.keypoints = torch::cat({fk.positions, out.vertices.index_select(1, tip_index_.to(opt.device()))},
                             1);       // [B, 21, 3]
  out.joint_rotations = fk.rotations;  // [B, 16, 3, 3]
  add_translation(out, translation);
  return out;
}

void ManoHandModel::to(torch::Device device) {
  HandModel::to(device);
  shapedirs_ = shapedirs_.to(device);
  posedirs_ = posedirs_.to(device);
  j_regressor_ = j_regressor_.to(device);
  hands_components_ = hands_components_.to(device);
  hands_mean_ = hands_mean_.to(device);
  tip_index_ = tip_index_.to(device);
}

torch::Tensor ManoHandModel::pca_to_axis_angle(const torch::Tensor& coefficients, bool add_mean) const {
  check(coefficients.defined() && coefficients.dim() == 2 && coefficients.size(1) >= 1 &&
            coefficients.size(1) <= kPcaComponents,
        "ManoHandModel::pca_to_axis_angle: coefficients must have shape [B, K] with 1 <= K <= 45, got " +
            (coefficients.defined() ? shape_string(coefficients.sizes()) : std::string("none")));
  const auto opt = coefficients.options();
  auto pose = torch::matmul(coefficients, hands_components_.narrow(0, 0, coefficients.size(1)).to(opt));  // [B, 45]
  if (add_mean) pose = pose + hands_mean_.to(opt);
  return pose.reshape({coefficients.size(0), kNumJoints - 1, 3});  // [B, 15, 3]
}

}  // namespace hoi::hand
