// Anatomical joint axes and limits, so poses can be written and bounded as (twist, spread, bend)
// angles per joint rather than raw rotations; the data engine starts and regularises grasps here.
#pragma once
#include <torch/types.h>

#include "hoi/hand/topology.h"

namespace hoi::hand {

// For each joint j >= 1 an orthonormal basis in the canonical frame, stored as the columns
// (twist, spread, bend) of axes()[j]:
//  - twist along the bone (right hand: pointing to the child; left hand: the mirrored axial
//    vector, so equal angles give mirror-image poses on both sides);
//  - bend, the flexion axis: positive bend curls the bone toward its pad (the palm side);
//  - spread, perpendicular to both: positive spread moves a finger toward the thumb side and the
//    thumb out of the palm plane toward the palm side (palmar abduction).
// The rotation of joint j is exp(axes_j · (twist, spread, bend)), an axis-angle built from the three
// angles (the projection manotorch's anatomy loss uses). Joint 0 uses the canonical x, y, z axes:
// its "angles" are the global orientation as an axis-angle, and it has no limits.
class HandAnatomy {
 public:
  HandAnatomy() = default;

  // rest_keypoints [21, 3] in the canonical frame; pad_directions [16, 3]: the palmar direction
  // at each joint (where its bend curls toward; row 0 unused). Degenerate rows fall back to the
  // palm normal.
  static HandAnatomy build(Side side, const torch::Tensor& rest_keypoints, const torch::Tensor& pad_directions);
  // Pads from the skeleton alone, for models without joint frames: the palm normal for the
  // fingers, the direction to the pinky MCP for the thumb. -> [16, 3]
  static torch::Tensor skeleton_pad_directions(Side side, const torch::Tensor& rest_keypoints);

  const torch::Tensor& axes() const { return axes_; }    // [16, 3, 3], columns twist, spread, bend
  const torch::Tensor& lower() const { return lower_; }  // [16, 3] radians (-inf for the wrist)
  const torch::Tensor& upper() const { return upper_; }  // [16, 3] radians (+inf for the wrist)

  torch::Tensor to_axis_angle(const torch::Tensor& angles) const;      // [..., 16, 3] -> [..., 16, 3]
  torch::Tensor to_rotations(const torch::Tensor& angles) const;       // [..., 16, 3] -> [..., 16, 3, 3]
  torch::Tensor from_rotations(const torch::Tensor& rotations) const;  // [..., 16, 3, 3] -> [..., 16, 3]
  torch::Tensor clamp(const torch::Tensor& angles) const;              // into [lower, upper]
  // Sum over joints and axes of how far the angles lie outside the limits, in radians: a hinge
  // energy that is 0 inside the limits. [..., 16, 3] -> [...]
  torch::Tensor limit_violation(const torch::Tensor& angles) const;

  void to(torch::Device device);

 private:
  torch::Tensor axes_, lower_, upper_;
};

}  // namespace hoi::hand
