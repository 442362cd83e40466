// Analysis-by-synthesis encoding (the codebook search of CELP speech codecs): the encoder's
// nearest codes are a starting point, and each token is then swapped, one at a time, for the
// one among its `candidates` nearest codes (to the encoder's latent) whose decoded sequence is
// closest to the input, measured in millimetres: hand keypoints of both hands plus the object's
// surface points. The token stream keeps its form (one hand code per hand and one object code
// per window); only the choice of codes changes. Tokenizer::encode runs it when the model
// folder's encode.search_sweeps > 0.
#pragma once
#include <torch/types.h>

#include "hoi/hand/hand_subset.h"
#include "hoi/tokenizer/model.h"

namespace hoi::objects {
class Object;
}

namespace hoi::tokenizer {

struct SearchOptions {
  int sweeps = 0;              // passes over all tokens; 0 = nearest codes only
  int candidates = 16;         // codes considered per token (nearest to the encoder's latent)
  double object_weight = 1.0;  // weight of the object's surface-point error next to the hands'
  // Weight (mm per cm³) of the hands' interpenetration with the decoded object in the objective:
  // per hand-frame, the volume estimate sum over the subset's vertices of depth * the surface
  // patch a vertex stands for (hand::HandSubset::vertex_area_m2), averaged over the hand-frames.
  // Shallow contact over a palm counts as much as a fingertip sunk deep, as in the volume the
  // evaluation voxelises. 0 leaves penetration out.
  double penetration_weight = 0.0;
  // Judge a hand token's candidates on the frames it can change (HoiVqVaeImpl::token_reach_frames)
  // rather than on the whole sequence: the same choice, at a cost that grows with the length
  // instead of its square. false measures every frame (the reference it must agree with).
  bool local = true;
  // Query the volume's SDF only at the vertices that can be inside the object: a hand-frame whose
  // keypoints are all far from it is skipped, and a vertex whose nearest keypoint's signed distance
  // exceeds the vertex's distance from it (plus 1 cm of stretch) is outside. The same volume at a
  // fraction of the queries; false queries every vertex of every hand-frame (the reference).
  bool cull_vertices = true;
};

struct SearchReport {
  double error_before_mm = 0, error_after_mm = 0;      // the objective at the nearest codes and at the end
  double volume_before_cm3 = 0, volume_after_cm3 = 0;  // its penetration part (unweighted), before and after
  int swaps = 0;
  // Where the time went: the candidates' decodes (calls, frames decoded over all candidates) and
  // the measurement of their errors, seconds; of the measurement, posing the hands (keypoints and
  // vertices) and the object's surface points, and the volume's SDF queries.
  int64_t decodes = 0, decoded_frames = 0;
  double decode_seconds = 0, measure_seconds = 0, pose_seconds = 0, volume_seconds = 0;
};

// x [1, T, 208] normalised (T a multiple of frames_per_code), points [1, P, 3] the PointNet input,
// truth [T, 208] world frames -> token ids [T', S]. `hands` as make_hand_subset: the keypoints
// measure the error, the vertices (when penetration_weight > 0) the interpenetration.
torch::Tensor search_codes(HoiVqVaeImpl& model, const torch::Tensor& x, const torch::Tensor& points,
                           const torch::Tensor& truth, const objects::Object& object, const hand::HandSubset hands[2],
                           const SearchOptions& options, SearchReport* report = nullptr);

}  // namespace hoi::tokenizer
