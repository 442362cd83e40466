// Decode-time penetration refinement: decoded hands are nudged out of the object they sink
// into, the way HOI synthesis pipelines post-process generated grasps. The tokenizer's network
// is left alone; this acts on decoded frames only (`tokenizer decode --refine N`,
// `tokenizer eval --refine N`, or a model folder's decode.refine_steps).
//
// Per hand and frame an offset to the wrist translation (in cm) and to the 16 joint rotations
// (6D) minimises, by Adam with a cosine-decayed step,
//   E = mean over hand-frames of  sum_v relu(-D(v))^2 + linear * relu(-D(v))   (D: signed distance, cm)
//     + spheres * sum_i e(r_i - D(c_i)), e(x) = relu(x)^2 + linear * relu(x)
//                       (the hand's inscribed spheres, HandSubset::sphere_*: the volume vertices miss)
//     + stay   * |offset|^2                                       (stay near the decoded pose)
//     + keep * sum over decoded contact vertices of relu(D - tau)^2  (contact kept)
//     + contact * relu(min_v D(v) - tau/2)^2 on hand-frames decoded in contact (the frame stays in contact)
//     + smooth * |offset_t - offset_{t-1}|^2                      (no new jitter)
// at the decoded object pose, which is not changed.
#pragma once
#include <torch/types.h>

#include "hoi/hand/hand_subset.h"

namespace hoi::objects {
class Object;
}

namespace hoi::tokenizer {

struct RefineOptions {
  int steps = 0;                   // Adam steps; 0 leaves the frames as decoded
  double lr = 0.05;                // Adam step size of every variable (decayed to a tenth over the steps)
  double rotation_scale = 0.2;     // a rotation offset is rotation_scale * its variable
  double translation_scale = 4.0;  // a wrist offset is translation_scale cm * its variable
  // Weight of the depth itself next to its square: the square's pull fades as a vertex nears the
  // surface, where the stay term would hold it a millimetre or two inside.
  double linear = 6.0;
  // Weight of the inscribed spheres' depth (a sphere i is in when D(c_i) < r_i): they see the
  // fingers or palm that pass through a thin wall, where every vertex lies outside. 0 = vertices only.
  double spheres = 4.0;
  // Before the descent, a hand-frame cut deeper than escape_from_mm (a vertex or a sphere) tries
  // rigid wrist shifts along 26 directions by 1..escape_cm cm and starts from the one with the
  // least penetration, when that halves it: a hand inside a bulky object, whose spheres pull
  // towards opposite faces, gets out instead of staying balanced inside. 0 = off.
  double escape_cm = 8.0;
  double escape_from_mm = 10.0;
  double stay = 0.05;
  double smooth = 1.0;
  double keep = 0.03;  // weight holding decoded contact vertices (within tau_m) on the surface
  // Weight holding a hand-frame decoded in contact (a vertex within tau_m) in contact: the nearest
  // vertex, whichever it becomes, is pulled back within tau_m / 2, so a hand pushed out of a wall
  // still touches it.
  double contact = 30.0;
  double tau_m = 0.005;
  double near_m = 0.01;  // only hand-frames with a vertex this close to the object are moved,
  int pad = 2;           //   and `pad` frames either side of them
  int vertices = 778;    // hand vertices queried, evenly strided over the mesh (WebXR: 1360)
};

struct RefineReport {
  int steps = 0;               // steps run (0 when nothing penetrated)
  double depth_before_mm = 0;  // deepest decoded vertex inside the object, before and after
  double depth_after_mm = 0;
  double sphere_before_mm = 0;  // deepest inscribed sphere's overlap r_i - D(c_i), before and after
  double sphere_after_mm = 0;
  double max_shift_mm = 0;  // largest wrist translation change
};

// frames [T, 208] (world units, as decoded) -> refined frames [T, 208]; the object block is
// copied unchanged. `hands` are the left and the right hand models' subsets
// (make_hand_subset(model, options.vertices)).
torch::Tensor refine_penetration(const torch::Tensor& frames, const objects::Object& object,
                                 const hand::HandSubset hands[2], const RefineOptions& options,
                                 RefineReport* report = nullptr);

}  // namespace hoi::tokenizer
