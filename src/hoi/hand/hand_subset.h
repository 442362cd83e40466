// A hand model reduced to evenly strided vertices plus its 21 keypoints: what the tokenizer's
// losses, its code search and its decode-time refinement pose, many frames at a time.
#pragma once
#include <torch/types.h>

#include "hoi/hand/hand_model.h"

namespace hoi::hand {

struct HandSubset {
  torch::Tensor rest_vertices;  // [K, 3]
  torch::Tensor weights;        // [K, 16]
  torch::Tensor rest_joints;    // [16, 3]
  torch::Tensor rest_tips;      // [5, 3]
  torch::Tensor vertex_ids;     // [K] int64, into the full mesh
  double vertex_area_m2 = 0;    // the rest mesh's surface area / K: the patch each vertex stands for
  // Spheres inscribed in the rest mesh along the bones (wrist to each MCP/CMC, joint to joint,
  // last joint to tip): sphere i is centred at (1 - u_i) keypoint a_i + u_i keypoint b_i, so it
  // follows its bone rigidly, with radius r_i, the centre's distance to the rest surface. They fill
  // the hand's volume, which surface vertices alone do not: a finger through a thin wall has every
  // vertex outside the object but spheres inside it.
  torch::Tensor sphere_a, sphere_b;  // [S] int64 keypoint indices
  torch::Tensor sphere_u;            // [S] float32 in [0, 1)
  torch::Tensor sphere_radius;       // [S] float32 metres
};
// `n` vertices of `model`, evenly strided over its vertex order (all of them when n exceeds the count).
HandSubset make_hand_subset(const HandModel& model, int n);

struct HandPoints {
  torch::Tensor vertices;   // [N, K, 3]
  torch::Tensor keypoints;  // [N, 21, 3]
};
// rotations [N, 16, 3, 3], translation [N, 3] -> posed subset (differentiable).
HandPoints pose_subset(const HandSubset& hand, const torch::Tensor& rotations, const torch::Tensor& translation);
// Sphere centres [N, S, 3] of a posed hand's keypoints [N, 21, 3] (differentiable).
torch::Tensor sphere_centres(const HandSubset& hand, const torch::Tensor& keypoints);
// Both hands, left then right: vertices [N, 2K, 3] and keypoints [N, 42, 3].
HandPoints pose_both_hands(const HandSubset hands[2], const torch::Tensor rotations[2],
                           const torch::Tensor translations[2]);

// One hand posed without autograd, in plain float loops over the frames (the code search's many
// small poses): what rot6d_to_matrix, pose_subset and its skinning compute, to float rounding.
struct PosedSkeleton {
  torch::Tensor keypoints;   // [N, 21, 3], translation added
  torch::Tensor transforms;  // [N, 16, 12]: each joint's skinning transform [R_j | p_j + t - R_j J_j], row-major
};
// rot6d [N, 16, 6] (6D rotations relative to the parent, as in a frame), translation [N, 3]; CPU
// float32 (views are fine; other devices and dtypes throw).
PosedSkeleton pose_skeleton_values(const HandSubset& hand, const torch::Tensor& rot6d,
                                   const torch::Tensor& translation);
// Subset vertex `v` of a posed skeleton: sum_j w_vj A_j [v_rest; 1]. `transforms` points at one
// hand-frame's 16 x 12 floats.
void skin_vertex_values(const HandSubset& hand, int64_t v, const float* transforms, float out[3]);

}  // namespace hoi::hand
