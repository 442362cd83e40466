// Named hand poses (rest, fist, pinch and grasp presets) as anatomical angles: the data engine's
// starting grasps and the CLI's `hand show --pose`.
#pragma once
#include <torch/types.h>

#include <string>
#include <vector>

namespace hoi::hand {

// "rest", "fist", "pinch", "power", "precision", "lateral".
const std::vector<std::string>& pose_names();

// [16, 3] (twist, spread, bend) in radians for HandAnatomy / HandModel::forward_angles; joint 0
// (global orientation) is zero. The same angles serve both hands, which the anatomy mirrors.
// Throws hoi::Error listing the known names.
torch::Tensor pose_angles(const std::string& name);

}  // namespace hoi::hand
