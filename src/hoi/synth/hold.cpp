// Holding: grasps carried through the object's motion and the hinge of its lid.
#include "hoi/synth/hold.h"

#include <ATen/ATen.h>

#include "hoi/core/error.h"
#include "hoi/objects/object.h"

namespace hoi::synth {

geometry::Posed part_world_pose(int part, const geometry::Posed& object, double angle) {
  if (part != 0 && part != 1)
    throw Error("part_world_pose: part must be 0 (bottom) or 1 (top), got " + std::to_string(part));
  if (part == 0) return object;
  const auto A = geometry::mat_cast<double>(objects::articulation_rotation(static_cast<float>(angle)));
  return {object.R * A, object.t};
}

geometry::Posed hand_world_pose(const geometry::Posed& in_part, int part, const geometry::Posed& object, double angle) {
  const geometry::Posed p = part_world_pose(part, object, angle);
  return {p.R * in_part.R, p.R * in_part.t + p.t};
}

torch::Tensor hand_joint_rotations(const hand::HandAnatomy& anatomy, const torch::Tensor& angles,
                                   const torch::Tensor& global_rotation) {
  const int64_t n = global_rotation.size(0);
  auto a = angles.dim() == 2 ? angles.unsqueeze(0).expand({n, 16, 3}) : angles;  // [n,16,3]
  if (a.sizes() != c10::IntArrayRef{n, 16, 3})
    throw Error("hand_joint_rotations: angles must be [16,3] or [n,16,3] for n global rotations");
  auto rot = anatomy.to_rotations(a.to(global_rotation.scalar_type())).clone();  // [n,16,3,3]
  rot.select(1, 0).copy_(global_rotation);
  return rot;
}

}  // namespace hoi::synth
