// The grasp types the library and its optimiser share: the kinds, one hand of a grasp, a grasp
// and the options that find them (grasp.h holds the library, grasp_optimize.h the optimiser).
#pragma once
#include <torch/types.h>

#include <cstdint>
#include <string>
#include <vector>

#include "hoi/hand/topology.h"

namespace hoi::synth {

enum class GraspKind { power, precision, two_hand, lid };
constexpr int kNumGraspKinds = 4;
const char* to_string(GraspKind kind);  // "power" | "precision" | "two_hand" | "lid"
const std::vector<GraspKind>& grasp_kinds();

// One hand of a grasp, written in the canonical frame of the object part it holds. At articulation
// angle 0 both parts share the object's canonical frame; when the lid turns, a hand on the top
// part moves with it (x_object = articulation_rotation(angle) x_part).
struct HandGrasp {
  hand::Side side = hand::Side::kRight;
  int part = 0;                 // 0 bottom, 1 top: the part whose frame the pose is written in
  torch::Tensor angles;         // [16, 3] anatomical finger angles, joint 0 zero
  torch::Tensor rotation;       // [3, 3] hand global orientation in the part frame
  torch::Tensor translation;    // [3] HandModel translation in the part frame (the wrist, webxr)
  torch::Tensor open_angles;    // [16, 3] pre-grasp pose: the fingers opened toward rest
  torch::Tensor approach;       // [3] unit, from the object toward the palm (part frame)
  float clearance_m = 0;        // backing off this far along `approach` with open_angles, and
                                // any further, keeps the hand out of the object (<= 2 mm deep)
  float max_penetration_m = 0;  // deepest hand vertex inside the object (full mesh, angle 0)
  float contact_fraction = 0;   // share of the kind's contact regions within 5 mm of the part
  int contact_vertices = 0;     // hand vertices within 5 mm of the part's surface
  int contact_regions = 0;      // bit r set: region r (0 thumb, 1 index, 2 middle, 3 ring,
                                // 4 pinky, 5 palm) of the kind's regions within 5 mm
};

struct Grasp {
  GraspKind kind = GraspKind::power;
  // power/precision: one hand; two_hand: left, right (both part 0); lid: the hand on the bottom
  // part, then the hand on the top part.
  std::vector<HandGrasp> hands;
  float energy = 0;  // the optimisation energy at the end (lower is better)
  // Force-closure residual of the touching regions: |sum of the object's outward normals at
  // them| / their number. 0: the contacts push against each other (a wrap or a pinch); 1: all
  // on one face (a flat hand). Grasps with closure <= 0.6 are preferred when selecting.
  float closure = 1;
};

struct GraspOptions {
  uint64_t seed = 0;        // same seed (and options) -> identical grasps
  int grasps_per_kind = 8;  // kept per kind and, for power/precision, per hand
  int candidates = 16;      // optimised at once per kind and hand (batch size)
  int steps = 60;           // Adam steps per batch, after the palm settled and the
                            // fingers closed (see docs/grasps.md)
  // While a kind has fewer than this many distinct wrapping grasps (power, precision: per hand;
  // two_hand, lid: half of it, at least 1), another batch of `candidates` is optimised, up to
  // max_batches in all; then non-wrapping survivors fill up to this count.
  int min_grasps_per_kind = 4;
  int max_batches = 3;
  float max_penetration_m = 0.002f;     // reject deeper hand vertices (full mesh)
  float contact_threshold_m = 0.005f;   // a contact region touches within this distance
  int min_contact_regions = 3;          // reject grasps touching fewer regions
  float two_hand_min_size_m = 0.145f;   // two-hand grasps when the 2nd largest rest extent >= this,
  float two_hand_min_length_m = 0.24f;  // or an articulated object's largest one > this
  std::string cache_dir;                // "" = <assets_dir()>/cache
  int workers = 0;                      // get_all's threads over objects (0: one per hardware thread)
  bool use_cache = true;                // false: never read or write the disk cache
};

}  // namespace hoi::synth
