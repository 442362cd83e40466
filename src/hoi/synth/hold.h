// Holding: a grasp written in an object part's frame, carried through the object's motion, so a
// held object moves rigidly with the hand and a hand on a lid turns with the lid; and back, the
// object pose that a moving hand carries.
#pragma once
#include <torch/types.h>

#include "hoi/hand/anatomy.h"
#include "hoi/synth/grasp.h"

namespace hoi::synth {

struct HandWorldPose {
  torch::Tensor rotation;  // [n, 3, 3] hand global orientation (joint 0) in the world
  torch::Tensor wrist;     // [n, 3] HandModel translation in the world
};

struct ObjectWorldPose {
  torch::Tensor rotation;  // [n, 3, 3]
  torch::Tensor translation;  // [n, 3]
};

// World pose of the part `part` (0 bottom, 1 top) for object poses R [n,3,3], t [n,3] and
// articulation angle [n]: the top part is turned about the hinge (the canonical z axis) first.
ObjectWorldPose part_world_pose(int part, const torch::Tensor& R, const torch::Tensor& t, const torch::Tensor& angle);

// The hand pose that keeps `grasp` on its part while the object moves: R_hand = R_part · R_grasp,
// wrist = R_part · t_grasp + t.
HandWorldPose hand_from_object(const HandGrasp& grasp, const torch::Tensor& R, const torch::Tensor& t,
                               const torch::Tensor& angle);

// The object pose a hand at `hand` carries when it holds the bottom part with `grasp` (the inverse
// of hand_from_object for part 0). Throws hoi::Error for a grasp on the top part.
ObjectWorldPose object_from_hand(const HandGrasp& grasp, const HandWorldPose& hand);

// The 16 joint rotations of a hand [n,16,3,3]: fingers from anatomical angles [n,16,3] (or [16,3]
// for every frame), joint 0 replaced by the global orientation [n,3,3].
torch::Tensor hand_joint_rotations(const hand::HandAnatomy& anatomy, const torch::Tensor& angles,
                                   const torch::Tensor& global_rotation);

}  // namespace hoi::synth
