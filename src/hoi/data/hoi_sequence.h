// The HOI sequence: per frame 208 floats [left hand 99 | right hand 99 | object 10] (DESIGN §5),
// hand = [16 joint rotations in 6D (96) | translation (3)], object = [articulation (1) |
// rotation 6D (6) | translation (3)]. Translations are relative to the object's position in the
// clip's first frame. Named views, conversion to and from rotation matrices, validation.
#pragma once
#include <torch/types.h>

#include <string>

#include "hoi/core/side.h"

namespace hoi::data {

using hoi::Side;  // kLeft, kRight (hoi/core/side.h, shared with the hand model)

namespace layout {
constexpr int kJoints = 16;
constexpr int kHandDim = kJoints * 6 + 3;             // 99
constexpr int kObjectDim = 10;                        // angle, 6D, translation
constexpr int kFrameDim = 2 * kHandDim + kObjectDim;  // 208
constexpr int kLeft = 0;
constexpr int kRight = kHandDim;         // 99
constexpr int kObject = 2 * kHandDim;    // 198
constexpr int kHandTrans = kJoints * 6;  // 96, offset inside a hand block
constexpr int hand_offset(Side s) { return s == Side::kLeft ? kLeft : kRight; }
}  // namespace layout

struct HoiSequence {
  torch::Tensor frames;  // [T, 208] float32, CPU
  std::string object;    // object library name
  double fps = 20.0;
  torch::Tensor origin;  // [3] world position subtracted from translations (first-frame object)

  int64_t n_frames() const { return frames.defined() ? frames.size(0) : 0; }

  // Views sharing storage with `frames`.
  torch::Tensor hand(Side s) const;              // [T, 99]
  torch::Tensor hand_rot6d(Side s) const;        // [T, 16, 6]
  torch::Tensor hand_translation(Side s) const;  // [T, 3]
  torch::Tensor object_block() const;            // [T, 10]
  torch::Tensor object_articulation() const;     // [T]
  torch::Tensor object_rot6d() const;            // [T, 6]
  torch::Tensor object_translation() const;      // [T, 3]

  // Rotation matrices (Gram-Schmidt from 6D).
  torch::Tensor hand_rotations(Side s) const;  // [T, 16, 3, 3]
  torch::Tensor object_rotation() const;       // [T, 3, 3]

  // Builds a sequence from world-frame components; translations are made relative to the
  // object's first-frame position, which is kept in `origin`.
  static HoiSequence from_components(const torch::Tensor& left_rot,     // [T,16,3,3]
                                     const torch::Tensor& left_trans,   // [T,3]
                                     const torch::Tensor& right_rot,    // [T,16,3,3]
                                     const torch::Tensor& right_trans,  // [T,3]
                                     const torch::Tensor& obj_angle,    // [T]
                                     const torch::Tensor& obj_rot,      // [T,3,3]
                                     const torch::Tensor& obj_trans,    // [T,3]
                                     const std::string& object, double fps = 20.0);

  // Throws hoi::Error naming `source` when the width is not 208, the sequence is empty, a value
  // is NaN/Inf, or a 6D rotation is degenerate (columns near zero or parallel).
  void validate(const std::string& source) const;

  // Resampled to `target_fps` (rotations by slerp, the rest linearly); used by importers.
  HoiSequence resampled(double target_fps) const;
};

// seq/<id>.safetensors: tensors "frames" [T,208] and "origin" [3]; metadata object, fps, layout.
void save_sequence(const std::string& path, const HoiSequence& seq, const std::string& id);
HoiSequence load_sequence(const std::string& path);

}  // namespace hoi::data
