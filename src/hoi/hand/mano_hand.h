// The optional MANO hand (DESIGN §3) for users who hold its licence: MANO's arrays converted to
// safetensors, with shape (betas) and pose-corrective blend shapes applied as MANO defines them.
#pragma once
#include <torch/types.h>

#include <array>
#include <memory>
#include <string>

#include "hoi/hand/hand_model.h"

namespace hoi::hand {

// MANO's own frame and translation semantics (so ARCTIC/GRAB parameters apply unchanged): the
// rest wrist sits at J_0 (not the origin), the global rotation turns about it, and translation is
// added to every output point. Tips are the vertices tip_vertices().
// Where `hoigpt hand convert-mano` puts, and every --mano DIR holds, the arrays of `side`:
// DIR/MANO_RIGHT.safetensors or DIR/MANO_LEFT.safetensors.
std::string mano_file(const std::string& dir, Side side);

class ManoHandModel : public HandModel {
 public:
  // Where the rest wrist sits: MANO's J_0 (its own translation semantics, for release
  // parameters), or the origin, so that `translation` is the wrist's position as in hoigpt's
  // sequences and the WebXR hand (the mesh and joints shifted by the mean shape's J_0).
  enum class Anchor { kMano, kWrist };
  static constexpr int64_t kVertices = 778, kFaces = 1538, kBetas = 10, kPoseBasis = 135, kPcaComponents = 45;

  // Reads the arrays v_template [778,3], shapedirs [778,3,10], posedirs [778,3,135],
  // J_regressor [16,778], weights [778,16], kintree_table [2,16], f [1538,3],
  // hands_components [45,45], hands_mean [45]; throws hoi::Error naming the file, the array
  // and the expected shape when one is missing or malformed.
  static std::unique_ptr<ManoHandModel> load(const std::string& path, Side side, Anchor anchor = Anchor::kMano);

  int64_t num_betas() const override { return kBetas; }
  HandOutput forward(const torch::Tensor& rotations, const torch::Tensor& translation = {},
                     const torch::Tensor& betas = {}) const override;
  void to(torch::Device device) override;

  // MANO's hand-pose PCA: coefficients [B, K <= 45] -> axis-angles of joints 1..15 [B, 15, 3];
  // add_mean adds hands_mean (MANO's default; flat_hand_mean = !add_mean).
  torch::Tensor pca_to_axis_angle(const torch::Tensor& coefficients, bool add_mean = true) const;
  const torch::Tensor& hands_components() const { return hands_components_; }  // [45, 45]
  const torch::Tensor& hands_mean() const { return hands_mean_; }              // [45]

  static const std::array<int64_t, kNumTips>& tip_vertices();  // 745, 317, 444, 556, 673

 private:
  ManoHandModel() = default;

  torch::Tensor shapedirs_;         // [10, 778*3]
  torch::Tensor posedirs_;          // [135, 778*3]
  torch::Tensor j_regressor_;       // [16, 778]
  torch::Tensor hands_components_;  // [45, 45]
  torch::Tensor hands_mean_;        // [45]
  torch::Tensor tip_index_;         // [5] int64
};

}  // namespace hoi::hand
