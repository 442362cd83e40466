// The sequence builder of the data engine: a planned script and an object's grasp library in, an
// HOI sequence out, with its manifest line (captions, per-action spans and hands, contact and the
// spans where the object is held) measured from the geometry it made.
#pragma once
#include <torch/types.h>

#include <memory>
#include <string>
#include <vector>

#include "hoi/data/dataset.h"
#include "hoi/data/hoi_sequence.h"
#include "hoi/hand/hand_model.h"
#include "hoi/measure/contact.h"
#include "hoi/objects/object.h"
#include "hoi/synth/grasp.h"
#include "hoi/synth/plan.h"

namespace hoi::synth {

struct BuildOptions {
  double fps = 20.0;
  int min_frames = 24;       // shorter scripts end with the last pose (and idle hands moving) until then
  int max_frames = 196;      // longer ones keep the actions that fit, at natural speed (the HOIGPT limits)
  int n_captions = 3;        // paraphrases per sequence
  double pause_min_s = 0.1;  // pause between two actions: the held object hovers, idle hands rest
  double pause_max_s = 0.5;
  int max_repeats = 1;  // a manipulation (move, rotate, shake, tilt, use) is played 1..this many times
  measure::ContactOptions contact;
};

// Frames [start, end) in which the object is held by `hands` (manifest "held", docs/formats.md).
struct HeldSpan {
  int64_t start = 0;
  int64_t end = 0;
  std::vector<hand::Side> hands;
};

struct BuiltSequence {
  Script played;  // the script as played: the plan's, or its longest prefix that fits
  data::HoiSequence sequence;
  data::SequenceInfo info;  // captions, actions (hands measured), contact flags, extra.held
  std::vector<HeldSpan> held;
  measure::FrameMeasures measures;  // per-frame penetration, distance and contact of both hands
  std::vector<uint8_t> idle[2];     // [T] per side: 1 where the hand rests (no action, not holding, not waiting)
};

// Everything about one object that every sequence of it shares: its grasps in plain numbers, the
// hands' rest poses, sizes. Built once per object; build() is const and thread-safe (run LibTorch
// single-threaded in each worker for byte-identical output).
class SequenceBuilder {
 public:
  SequenceBuilder(std::shared_ptr<const objects::Object> object, std::shared_ptr<const GraspLibrary> grasps,
                  const hand::HandModel& left, const hand::HandModel& right);
  ~SequenceBuilder();

  // The object's script traits, limited to what its grasps allow: two-handed only with two_hand
  // grasps, articulated (open/close) only with lid grasps.
  const ObjectTraits& traits() const;

  // Makes the sequence of `plan` (whose object must be this builder's). A script longer than
  // max_frames at natural speed is cut after its last action that fits (`played`); only a first
  // action that alone does not fit is played faster. Throws hoi::Error naming the sequence when
  // the script cannot be played (e.g. the object has no grasp for a hand).
  BuiltSequence build(const PlannedSequence& plan, const BuildOptions& options = {}) const;

  struct Data;  // defined in builder_run.h

 private:
  std::unique_ptr<Data> d_;
};

}  // namespace hoi::synth
