// Names and index tables of the MANO-topology skeleton (topology.h).
#include "hoi/hand/topology.h"

#include "hoi/core/error.h"

namespace hoi::hand {

const std::array<int, kNumJoints>& mano_parents() {
  static const std::array<int, kNumJoints> parents = {-1, 0, 1, 2, 0, 4, 5, 0, 7, 8, 0, 10, 11, 0, 13, 14};
  return parents;
}

const std::array<int, kNumTips>& tip_parents() {
  static const std::array<int, kNumTips> parents = {kThumbIp, kIndexDip, kMiddleDip, kRingDip, kPinkyDip};
  return parents;
}

int bone_child_keypoint(int joint) {
  check(joint >= 0 && joint < kNumJoints, "bone_child_keypoint: joint " + std::to_string(joint) + " is outside 0..15");
  if (joint == kWrist) return kMiddleMcp;
  if (joint % 3 != 0) return joint + 1;
  // The last link of chain (joint - 1) / 3: index, middle, pinky, ring, thumb.
  static const std::array<int, 5> chain_tip = {kIndexTip, kMiddleTip, kPinkyTip, kRingTip, kThumbTip};
  return chain_tip[static_cast<size_t>((joint - 1) / 3)];
}

const std::array<const char*, kNumKeypoints>& keypoint_names() {
  static const std::array<const char*, kNumKeypoints> names = {
      "wrist",     "index_mcp", "index_pip", "index_dip", "middle_mcp", "middle_pip", "middle_dip",
      "pinky_mcp", "pinky_pip", "pinky_dip", "ring_mcp",  "ring_pip",   "ring_dip",   "thumb_cmc",
      "thumb_mcp", "thumb_ip",  "thumb_tip", "index_tip", "middle_tip", "ring_tip",   "pinky_tip"};
  return names;
}

}  // namespace hoi::hand
