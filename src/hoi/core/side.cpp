#include "hoi/core/side.h"

#include "hoi/core/error.h"

namespace hoi {

std::string side_name(Side side) { return side == Side::kLeft ? "left" : "right"; }

Side parse_side(const std::string& name) {
  if (name == "left" || name == "l") return Side::kLeft;
  if (name == "right" || name == "r") return Side::kRight;
  throw Error("unknown hand side '" + name + "': use 'left' or 'right'");
}

}  // namespace hoi
