// Statistics of a dataset folder, for the whole dataset and per split: lengths, actions, objects,
// caption vocabulary, and what is measured on the posed sequences (penetration depth,
// interpenetration volume, contact ratio, held-object slip, contact flags that disagree with
// the geometry) and the motion statistics of motion.h (speeds, bouts, articulation, lengths in
// seconds). `hoigpt data stats` prints them; docs/formats.md lists the JSON keys.
#pragma once
#include <nlohmann/json_fwd.hpp>

#include <array>
#include <cstdint>
#include <functional>
#include <map>
#include <string>
#include <vector>

#include "hoi/data/dataset.h"
#include "hoi/data/motion.h"
#include "hoi/hand/hand_model.h"
#include "hoi/measure/contact.h"
#include "hoi/objects/library.h"

namespace hoi::measure {

// A manifest line's optional "held" entry: the object is held by `hands` in frames [start, end).
struct HeldSpan {
  int64_t start = 0;
  int64_t end = 0;
  std::vector<std::string> hands;  // subset of {"left", "right"}
};

// The "held" spans of a manifest line (its `extra`); none when the field is absent. Throws
// hoi::Error naming the sequence and the span when one is malformed or outside the sequence.
std::vector<HeldSpan> held_spans(const data::SequenceInfo& info);

// Distinct lower-cased words (runs of letters, digits and inner apostrophes) of the captions.
std::vector<std::string> caption_words(const std::vector<std::string>& captions);

struct StatsOptions {
  int iv_frames = 200;        // hand-frames whose interpenetration volume is evaluated, in all
  float near_m = 0.005f;      // ... chosen among those whose hand is this close to the object
  float slip_m = 0.005f;      // a held frame slips when the object is farther than this from both hands
  float iv_pitch_m = 0.005f;  // voxel pitch of the interpenetration volume
  ContactOptions contact;     // what counts as contact
  int workers = 0;            // sequences measured at once, one thread each; 0 = every core
  // Called after each sequence (pass 1, "measure") and each volume-sampled sequence (pass 2,
  // "volume"), one call at a time, from any worker thread.
  std::function<void(const std::string& pass, size_t done, size_t total)> progress;
};

// What is measured on one sequence, both hands posed against its object.
struct SequenceMeasures {
  std::array<std::vector<float>, 2> penetration_m;  // [T] per side: deepest vertex inside (0 when none)
  std::array<std::vector<float>, 2> distance_m;     // [T] signed distance of the closest vertex
  std::array<std::vector<uint8_t>, 2> contact;      // [T] 1 where the hand touches the object
  int64_t held_frames = 0;                          // frames inside a "held" span
  int64_t slip_frames = 0;                          // ... where both hands are farther than slip_m
};

SequenceMeasures measure_sequence(const data::SequenceInfo& info, const data::HoiSequence& seq,
                                  const hand::HandModel& left, const hand::HandModel& right,
                                  const objects::Object& object, const StatsOptions& options = {});

// Where an extreme value was seen.
struct FrameRef {
  std::string id;  // sequence id; empty when nothing was seen
  int64_t frame = -1;
  std::string hand;  // "left" | "right"
};

// Length histogram bins: [0, 24), [24, 48), ..., [168, 192), [192, inf) frames.
constexpr int kLengthBinWidth = 24;
constexpr int kLengthBins = 9;

struct GroupStats {
  int64_t sequences = 0;
  int64_t frames = 0;
  int64_t min_frames = 0, max_frames = 0;
  std::array<int64_t, kLengthBins> length_histogram{};
  std::map<std::string, int64_t> actions;  // action spans per name
  std::map<std::string, int64_t> objects;  // sequences per object
  int64_t vocabulary = 0;                  // distinct lower-cased caption words
  int64_t captions = 0;
  int64_t min_captions = 0, max_captions = 0;

  // Penetration depth over every hand-frame (both hands, every frame), millimetres.
  double penetration_mean_mm = 0, penetration_p99_mm = 0, penetration_max_mm = 0;
  FrameRef penetration_max_at;

  // Interpenetration volume on the sampled hand-frames, cm³.
  int64_t iv_candidates = 0;  // hand-frames with the hand within near_m
  int64_t iv_evaluated = 0;
  double iv_mean_cm3 = 0, iv_max_cm3 = 0;
  FrameRef iv_max_at;

  std::array<int64_t, 2> contact_frames{};  // per side (index = static_cast<int>(Side))
  int64_t held_frames = 0;
  int64_t slip_frames = 0;
  int64_t slip_sequences = 0;

  // Sequences whose manifest contact flag differs from measured contact anywhere in the clip.
  std::array<int64_t, 2> contact_flag_disagreements{};
  int64_t contact_flag_disagreeing_sequences = 0;
  std::vector<std::string> contact_flag_examples;  // the first few such ids
  std::vector<std::string> slip_examples;          // the first few sequences with slip frames

  data::MotionStats motion;  // wrist and object speeds, object bouts, articulation range, lengths (motion.h)

  double contact_ratio(Side s) const { return frames ? double(contact_frames[static_cast<int>(s)]) / frames : 0.0; }
};

struct DatasetStats {
  std::string dir;
  GroupStats all;
  std::map<std::string, GroupStats> splits;  // only the splits that hold sequences
  StatsOptions options;
  int workers = 1;
  double seconds = 0;
};

// Measures every sequence of `dataset` (in parallel over sequences, `options.workers` threads,
// LibTorch single-threaded inside each) and takes its motion samples, samples the interpenetration volume on
// `options.iv_frames` hand-frames spread evenly over the candidates in manifest order, and aggregates. Objects come
// from `library`; a sequence of an object the library lacks throws hoi::Error naming it.
DatasetStats dataset_stats(const data::Dataset& dataset, const hand::HandModel& left, const hand::HandModel& right,
                           const objects::ObjectLibrary& library, const StatsOptions& options = {});

nlohmann::json to_json(const GroupStats& stats);
// Also holds "motion_reference" (data::motion_reference_json()) once, at top level.
nlohmann::json to_json(const DatasetStats& stats);

}  // namespace hoi::measure
