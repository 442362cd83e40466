// The grasp optimiser behind GraspLibrary: batched candidate initialisation on the object's
// surface, the grasp energy, Adam through the hand's skinning, and the acceptance checks.
#pragma once
#include <torch/types.h>

#include <optional>
#include <vector>

#include "hoi/hand/hand_model.h"
#include "hoi/objects/object.h"
#include "hoi/synth/grasp_types.h"

namespace hoi::synth::detail {

// The contact regions a grasp energy pulls onto the object: the five finger pads (thumb, index,
// middle, ring, pinky) and the palm.
constexpr int kNumRegions = 6;

// One hand of a batch of candidates.
struct HandProblem {
  const hand::HandModel* model = nullptr;
  int part = 0;               // frame and contact target: 0 bottom, 1 top
  bool whole_object = true;   // contacts against every part (one-hand grasps) or only `part`
  torch::Tensor rotation;     // [B, 3, 3] initial global orientation
  torch::Tensor translation;  // [B, 3] initial translation
  torch::Tensor fingers;      // [B, 16, 3] initial anatomical angles (joint 0 zero)
  torch::Tensor region_mask;  // [B, 6] 1 where a region should touch
};

// Initial placement of one hand: palm facing surface point `point` (normal `normal`, both
// canonical), palm centre `distance` out along the normal, rolled by `roll` radians.
struct Placement {
  torch::Tensor rotation;     // [3, 3]
  torch::Tensor translation;  // [3]
};
Placement place_palm(const hand::HandModel& model, const torch::Tensor& point, const torch::Tensor& normal,
                     float distance, float roll);

// Optimises the candidates of one or two hands together (two: index-aligned pairs that must not
// collide) and returns, per candidate, the grasp or nothing when it fails the checks.
std::vector<std::optional<Grasp>> optimize_grasps(const objects::Object& object, GraspKind kind,
                                                  std::vector<HandProblem> hands, const GraspOptions& options);

}  // namespace hoi::synth::detail
