// The hand-model interface every hoigpt module drives (DESIGN §3): a MANO-compatible 16-joint pose
// in; skinned vertices, joints and MANO's 21 keypoints out, batched and differentiable.
#pragma once
#include <torch/types.h>

#include <array>
#include <memory>
#include <string>

#include "hoi/geometry/mesh.h"
#include "hoi/hand/anatomy.h"
#include "hoi/hand/topology.h"

namespace hoi::hand {

struct HandOutput {
  torch::Tensor vertices;         // [B, V, 3] skinned mesh, world frame
  torch::Tensor joints;           // [B, 16, 3] posed joints, MANO order
  torch::Tensor keypoints;        // [B, 21, 3] the 16 joints, then tips thumb, index, middle, ring, pinky
  torch::Tensor joint_rotations;  // [B, 16, 3, 3] global (world) rotation of each joint's frame
};

// A skinned hand in its canonical frame (see docs/hand-model.md), driven with MANO's semantics:
// rotations[j] is joint j's rotation relative to its parent, written in the canonical (rest) axes
// and applied about the joint's rest position; rotations[0] is the global orientation about the
// wrist. G_j = G_parent · T(J_j − J_parent) · R_j, v' = Σ_j w_j G_j T(−J_j) v, then + translation.
// The constant tensors live on one device (to()); forward() is const and thread-safe.
class HandModel {
 public:
  virtual ~HandModel() = default;

  Side side() const { return side_; }
  const std::string& kind() const { return kind_; }      // "webxr" or "mano"
  const std::string& source() const { return source_; }  // the file it was loaded from
  int64_t num_vertices() const { return template_vertices_.size(0); }
  int64_t num_faces() const { return faces_.size(0); }
  virtual int64_t num_betas() const { return 0; }  // shape coefficients forward() accepts

  const torch::Tensor& faces() const { return faces_; }                          // [F, 3] int64
  const torch::Tensor& template_vertices() const { return template_vertices_; }  // [V, 3] rest mesh
  const torch::Tensor& skinning_weights() const { return skinning_weights_; }    // [V, 16], rows sum to 1
  const std::array<int, kNumJoints>& parents() const { return mano_parents(); }
  const torch::Tensor& rest_joints() const { return rest_joints_; }        // [16, 3]
  const torch::Tensor& rest_keypoints() const { return rest_keypoints_; }  // [21, 3]
  const HandAnatomy& anatomy() const { return anatomy_; }

  // rotations [B, 16, 3, 3]; translation [B, 3] or undefined (zero); betas [B, <= num_betas()] or
  // undefined (mean shape). Float32 or float64; constants follow the input's device and dtype.
  virtual HandOutput forward(const torch::Tensor& rotations, const torch::Tensor& translation = {},
                             const torch::Tensor& betas = {}) const = 0;
  // axis_angle [B, 16, 3] (MANO's pose vector, global orientation first).
  HandOutput forward_axis_angle(const torch::Tensor& axis_angle, const torch::Tensor& translation = {},
                                const torch::Tensor& betas = {}) const;
  // angles [B, 16, 3] anatomical (twist, spread, bend) per joint, see HandAnatomy.
  HandOutput forward_angles(const torch::Tensor& angles, const torch::Tensor& translation = {},
                            const torch::Tensor& betas = {}) const;

  // Moves every constant tensor to `device` so forward() copies nothing.
  virtual void to(torch::Device device);

  // One frame's vertices [V, 3] (any device/dtype) as a TriMesh with this model's faces.
  geometry::TriMesh mesh(const torch::Tensor& vertices) const;

 protected:
  // Checks the inputs of forward() and returns the batch size; throws hoi::Error naming the
  // argument, its shape and the expected one.
  int64_t check_forward_inputs(const torch::Tensor& rotations, const torch::Tensor& translation,
                               const torch::Tensor& betas) const;

  Side side_ = Side::kRight;
  std::string kind_;
  std::string source_;
  torch::Tensor faces_;              // [F, 3] int64
  torch::Tensor template_vertices_;  // [V, 3]
  torch::Tensor skinning_weights_;   // [V, 16]
  torch::Tensor rest_joints_;        // [16, 3]
  torch::Tensor rest_keypoints_;     // [21, 3]
  HandAnatomy anatomy_;
};

// The hand models hoigpt knows: "webxr" (default; `path` empty = the asset from `make setup`) and
// "mano" (`path` = MANO arrays converted to .safetensors, see docs/hand-model.md).
std::unique_ptr<HandModel> load_hand_model(const std::string& kind, Side side, const std::string& path = "");
std::unique_ptr<HandModel> load_hand_model(const std::string& kind, const std::string& side,
                                           const std::string& path = "");

// The hand model every command poses hoigpt's sequences with (statistics, contact, the
// tokenizer's geometric losses and refinement, evaluation, pictures, generation): the WebXR hand
// by default, or the user's MANO (`--hand mano --mano DIR`, DIR holding MANO_RIGHT.safetensors
// and MANO_LEFT.safetensors from `hoigpt hand convert-mano`), anchored at the wrist so that a
// sequence's hand translation is the wrist position for both. Set once at start-up by the CLI.
struct HandChoice {
  std::string kind = "webxr";  // webxr | mano
  std::string mano_dir;        // kind mano: the folder of the converted arrays
};
// Checks the choice (an unknown kind, or mano without a folder holding both files, is an error
// naming the fix) and makes it the one load_chosen_hand uses.
void set_hand_choice(const HandChoice& choice);
const HandChoice& hand_choice();
std::unique_ptr<HandModel> load_chosen_hand(Side side);

}  // namespace hoi::hand
