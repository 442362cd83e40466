// Carrying grasps through object motion and objects through hand motion.
#include "hoi/synth/hold.h"

#include <ATen/ATen.h>

#include "hoi/core/error.h"
#include "hoi/objects/object.h"

namespace hoi::synth {
namespace {

int64_t frames_of(const torch::Tensor& R, const torch::Tensor& t, const torch::Tensor& angle) {
  const int64_t n = R.size(0);
  if (R.dim() != 3 || R.size(1) != 3 || R.size(2) != 3 || t.sizes() != c10::IntArrayRef{n, 3} ||
      angle.sizes() != c10::IntArrayRef{n})
    throw Error("object poses must be R [n,3,3], t [n,3] and angle [n] with one n");
  return n;
}

}  // namespace

ObjectWorldPose part_world_pose(int part, const torch::Tensor& R, const torch::Tensor& t, const torch::Tensor& angle) {
  frames_of(R, t, angle);
  if (part != 0 && part != 1) throw Error("part_world_pose: part must be 0 (bottom) or 1 (top), got " + std::to_string(part));
  if (part == 0) return {R, t};
  auto A = objects::articulation_rotation(angle.to(R.scalar_type()));  // [n,3,3]
  return {torch::matmul(R, A), t};
}

HandWorldPose hand_from_object(const HandGrasp& grasp, const torch::Tensor& R, const torch::Tensor& t,
                               const torch::Tensor& angle) {
  auto part = part_world_pose(grasp.part, R, t, angle);
  auto Rg = grasp.rotation.to(R.options());      // [3,3]
  auto tg = grasp.translation.to(R.options());   // [3]
  HandWorldPose out;
  out.rotation = torch::matmul(part.rotation, Rg);                                             // [n,3,3]
  out.wrist = torch::matmul(part.rotation, tg.view({3, 1})).squeeze(-1) + part.translation;  // [n,3]
  return out;
}

ObjectWorldPose object_from_hand(const HandGrasp& grasp, const HandWorldPose& hand) {
  if (grasp.part != 0) throw Error("object_from_hand: a hand on the top part does not carry the object");
  auto Rg = grasp.rotation.to(hand.rotation.options());
  auto tg = grasp.translation.to(hand.rotation.options());
  ObjectWorldPose out;
  out.rotation = torch::matmul(hand.rotation, Rg.t());                                                  // [n,3,3]
  out.translation = hand.wrist - torch::matmul(out.rotation, tg.view({3, 1})).squeeze(-1);            // [n,3]
  return out;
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
