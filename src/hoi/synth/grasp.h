// Grasp libraries for the synthetic HOI data engine: for each object and both hands, plausible
// power, precision, two-hand and lid grasps found by optimisation through the hand's skinning and
// the object's signed distance, cached on disk so the data engine pays for them once.
#pragma once
#include <torch/types.h>

#include <map>
#include <memory>
#include <string>
#include <vector>

#include "hoi/hand/hand_model.h"
#include "hoi/objects/object.h"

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
  int part = 0;                   // 0 bottom, 1 top: the part whose frame the pose is written in
  torch::Tensor angles;           // [16, 3] anatomical finger angles, joint 0 zero
  torch::Tensor rotation;         // [3, 3] hand global orientation in the part frame
  torch::Tensor translation;      // [3] HandModel translation in the part frame (the wrist, webxr)
  torch::Tensor open_angles;      // [16, 3] pre-grasp pose: the fingers opened toward rest
  torch::Tensor approach;         // [3] unit, from the object toward the palm (part frame)
  float clearance_m = 0;          // backing off this far along `approach` with open_angles, and
                                  // any further, keeps the hand out of the object (<= 2 mm deep)
  float max_penetration_m = 0;    // deepest hand vertex inside the object (full mesh, angle 0)
  float contact_fraction = 0;     // share of the kind's contact regions within 5 mm of the part
  int contact_vertices = 0;       // hand vertices within 5 mm of the part's surface
  int contact_regions = 0;        // bit r set: region r (0 thumb, 1 index, 2 middle, 3 ring,
                                  // 4 pinky, 5 palm) of the kind's regions within 5 mm
};

struct Grasp {
  GraspKind kind = GraspKind::power;
  // power/precision: one hand; two_hand: left, right (both part 0); lid: the hand on the bottom
  // part, then the hand on the top part.
  std::vector<HandGrasp> hands;
  float energy = 0;               // the optimisation energy at the end (lower is better)
  // Force-closure residual of the touching regions: |sum of the object's outward normals at
  // them| / their number. 0: the contacts push against each other (a wrap or a pinch); 1: all
  // on one face (a flat hand). Grasps with closure <= 0.6 are preferred when selecting.
  float closure = 1;
};

struct GraspOptions {
  uint64_t seed = 0;                   // same seed (and options) -> identical grasps
  int grasps_per_kind = 8;             // kept per kind and, for power/precision, per hand
  int candidates = 16;                 // optimised at once per kind and hand (batch size)
  int steps = 60;                      // Adam steps per batch, after the palm settled and the
                                       // fingers closed (see docs/grasps.md)
  // While a kind has fewer than this many distinct wrapping grasps (power, precision: per hand;
  // two_hand, lid: half of it, at least 1), another batch of `candidates` is optimised, up to
  // max_batches in all; then non-wrapping survivors fill up to this count.
  int min_grasps_per_kind = 4;
  int max_batches = 3;
  float max_penetration_m = 0.002f;    // reject deeper hand vertices (full mesh)
  float contact_threshold_m = 0.005f;  // a contact region touches within this distance
  int min_contact_regions = 3;         // reject grasps touching fewer regions
  float two_hand_min_size_m = 0.145f;  // two-hand grasps when the 2nd largest rest extent >= this,
  float two_hand_min_length_m = 0.24f; // or an articulated object's largest one > this
  std::string cache_dir;               // "" = <assets_dir()>/cache
  int workers = 0;                     // get_all's threads over objects (0: one per hardware thread)
  bool use_cache = true;               // false: never read or write the disk cache
};

// The grasps of one object for both hands.
class GraspLibrary {
 public:
  // Optimises every kind that applies to `object` (power and precision for each hand; two_hand
  // for large objects; lid for articulated ones). No cache.
  static std::shared_ptr<const GraspLibrary> build(const objects::Object& object,
                                                   const hand::HandModel& left,
                                                   const hand::HandModel& right,
                                                   const GraspOptions& options = {});
  // build() through the disk cache <cache_dir>/<object>_grasps_v2.safetensors (rebuilt and
  // rewritten when missing, corrupt or made with other options/hands) and an in-process cache.
  static std::shared_ptr<const GraspLibrary> get(const objects::Object& object,
                                                 const hand::HandModel& left,
                                                 const hand::HandModel& right,
                                                 const GraspOptions& options = {});
  // get() for many objects, in parallel over objects (at::get_num_threads() workers, each
  // running LibTorch single-threaded); results in the order of `objects`.
  static std::vector<std::shared_ptr<const GraspLibrary>> get_all(
      const std::vector<std::shared_ptr<const objects::Object>>& objects,
      const hand::HandModel& left, const hand::HandModel& right, const GraspOptions& options = {});

  static std::string cache_path(const std::string& object, const GraspOptions& options);
  // Writes atomically; load() throws hoi::Error naming the file and the bad field, or returns
  // nullptr when the file was made for another object, options or hand models.
  void save(const std::string& path) const;
  static std::shared_ptr<const GraspLibrary> load(const std::string& path,
                                                  const objects::Object& object,
                                                  const hand::HandModel& left,
                                                  const hand::HandModel& right,
                                                  const GraspOptions& options);

  const std::string& object_name() const { return object_; }
  const std::vector<Grasp>& grasps(GraspKind kind) const;
  // One-hand grasps (power or precision) of one side.
  std::vector<const Grasp*> grasps(GraspKind kind, hand::Side side) const;
  size_t size() const;  // all kinds
  // What the cache is keyed on: options, object and hand models (FNV-1a, hex).
  static std::string digest(const objects::Object& object, const hand::HandModel& left,
                            const hand::HandModel& right, const GraspOptions& options);

 private:
  std::string object_;
  std::string digest_;
  std::vector<Grasp> grasps_[kNumGraspKinds];
};

// Whether `kind` is built for `object` under `options`.
bool grasp_kind_applies(const objects::Object& object, GraspKind kind, const GraspOptions& options);

}  // namespace hoi::synth
