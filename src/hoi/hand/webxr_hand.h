// The default hand (DESIGN §3): the WebXR generic hand (MIT, @webxr-input-profiles/assets), its
// 25-joint glTF skin folded onto MANO's 16-joint pose and re-expressed in the canonical frame.
#pragma once
#include <torch/types.h>

#include <memory>
#include <string>

#include "hoi/hand/hand_model.h"

namespace hoi::hand {

// Canonical frame (docs/hand-model.md): wrist at the origin, metres, MANO's flat-hand orientation:
// palm facing -y, thumb side +z, fingers along -x (right hand) or +x (left hand, the mirror image
// across the x = 0 plane). translation = the wrist's world position.
class WebxrHandModel : public HandModel {
 public:
  // Reads a WebXR hand .glb (left.glb or right.glb of the asset package); throws hoi::Error
  // naming the file when it is unreadable, lacks a WebXR joint, or is the other hand.
  static std::unique_ptr<WebxrHandModel> load(const std::string& glb_path, Side side);

  HandOutput forward(const torch::Tensor& rotations, const torch::Tensor& translation = {},
                     const torch::Tensor& betas = {}) const override;
  void to(torch::Device device) override;

  // The rigid map from the file's armature space to the canonical frame:
  // p_canonical = canonical_from_file_rotation() (p_file - file_wrist()).
  const torch::Tensor& canonical_from_file_rotation() const { return canonical_from_file_; }  // [3, 3]
  const torch::Tensor& file_wrist() const { return file_wrist_; }                             // [3]

 private:
  WebxrHandModel() = default;

  torch::Tensor rest_tips_;            // [5, 3] tip nodes, canonical
  torch::Tensor canonical_from_file_;  // [3, 3]
  torch::Tensor file_wrist_;           // [3]
};

}  // namespace hoi::hand
