// The geometric losses of the tokenizer (paper eqs. 4-7), through the hand model's skinning and
// the object's signed distance at the decoded object pose. Distances enter in centimetres so
// that the weights (lambda, beta, gamma) are of order one next to the reconstruction loss.
//   penetration (eq. 4): mean over decoded hand vertices inside the object of depth^2.
//   contact approach (eq. 5): over hand keypoints within phi of the surface (decoded or ground
//     truth), the Huber loss (1 cm knee) of the decoded minus the true surface distance, so the
//     hand closes in on the object as the data does instead of hovering or sinking.
//   contact region (eq. 6): over ground-truth vertices within tau of the surface,
//     ||P - P̂|| + max(|D(P̂)| - tau, 0): contact vertices stay where they were and on the surface.
#pragma once
#include <torch/types.h>

#include <functional>

#include "hoi/hand/hand_model.h"

namespace hoi::tokenizer {

// A hand model reduced to `n` evenly strided vertices (plus its 21 keypoints), for losses.
struct HandSubset {
  torch::Tensor rest_vertices;  // [K, 3]
  torch::Tensor weights;        // [K, 16]
  torch::Tensor rest_joints;    // [16, 3]
  torch::Tensor rest_tips;      // [5, 3]
  torch::Tensor vertex_ids;     // [K] int64, into the full mesh
  double vertex_area_m2 = 0;    // the rest mesh's surface area / K: the patch each vertex stands for
};
HandSubset make_hand_subset(const hand::HandModel& model, int n);

struct HandPoints {
  torch::Tensor vertices;   // [N, K, 3]
  torch::Tensor keypoints;  // [N, 21, 3]
};
// rotations [N, 16, 3, 3], translation [N, 3] -> posed subset (differentiable).
HandPoints pose_subset(const HandSubset& hand, const torch::Tensor& rotations, const torch::Tensor& translation);

// Hand and object poses of N frames [N, 208] (world units), split out of the frame layout.
struct FramePose {
  torch::Tensor hand_rot[2], hand_trans[2];  // [N, 16, 3, 3], [N, 3] for the left, the right hand
  torch::Tensor angle, rot, trans;           // object articulation [N], rotation [N, 3, 3], translation [N, 3]
};
FramePose split_frames(const torch::Tensor& frames);
// Both hands posed by `p`: vertices [N, 2K, 3] and keypoints [N, 42, 3], left then right.
HandPoints pose_both_hands(const HandSubset hands[2], const FramePose& p);

// Signed distance (metres, negative inside) of points [N, M, 3] to one object pose per row.
using SdfFn = std::function<torch::Tensor(const torch::Tensor& points)>;

struct GeometryTerms {
  torch::Tensor penetration, contact, region;  // scalars (cm^2, Huber in cm, cm)
};

// Mean distance (cm) between the decoded and the true hand keypoints [N, 21 or 42, 3]: MPJPE as
// a loss, differentiable in `pred`.
torch::Tensor keypoint_error_cm(const torch::Tensor& pred, const torch::Tensor& gt);

// Decoded (pred_*) and ground-truth (gt_*) hand points for N hand-frames; `pred_sdf` measures
// against the decoded object pose, `gt_sdf` against the true one. Terms with no qualifying point
// are zero (and keep the graph).
GeometryTerms geometry_losses(const HandPoints& pred, const HandPoints& gt, const SdfFn& pred_sdf,
                              const SdfFn& gt_sdf, double phi_m, double tau_m);

}  // namespace hoi::tokenizer
