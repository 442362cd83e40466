// Forward kinematics and linear blend skinning with MANO's semantics, shared by every hand model:
// batched over frames, differentiable, and written as a few batched ops per kinematic level.
#pragma once
#include <torch/types.h>

namespace hoi::hand {

struct HandOutput;

struct Kinematics {
  torch::Tensor rotations;  // [B, 16, 3, 3] global rotation of each joint
  torch::Tensor positions;  // [B, 16, 3] posed joint positions (before any translation)
};

// rotations [B, 16, 3, 3] relative to the parent in canonical axes (MANO order, topology.h);
// rest_joints [16, 3] or [B, 16, 3]. G_0 = T(J_0) R_0, G_j = G_parent T(J_j - J_parent) R_j.
Kinematics forward_kinematics(const torch::Tensor& rotations, const torch::Tensor& rest_joints);

// v' = sum_j w_j G_j T(-J_j) v. rest_vertices [V, 3] or [B, V, 3]; weights [V, 16] -> [B, V, 3].
torch::Tensor skin_vertices(const Kinematics& fk, const torch::Tensor& rest_joints, const torch::Tensor& rest_vertices,
                            const torch::Tensor& weights);

// The five tips as points rigidly attached to their distal joints (tip_parents()):
// rest_tips [5, 3] or [B, 5, 3] -> [B, 5, 3].
torch::Tensor attach_tips(const Kinematics& fk, const torch::Tensor& rest_joints, const torch::Tensor& rest_tips);

// Adds translation [B, 3] (nothing when undefined) to the output's vertices, joints and keypoints.
void add_translation(HandOutput& out, const torch::Tensor& translation);

}  // namespace hoi::hand
