// The parts of HandModel every model shares (input checks, pose conversions, meshes) and the
// factory that picks a model by name.
#include "hoi/hand/hand_model.h"

#include <filesystem>

#include "hoi/core/assets.h"
#include "hoi/core/error.h"
#include "hoi/geometry/rotation.h"
#include "hoi/hand/mano_hand.h"
#include "hoi/hand/webxr_hand.h"

namespace hoi::hand {
namespace {

std::string shape_of(const torch::Tensor& t) {
  return t.defined() ? std::string(c10::str(t.sizes())) : std::string("none");
}

}  // namespace

int64_t HandModel::check_forward_inputs(const torch::Tensor& rotations, const torch::Tensor& translation,
                                        const torch::Tensor& betas) const {
  const std::string who = "HandModel(" + kind_ + ", " + side_name(side_) + ")::forward: ";
  check(rotations.defined() && rotations.dim() == 4 && rotations.size(1) == kNumJoints && rotations.size(2) == 3 &&
            rotations.size(3) == 3,
        who + "rotations must have shape [B, 16, 3, 3], got " + shape_of(rotations));
  check(rotations.is_floating_point(), who + "rotations must be float32 or float64");
  const int64_t B = rotations.size(0);
  check(!translation.defined() || (translation.dim() == 2 && translation.size(0) == B && translation.size(1) == 3),
        who + "translation must have shape [" + std::to_string(B) + ", 3], got " + shape_of(translation));
  if (betas.defined() && betas.numel() > 0) {
    check(num_betas() > 0, who + "this model has no shape space; pass no betas");
    check(betas.dim() == 2 && betas.size(0) == B && betas.size(1) <= num_betas(),
          who + "betas must have shape [" + std::to_string(B) + ", <=" + std::to_string(num_betas()) + "], got " +
              shape_of(betas));
  }
  return B;
}

HandOutput HandModel::forward_axis_angle(const torch::Tensor& axis_angle, const torch::Tensor& translation,
                                         const torch::Tensor& betas) const {
  check(axis_angle.defined() && axis_angle.dim() == 3 && axis_angle.size(1) == kNumJoints && axis_angle.size(2) == 3,
        "HandModel::forward_axis_angle: axis_angle must have shape [B, 16, 3], got " + shape_of(axis_angle));
  return forward(geometry::axis_angle_to_matrix(axis_angle), translation, betas);
}

HandOutput HandModel::forward_angles(const torch::Tensor& angles, const torch::Tensor& translation,
                                     const torch::Tensor& betas) const {
  check(angles.defined() && angles.dim() == 3 && angles.size(1) == kNumJoints && angles.size(2) == 3,
        "HandModel::forward_angles: angles must have shape [B, 16, 3], got " + shape_of(angles));
  return forward(anatomy_.to_rotations(angles), translation, betas);
}

void HandModel::to(torch::Device device) {
  faces_ = faces_.to(device);
  template_vertices_ = template_vertices_.to(device);
  skinning_weights_ = skinning_weights_.to(device);
  rest_joints_ = rest_joints_.to(device);
  rest_keypoints_ = rest_keypoints_.to(device);
  anatomy_.to(device);
}

geometry::TriMesh HandModel::mesh(const torch::Tensor& vertices) const {
  check(vertices.defined() && vertices.dim() == 2 && vertices.size(0) == num_vertices() && vertices.size(1) == 3,
        "HandModel::mesh: vertices must have shape [" + std::to_string(num_vertices()) + ", 3] (one frame), got " +
            shape_of(vertices));
  auto v = vertices.detach().to(torch::kCPU, torch::kFloat).contiguous();
  auto f = faces_.to(torch::kCPU).contiguous();
  auto va = v.accessor<float, 2>();
  auto fa = f.accessor<int64_t, 2>();
  geometry::TriMesh m;
  m.vertices.reserve(static_cast<size_t>(v.size(0)));
  for (int64_t i = 0; i < v.size(0); ++i) m.vertices.emplace_back(va[i][0], va[i][1], va[i][2]);
  m.faces.reserve(static_cast<size_t>(f.size(0)));
  for (int64_t i = 0; i < f.size(0); ++i)
    m.faces.push_back({static_cast<int32_t>(fa[i][0]), static_cast<int32_t>(fa[i][1]), static_cast<int32_t>(fa[i][2])});
  return m;
}

std::unique_ptr<HandModel> load_hand_model(const std::string& kind, Side side, const std::string& path) {
  if (kind == "webxr") {
    const std::string file = path.empty() ? asset_path("hand/" + side_name(side) + ".glb") : path;
    return WebxrHandModel::load(file, side);
  }
  if (kind == "mano") {
    check(!path.empty(), "hand model 'mano' needs the path of MANO_" +
                             std::string(side == Side::kLeft ? "LEFT" : "RIGHT") +
                             " converted to .safetensors (MANO is not redistributed; see docs/hand-model.md)");
    return ManoHandModel::load(path, side);
  }
  throw Error("unknown hand model '" + kind + "': use 'webxr' (default) or 'mano'");
}

std::unique_ptr<HandModel> load_hand_model(const std::string& kind, const std::string& side, const std::string& path) {
  return load_hand_model(kind, parse_side(side), path);
}

namespace {
HandChoice& chosen() {
  static HandChoice c;
  return c;
}
}  // namespace

void set_hand_choice(const HandChoice& c) {
  check(c.kind == "webxr" || c.kind == "mano", "--hand '" + c.kind + "' is not a hand model; use webxr or mano");
  if (c.kind == "mano") {
    check(!c.mano_dir.empty(), "--hand mano needs --mano DIR, the folder where `hoigpt hand convert-mano` wrote "
                               "MANO_RIGHT.safetensors and MANO_LEFT.safetensors");
    for (Side s : {Side::kLeft, Side::kRight})
      check(std::filesystem::exists(mano_file(c.mano_dir, s)),
            "'" + mano_file(c.mano_dir, s) + "' does not exist; convert MANO's pickles into --mano with `hoigpt hand "
            "convert-mano --in MANO_DOWNLOAD/models --out " + c.mano_dir + "`");
  }
  chosen() = c;
}

const HandChoice& hand_choice() { return chosen(); }

std::unique_ptr<HandModel> load_chosen_hand(Side side) {
  const auto& c = chosen();
  if (c.kind == "mano") return ManoHandModel::load(mano_file(c.mano_dir, side), side, ManoHandModel::Anchor::kWrist);
  return load_hand_model("webxr", side);
}

}  // namespace hoi::hand
