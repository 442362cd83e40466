// The named poses' angles, in degrees per joint as (twist, spread, bend), tuned on the WebXR hand
// (docs/hand-model.md gives the measured fingertip distances).
#include "hoi/hand/poses.h"

#include <array>
#include <map>

#include "hoi/core/error.h"
#include "hoi/hand/topology.h"

namespace hoi::hand {
namespace {

using Degrees = std::array<std::array<float, 3>, kNumJoints>;

// Rows in MANO order: wrist; index, middle, pinky, ring (MCP, PIP, DIP); thumb (CMC, MCP, IP).
// clang-format off
const std::map<std::string, Degrees>& table() {
  static const std::map<std::string, Degrees> poses = {
      {"rest", Degrees{}},
      // Fingers curled into the palm, thumb across the middle phalanges of index and middle.
      {"fist", Degrees{{{0, 0, 0},
                        {0, 0, 85}, {0, 0, 90}, {0, 0, 60},
                        {0, 0, 85}, {0, 0, 90}, {0, 0, 60},
                        {0, 0, 85}, {0, 0, 90}, {0, 0, 60},
                        {0, 0, 85}, {0, 0, 90}, {0, 0, 60},
                        {1, 26, 15}, {0, -8, 45}, {0, 0, 81}}}},
      // Thumb tip on index tip (tip keypoints ~9 mm apart), other fingers relaxed.
      {"pinch", Degrees{{{0, 0, 0},
                         {0, 0, 55}, {0, 0, 59}, {0, 0, 42},
                         {0, 0, 20}, {0, 0, 25}, {0, 0, 15},
                         {0, 0, 20}, {0, 0, 25}, {0, 0, 15},
                         {0, 0, 20}, {0, 0, 25}, {0, 0, 15},
                         {1, 20, 37}, {0, -5, 9}, {0, 0, 25}}}},
      // Cylindrical wrap around a ~4 cm bar lying across the palm (along z).
      {"power", Degrees{{{0, 0, 0},
                         {0, 0, 50}, {0, 0, 75}, {0, 0, 50},
                         {0, 0, 52}, {0, 0, 72}, {0, 0, 48},
                         {0, 0, 40}, {0, 0, 65}, {0, 0, 43},
                         {0, 0, 45}, {0, 0, 70}, {0, 0, 46},
                         {3, 24, 38}, {0, -5, 34}, {0, 0, 48}}}},
      // Tripod: thumb, index and middle tips ~4.5 cm apart around a small ball.
      {"precision", Degrees{{{0, 0, 0},
                             {0, 0, 45}, {0, 0, 45}, {0, 0, 30},
                             {0, 0, 45}, {0, 0, 45}, {0, 0, 30},
                             {0, 0, 40}, {0, 0, 50}, {0, 0, 30},
                             {0, 0, 40}, {0, 0, 50}, {0, 0, 30},
                             {14, 37, 33}, {0, -8, 25}, {0, 0, 24}}}},
      // Key grip: thumb pad on the radial side of the curled index finger.
      {"lateral", Degrees{{{0, 0, 0},
                           {0, 0, 60}, {0, 0, 70}, {0, 0, 45},
                           {0, 0, 75}, {0, 0, 85}, {0, 0, 55},
                           {0, 0, 80}, {0, 0, 90}, {0, 0, 60},
                           {0, 0, 80}, {0, 0, 90}, {0, 0, 60},
                           {-7, 8, 13}, {0, -7, 17}, {0, 0, 68}}}},
  };
  return poses;
}
// clang-format on

}  // namespace

const std::vector<std::string>& pose_names() {
  static const std::vector<std::string> names = {"rest", "fist", "pinch", "power", "precision", "lateral"};
  return names;
}

torch::Tensor pose_angles(const std::string& name) {
  auto it = table().find(name);
  if (it == table().end()) {
    std::string known;
    for (const auto& n : pose_names()) known += (known.empty() ? "" : ", ") + n;
    throw Error("unknown hand pose '" + name + "': use one of " + known);
  }
  auto out = torch::empty({kNumJoints, 3});  // [16, 3]
  auto a = out.accessor<float, 2>();
  constexpr float kDegree = static_cast<float>(3.14159265358979323846 / 180.0);
  for (int j = 0; j < kNumJoints; ++j)
    for (int c = 0; c < 3; ++c) a[j][c] = it->second[static_cast<size_t>(j)][static_cast<size_t>(c)] * kDegree;
  return out;
}

}  // namespace hoi::hand
