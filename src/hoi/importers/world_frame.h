// Putting a capture's world into hoigpt's: z up, the support plane at z = 0 (docs/real-data.md).
#pragma once

#include <torch/types.h>

#include <ostream>
#include <string>
#include <vector>

namespace hoi::objects {
class Object;
}

namespace hoi::importers {

// The rotation [3, 3] that turns the signed world axis `axis` (x | y | z | -x | -y | -z) onto +z;
// another value is an error naming `option`.
torch::Tensor up_rotation(const std::string& axis, const std::string& option);

// The signed axis name ("x", "-z", …) closest to the direction `v` [3].
std::string nearest_axis_name(const torch::Tensor& v);

struct UpEstimate {
  std::string axis;    // the chosen signed axis
  std::string scores;  // every axis's score, for the log
};
// The up axis of a capture from its objects' positions [T, 3] (metres), one track per sequence:
// objects are lifted off a support they never sink below, so along up their displacement from
// the first frame reaches high (95th percentile) and never far below 0 (5th percentile, weighed
// 4x). Throws when no object rises 2 cm anywhere: the axis cannot be told, pass it.
UpEstimate estimate_up_axis(const std::vector<torch::Tensor>& positions);

// The up axis an importer uses: `up` itself, or for "auto" estimate_up_axis(positions), said on
// `log` with its scores under `command`'s name.
std::string choose_up_axis(const std::string& up, const std::vector<torch::Tensor>& positions,
                           const std::string& command, std::ostream& log);

// The object's own signed axis that points up (+z) when it is turned by R [3, 3].
std::string upward_axis(const torch::Tensor& R);

// The lowest z an object posed by angle [T], R [T, 3, 3], t [T, 3] reaches: the frame whose
// surface samples are lowest, then that frame's mesh vertices.
double lowest_point(const objects::Object& object, const torch::Tensor& angle, const torch::Tensor& R,
                    const torch::Tensor& t);

}  // namespace hoi::importers
