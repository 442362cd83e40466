// The MANO-topology skeleton every hand model shares: joint order, parents, keypoints and sides.
// Kept free of LibTorch so sequence formats and the CLI can name joints without it.
#pragma once
#include <array>
#include <string>

#include "hoi/core/side.h"

namespace hoi::hand {

using hoi::parse_side;
using hoi::Side;  // core/side.h, with side_name and parse_side
using hoi::side_name;

constexpr int kNumJoints = 16;
constexpr int kNumTips = 5;
constexpr int kNumKeypoints = kNumJoints + kNumTips;

// MANO's 21 keypoints: the 16 joints in MANO's joint order (the wrist, then four fingers as
// chains of three: index, middle, pinky, ring; then the thumb; joint 1 + 3c + k is link k of
// chain c, k = 0 the MCP/CMC), then the fingertips. Indices below 16 are also joint indices.
enum Keypoint : int {
  kWrist = 0,
  kIndexMcp,
  kIndexPip,
  kIndexDip,
  kMiddleMcp,
  kMiddlePip,
  kMiddleDip,
  kPinkyMcp,
  kPinkyPip,
  kPinkyDip,
  kRingMcp,
  kRingPip,
  kRingDip,
  kThumbCmc,
  kThumbMcp,
  kThumbIp,
  kThumbTip,
  kIndexTip,
  kMiddleTip,
  kRingTip,
  kPinkyTip,
};

const std::array<int, kNumJoints>& mano_parents();  // -1 for the wrist
// The joint each tip hangs from, in tip order (thumb, index, middle, ring, pinky): 15, 3, 6, 12, 9.
const std::array<int, kNumTips>& tip_parents();
// The keypoint a joint's bone points at: the next joint of its chain, or the chain's tip
// (joint 0 points at the middle MCP).
int bone_child_keypoint(int joint);
const std::array<const char*, kNumKeypoints>& keypoint_names();  // "wrist", "index_mcp", …

}  // namespace hoi::hand
