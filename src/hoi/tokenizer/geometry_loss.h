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

#include "hoi/data/frame_pose.h"
#include "hoi/hand/hand_subset.h"

namespace hoi::tokenizer {

// The posed hands and frame poses the losses take (hand/hand_subset.h, data/frame_pose.h).
using data::FramePose;
using data::split_frames;
using hand::HandPoints;
using hand::HandSubset;
using hand::make_hand_subset;
using hand::pose_subset;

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
GeometryTerms geometry_losses(const HandPoints& pred, const HandPoints& gt, const SdfFn& pred_sdf, const SdfFn& gt_sdf,
                              double phi_m, double tau_m);

}  // namespace hoi::tokenizer
