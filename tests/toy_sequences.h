// Smooth toy HOI sequences for the tokenizer and task tests: both hands circling near the object,
// wrists turning, the object bobbing and turning about z.
#pragma once
#include <torch/torch.h>

#include <string>

#include "hoi/data/hoi_sequence.h"

namespace hoi::test_support {

// Rotations about z by the angles `a` [T] -> [T,3,3].
inline torch::Tensor rot_z(const torch::Tensor& a) {
  auto c = a.cos(), s = a.sin(), z = torch::zeros_like(a), o = torch::ones_like(a);
  return torch::stack({torch::stack({c, -s, z}, 1), torch::stack({s, c, z}, 1), torch::stack({z, z, o}, 1)}, 1);
}

// T frames at 20 fps from `phase`; `finger_turn` (rad) also turns joint 2 (the index finger's
// middle link) about z, so the fingers move too.
inline data::HoiSequence toy_sequence(int64_t T, double phase, const std::string& object, float finger_turn = 0.0f) {
  auto t = torch::arange(T, torch::kFloat32) / 20.0f;
  auto w = t * 3.0f + static_cast<float>(phase);
  auto hand_rot = [&](float sign) {
    auto r = torch::eye(3).expand({T, 16, 3, 3}).clone();
    r.select(1, 0).copy_(rot_z(0.4f * sign * w.sin()));
    if (finger_turn != 0.0f) r.select(1, 2).copy_(rot_z(finger_turn * w.cos()));
    return r;
  };
  auto lt = torch::stack({-0.15f + 0.03f * w.sin(), 0.02f * w.cos(), torch::full({T}, 0.1f)}, 1);
  auto rt = torch::stack({0.15f + 0.03f * w.cos(), 0.02f * w.sin(), torch::full({T}, 0.1f)}, 1);
  auto ot = torch::stack({torch::zeros({T}), torch::zeros({T}), 0.05f + 0.02f * w.sin()}, 1);
  return data::HoiSequence::from_components(hand_rot(1), lt, hand_rot(-1), rt, torch::zeros({T}), rot_z(0.5f * w.sin()),
                                            ot, object, 20.0);
}

}  // namespace hoi::test_support
