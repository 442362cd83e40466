// Holding: a grasp written in an object part's frame, carried through the object's motion, so a
// held object moves rigidly with the hand and a hand on a lid turns with the lid. The sequence
// builder poses every held hand of every frame with these.
#pragma once
#include <torch/types.h>

#include "hoi/geometry/rigid.h"
#include "hoi/hand/anatomy.h"

namespace hoi::synth {

// World pose of the part `part` (0 bottom, 1 top) of an object at pose `object` with
// articulation `angle` (rad): the top part is turned about the hinge (the canonical z axis)
// first. Throws hoi::Error for another part.
geometry::Posed part_world_pose(int part, const geometry::Posed& object, double angle);

// The world pose of a hand (global orientation, HandModel translation) that holds part `part`
// with the grasp `in_part` (the hand's pose in that part's frame): R = R_part · R_grasp,
// wrist = R_part · t_grasp + t_part.
geometry::Posed hand_world_pose(const geometry::Posed& in_part, int part, const geometry::Posed& object, double angle);

// The 16 joint rotations of a hand [n,16,3,3]: fingers from anatomical angles [n,16,3] (or [16,3]
// for every frame), joint 0 replaced by the global orientation [n,3,3].
torch::Tensor hand_joint_rotations(const hand::HandAnatomy& anatomy, const torch::Tensor& angles,
                                   const torch::Tensor& global_rotation);

}  // namespace hoi::synth
