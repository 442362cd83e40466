// MANO parameters as ARCTIC and GRAB store them, to and from hoigpt's hand blocks. MANO turns the
// hand about its rest wrist J_0(betas) and adds `trans` to every point, so the wrist sits at
// trans + J_0; hoigpt's hands carry the wrist position itself. Fits made with
// flat_hand_mean=False (ARCTIC, GRAB) store the finger pose relative to MANO's hands_mean.
#pragma once

#include <torch/types.h>

#include <memory>
#include <string>

#include "hoi/core/side.h"

namespace hoi::hand {
class ManoHandModel;
}

namespace hoi::importers {

// One hand's MANO parameters per frame (float32, CPU).
struct ManoParams {
  torch::Tensor rot;    // [T, 3] global orientation, axis-angle
  torch::Tensor pose;   // [T, 45] joints 1..15, axis-angle
  torch::Tensor trans;  // [T, 3] metres
  torch::Tensor shape;  // [T, 10] or [10] betas
};

// One hand in a release's world frame, as hoigpt holds it.
struct HandTrack {
  torch::Tensor rotations;  // [T, 16, 3, 3] MANO's joint order and semantics
  torch::Tensor wrist;      // [T, 3] metres
};

// MANO's mean-shape rest wrist J_0: (+-0.0957, 0.0064, 0.0062) m, + for the right hand.
torch::Tensor mean_shape_rest_wrist(Side side);

// What the conversion needs of MANO: J_0 for a shape and hands_mean. Without the user's MANO
// arrays it falls back to the mean-shape J_0 and no hands_mean (finger poses then lack MANO's
// mean curl: approximate).
class ManoConversion {
 public:
  // `mano_dir` holds MANO_RIGHT.safetensors and MANO_LEFT.safetensors (docs/hand-model.md); ""
  // = the approximate fallback. A missing or damaged file is an error naming it.
  static ManoConversion load(const std::string& mano_dir);
  bool exact() const { return models_[0] != nullptr; }
  // The MANO model of `side` (MANO's own translation semantics); null without MANO.
  const hand::ManoHandModel* model(Side side) const { return models_[side == Side::kLeft ? 0 : 1].get(); }
  // J_0 for `shape` [T, 10] or [10] (mean-shape constant without MANO), broadcast to [T, 3].
  torch::Tensor rest_wrist(Side side, const torch::Tensor& shape, int64_t frames) const;
  // MANO's hands_mean [45] for `side`; undefined without MANO.
  torch::Tensor hands_mean(Side side) const;

 private:
  std::shared_ptr<const hand::ManoHandModel> models_[2];  // [left, right]; null without MANO
};

// Parameters -> rotations and wrist; `add_hands_mean` for fits made with flat_hand_mean=False
// (ignored without MANO). Shapes are checked; a mismatch names `source` and the array.
HandTrack hand_from_mano(const ManoParams& params, Side side, const ManoConversion& mano, bool add_hands_mean,
                         const std::string& source);
// The inverse: trans = wrist - J_0(shape), finger pose less hands_mean when `subtract_hands_mean`.
ManoParams mano_from_hand(const HandTrack& hand, Side side, const ManoConversion& mano, bool subtract_hands_mean,
                          const torch::Tensor& shape);

}  // namespace hoi::importers
