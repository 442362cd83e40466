// Motion statistics of HOI sequences, to compare a data set with captured data (ARCTIC, GRAB):
// wrist and object speeds, peak speeds, object motion bouts and active span, articulation range,
// sequence lengths in seconds. Plain functions on the [T, 208] frames: one sequence's samples
// (MotionSamples), then the order statistics over a group of sequences (MotionStats).
// `hoigpt data stats` reports them per split; scripts/analysis/motion_stats.py recomputes them
// with numpy from the files; docs/formats.md lists the JSON keys.
//
// Definitions (fps = the sequence's frame rate):
//   speed v[t] = |p[t+1] - p[t-1]| * fps / 2 for the interior frames t = 1 .. T-2 (the centred
//     difference, the mean of the two adjacent frame-to-frame velocities); none when T < 3.
//   p = the wrist translation (columns 96-98 left, 195-197 right) or the object translation
//     (205-207); the articulation angle is column 198.
//   quantiles: linear interpolation between order statistics (numpy's default percentile):
//     sorted x[0..n-1], h = (n - 1) q, x[floor h] + (h - floor h) (x[floor h + 1] - x[floor h]).
#pragma once
#include <nlohmann/json_fwd.hpp>

#include <array>
#include <cstdint>
#include <string>
#include <vector>

#include "hoi/data/hoi_sequence.h"

namespace hoi::data {

namespace motion_columns {
constexpr int kLeftWrist = layout::kLeft + layout::kHandTrans;    // 96..98
constexpr int kRightWrist = layout::kRight + layout::kHandTrans;  // 195..197
constexpr int kArticulation = layout::kObject;                    // 198
constexpr int kObjectTranslation = layout::kObject + 7;           // 205..207
}  // namespace motion_columns

constexpr double kObjectMovingMps = 0.05;     // the object moves in a frame when faster than this
constexpr double kArticulationMinRad = 1e-3;  // a sequence articulates when its angle range exceeds this

// One sequence's motion samples.
struct MotionSamples {
  std::string id;                         // sequence id (errors name it)
  double fps = 20.0;                      // frames per second
  int64_t n_frames = 0;                   // T
  std::vector<double> hand_speeds_mps;    // both wrists at t = 1, 3, 5, ... <= T-2 (left ones, then right)
  std::array<double, 2> hand_peak_mps{};  // max wrist speed over every interior frame, per side
  double object_peak_mps = 0;             // max object speed over every interior frame
  double articulation_range_rad = 0;      // max - min of column 198 over all frames
  std::vector<int64_t> object_bouts;      // lengths (frames) of maximal runs with object speed > kObjectMovingMps
  int64_t object_first_moving = -1;       // first frame with object speed > kObjectMovingMps; -1 when none
  int64_t object_last_moving = -1;        // ... last such frame
  bool has_speeds() const { return n_frames >= 3; }  // interior frames exist
  double seconds() const { return n_frames / fps; }
};

// The samples of `frames` ([T, 208] row-major floats). Throws hoi::Error naming `id` when fps is
// not positive or a value is NaN/Inf (the frame and column).
MotionSamples motion_samples(const std::string& id, const float* frames, int64_t n_frames, double fps);
// The same on a sequence's tensor (read once, as float32).
MotionSamples motion_samples(const std::string& id, const HoiSequence& seq);

// The motion statistics of a group of sequences; 0 where a statistic has no samples (see the counts).
struct MotionStats {
  int64_t sequences = 0;                     // sequences in the group
  int64_t speed_sequences = 0;               // ... with T >= 3 (speeds defined)
  int64_t hand_speed_samples = 0;            // pooled wrist speeds (every other interior frame, both hands)
  double hand_speed_median_mps = 0;          // their median
  double hand_speed_p90_mps = 0;             // ... and 90th percentile
  int64_t hand_peak_pairs = 0;               // (sequence, hand) pairs with speeds
  double hand_peak_speed_median_mps = 0;     // median over the pairs of the peak wrist speed
  double object_peak_speed_median_mps = 0;   // median over sequences of the peak object speed
  int64_t articulation_sequences = 0;        // sequences whose angle range > kArticulationMinRad
  double articulation_range_median_rad = 0;  // median range over those
  int64_t object_bouts = 0;                  // object motion bouts, all sequences
  double object_bout_median_s = 0;           // median bout duration (run length / fps)
  int64_t object_active_sequences = 0;       // sequences in which the object moves
  double object_active_span_median_s = 0;    // median of (last - first moving frame + 1) / fps over those
  double length_median_s = 0;                // sequence length T / fps: median
  double length_p90_s = 0;                   // ... 90th percentile
  double length_max_s = 0;                   // ... max
  double share_over_20s = 0;                 // fraction of sequences longer than 20 s
  double share_over_30s = 0;                 // ... longer than 30 s
};

MotionStats motion_stats(const std::vector<const MotionSamples*>& sequences);
MotionStats motion_stats(const std::vector<MotionSamples>& sequences);

// A statistic's range in captured data (ARCTIC/GRAB), the reference `data stats` prints.
struct MotionReference {
  const char* key;    // the MotionStats JSON key
  const char* label;  // text output label
  double lo, hi;      // captured range
  const char* note;   // when the range applies ("" = always)
};
const std::vector<MotionReference>& motion_references();

// The q-quantile (0 <= q <= 1) by linear interpolation between order statistics (numpy's
// default); 0 for no values.
double quantile(std::vector<double> values, double q);

nlohmann::json to_json(const MotionStats& stats);
// {key: {label, lo, hi, note}} of motion_references().
nlohmann::json motion_reference_json();

}  // namespace hoi::data
