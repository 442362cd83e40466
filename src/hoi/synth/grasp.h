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
#include "hoi/synth/grasp_types.h"

namespace hoi::synth {

// The grasps of one object for both hands.
class GraspLibrary {
 public:
  // Optimises every kind that applies to `object` (power and precision for each hand; two_hand
  // for large objects; lid for articulated ones). No cache.
  static std::shared_ptr<const GraspLibrary> build(const objects::Object& object, const hand::HandModel& left,
                                                   const hand::HandModel& right, const GraspOptions& options = {});
  // build() through the disk cache <cache_dir>/<object>_grasps_v2.safetensors (rebuilt and
  // rewritten when missing, corrupt or made with other options/hands) and an in-process cache.
  static std::shared_ptr<const GraspLibrary> get(const objects::Object& object, const hand::HandModel& left,
                                                 const hand::HandModel& right, const GraspOptions& options = {});
  // get() for many objects, in parallel over objects (at::get_num_threads() workers, each
  // running LibTorch single-threaded); results in the order of `objects`.
  static std::vector<std::shared_ptr<const GraspLibrary>> get_all(
      const std::vector<std::shared_ptr<const objects::Object>>& objects, const hand::HandModel& left,
      const hand::HandModel& right, const GraspOptions& options = {});

  static std::string cache_path(const std::string& object, const GraspOptions& options);
  // Writes atomically; load() throws hoi::Error naming the file and the bad field, or returns
  // nullptr when the file was made for another object, options or hand models.
  void save(const std::string& path) const;
  static std::shared_ptr<const GraspLibrary> load(const std::string& path, const objects::Object& object,
                                                  const hand::HandModel& left, const hand::HandModel& right,
                                                  const GraspOptions& options);

  const std::string& object_name() const { return object_; }
  const std::vector<Grasp>& grasps(GraspKind kind) const;
  // One-hand grasps (power or precision) of one side.
  std::vector<const Grasp*> grasps(GraspKind kind, hand::Side side) const;
  size_t size() const;  // all kinds
  // What the cache is keyed on: options, object and hand models (FNV-1a, hex).
  static std::string digest(const objects::Object& object, const hand::HandModel& left, const hand::HandModel& right,
                            const GraspOptions& options);

 private:
  std::string object_;
  std::string digest_;
  std::vector<Grasp> grasps_[kNumGraspKinds];
};

// Whether `kind` is built for `object` under `options`.
bool grasp_kind_applies(const objects::Object& object, GraspKind kind, const GraspOptions& options);

}  // namespace hoi::synth
