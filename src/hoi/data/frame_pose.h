// The poses inside HOI frames [N, 208] (the layout of hoi_sequence.h), split out as rotation
// matrices and translations for posing hands and objects; differentiable.
#pragma once
#include <torch/types.h>

namespace hoi::data {

struct FramePose {
  torch::Tensor hand_rot[2], hand_trans[2];  // [N, 16, 3, 3], [N, 3] for the left, the right hand
  torch::Tensor angle, rot, trans;           // object articulation [N], rotation [N, 3, 3], translation [N, 3]
};
// frames [N, 208] in world units -> their poses. Throws hoi::Error for another shape.
FramePose split_frames(const torch::Tensor& frames);

}  // namespace hoi::data
