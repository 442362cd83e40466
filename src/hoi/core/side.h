// Left and right: the one side type of the project, shared by sequence formats, hand models and
// measures, so a format need not include the hand model to name a hand.
#pragma once
#include <string>

namespace hoi {

enum class Side { kLeft, kRight };
std::string side_name(Side side);          // "left" / "right"
Side parse_side(const std::string& name);  // "left"/"l"/"right"/"r"; throws hoi::Error otherwise

}  // namespace hoi
