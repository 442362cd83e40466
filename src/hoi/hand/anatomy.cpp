// Anatomical axes from the rest skeleton, and joint limits from manotorch's anatomy constraints
// (../shared/notes/hoi-facts.md, top table).
#include "hoi/hand/anatomy.h"

#include <array>
#include <limits>
#include <string>
#include <vector>

#include "hoi/core/error.h"
#include "hoi/geometry/rigid.h"
#include "hoi/geometry/rotation.h"

namespace hoi::hand {
namespace {

using geometry::Vec3f;

constexpr float kDegree = static_cast<float>(3.14159265358979323846 / 180.0);

// Degrees, per joint: twist lo/hi, spread lo/hi, bend lo/hi. Hinges (PIP, DIP, thumb IP) only
// bend; index and pinky MCPs get ±10° of spread where middle and ring get ±5°.
struct Limit {
  float twist_lo, twist_hi, spread_lo, spread_hi, bend_lo, bend_hi;
};
constexpr Limit kMcpWide{0, 0, -10, 10, 0, 90};
constexpr Limit kMcpNarrow{0, 0, -5, 5, 0, 90};
constexpr Limit kHinge{0, 0, 0, 0, 0, 90};
constexpr std::array<Limit, kNumJoints - 1> kLimits = {
    kMcpWide,
    kHinge,
    kHinge,  // index
    kMcpNarrow,
    kHinge,
    kHinge,  // middle
    kMcpWide,
    kHinge,
    kHinge,  // pinky
    kMcpNarrow,
    kHinge,
    kHinge,                          // ring
    Limit{-45, 45, -15, 45, 0, 45},  // thumb CMC
    Limit{0, 0, -10, 10, 0, 90},     // thumb MCP
    kHinge,                          // thumb IP
};

Vec3f row(const torch::Tensor& t, int64_t i) {
  auto a = t.accessor<float, 2>();
  return {a[i][0], a[i][1], a[i][2]};
}

Vec3f perpendicular_part(const Vec3f& v, const Vec3f& unit) { return v - unit * dot(v, unit); }

// A unit vector perpendicular to `unit`, from `preferred` when that is not (anti)parallel.
Vec3f unit_perpendicular(const Vec3f& unit, const Vec3f& preferred, const Vec3f& fallback) {
  for (const Vec3f& c : {preferred, fallback, Vec3f{1, 0, 0}, Vec3f{0, 1, 0}}) {
    Vec3f p = perpendicular_part(c, unit);
    if (norm(p) > 1e-4f) return normalized(p);
  }
  return {0, 0, 1};
}

// Palm normal (pointing out of the palm) from the skeleton: (index MCP - pinky MCP) x (middle
// MCP - wrist) points out of the palm of a right hand and out of the back of a left hand.
Vec3f palm_normal(Side side, const torch::Tensor& kp) {
  Vec3f n = cross(row(kp, kIndexMcp) - row(kp, kPinkyMcp), row(kp, kMiddleMcp) - row(kp, kWrist));
  return normalized(side == Side::kRight ? n : -n);
}

void check_shape(const torch::Tensor& t, std::vector<int64_t> shape, const std::string& fn, const std::string& arg) {
  bool ok = t.defined() && t.sizes().vec() == shape;
  std::string want = "[";
  for (size_t i = 0; i < shape.size(); ++i) want += (i ? ", " : "") + std::to_string(shape[i]);
  check(ok, "HandAnatomy::" + fn + ": " + arg + " must have shape " + want + "]" +
                (t.defined() ? ", got " + std::string(c10::str(t.sizes())) : ", got none"));
}

void check_angles(const torch::Tensor& a, const char* fn) {
  check(a.defined() && a.dim() >= 2 && a.size(-2) == kNumJoints && a.size(-1) == 3,
        std::string("HandAnatomy::") + fn +
            ": angles must have shape [..., 16, 3] (twist, spread, "
            "bend per joint), got " +
            (a.defined() ? std::string(c10::str(a.sizes())) : "none"));
}

}  // namespace

torch::Tensor HandAnatomy::skeleton_pad_directions(Side side, const torch::Tensor& rest_keypoints) {
  check_shape(rest_keypoints, {kNumKeypoints, 3}, "skeleton_pad_directions", "rest_keypoints");
  auto kp = rest_keypoints.detach().to(torch::kCPU, torch::kFloat).contiguous();
  Vec3f n = palm_normal(side, kp);
  auto pads = torch::empty({kNumJoints, 3});  // [16, 3]
  auto p = pads.accessor<float, 2>();
  for (int j = 0; j < kNumJoints; ++j) {
    Vec3f d = j >= kThumbCmc ? normalized(row(kp, kPinkyMcp) - row(kp, j)) : n;
    p[j][0] = d.x, p[j][1] = d.y, p[j][2] = d.z;
  }
  return pads;
}

HandAnatomy HandAnatomy::build(Side side, const torch::Tensor& rest_keypoints, const torch::Tensor& pad_directions) {
  check_shape(rest_keypoints, {kNumKeypoints, 3}, "build", "rest_keypoints");
  check_shape(pad_directions, {kNumJoints, 3}, "build", "pad_directions");
  auto kp = rest_keypoints.detach().to(torch::kCPU, torch::kFloat).contiguous();
  auto pads = pad_directions.detach().to(torch::kCPU, torch::kFloat).contiguous();
  const Vec3f n_palm = palm_normal(side, kp);
  const Vec3f radial = normalized(row(kp, kIndexMcp) - row(kp, kPinkyMcp));  // toward the thumb

  HandAnatomy a;
  a.axes_ = torch::eye(3).repeat({kNumJoints, 1, 1});  // [16, 3, 3]
  const float inf = std::numeric_limits<float>::infinity();
  a.lower_ = torch::full({kNumJoints, 3}, -inf);  // [16, 3]
  a.upper_ = torch::full({kNumJoints, 3}, inf);   // [16, 3]
  auto ax = a.axes_.accessor<float, 3>();
  auto lo = a.lower_.accessor<float, 2>();
  auto hi = a.upper_.accessor<float, 2>();
  for (int j = 1; j < kNumJoints; ++j) {
    Vec3f d = normalized(row(kp, bone_child_keypoint(j)) - row(kp, j));
    Vec3f n = unit_perpendicular(d, row(pads, j), n_palm);
    Vec3f bend = normalized(cross(d, n));  // rotating d about it moves d toward n
    Vec3f twist = side == Side::kRight ? d : -d;
    Vec3f reference = j >= kThumbCmc ? n_palm : radial;
    Vec3f spread = dot(cross(n, d), reference) >= 0 ? n : -n;
    const Vec3f cols[3] = {twist, spread, bend};
    for (int c = 0; c < 3; ++c)
      for (int r = 0; r < 3; ++r) ax[j][r][c] = cols[c][r];
    const Limit& l = kLimits[static_cast<size_t>(j - 1)];
    lo[j][0] = l.twist_lo * kDegree, hi[j][0] = l.twist_hi * kDegree;
    lo[j][1] = l.spread_lo * kDegree, hi[j][1] = l.spread_hi * kDegree;
    lo[j][2] = l.bend_lo * kDegree, hi[j][2] = l.bend_hi * kDegree;
  }
  return a;
}

torch::Tensor HandAnatomy::to_axis_angle(const torch::Tensor& angles) const {
  check_angles(angles, "to_axis_angle");
  auto axes = axes_.to(angles.device(), angles.scalar_type());
  return torch::matmul(axes, angles.unsqueeze(-1)).squeeze(-1);  // [..., 16, 3]
}

torch::Tensor HandAnatomy::to_rotations(const torch::Tensor& angles) const {
  return geometry::axis_angle_to_matrix(to_axis_angle(angles));  // [..., 16, 3, 3]
}

torch::Tensor HandAnatomy::from_rotations(const torch::Tensor& rotations) const {
  check(rotations.defined() && rotations.dim() >= 3 && rotations.size(-3) == kNumJoints && rotations.size(-2) == 3 &&
            rotations.size(-1) == 3,
        "HandAnatomy::from_rotations: rotations must have shape [..., 16, 3, 3], got " +
            (rotations.defined() ? std::string(c10::str(rotations.sizes())) : "none"));
  auto aa = geometry::matrix_to_axis_angle(rotations);  // [..., 16, 3]
  auto axes = axes_.to(rotations.device(), rotations.scalar_type());
  return torch::matmul(axes.transpose(-1, -2), aa.unsqueeze(-1)).squeeze(-1);  // [..., 16, 3]
}

torch::Tensor HandAnatomy::clamp(const torch::Tensor& angles) const {
  check_angles(angles, "clamp");
  return torch::max(torch::min(angles, upper_.to(angles.device(), angles.scalar_type())),
                    lower_.to(angles.device(), angles.scalar_type()));
}

torch::Tensor HandAnatomy::limit_violation(const torch::Tensor& angles) const {
  check_angles(angles, "limit_violation");
  auto lo = lower_.to(angles.device(), angles.scalar_type());
  auto hi = upper_.to(angles.device(), angles.scalar_type());
  return (torch::relu(lo - angles) + torch::relu(angles - hi)).sum({-2, -1});  // [...]
}

void HandAnatomy::to(torch::Device device) {
  axes_ = axes_.to(device);
  lower_ = lower_.to(device);
  upper_ = upper_.to(device);
}

}  // namespace hoi::hand
