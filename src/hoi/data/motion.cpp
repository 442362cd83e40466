// Motion statistics: per-sequence samples from the raw frames, order statistics per group.
#include "hoi/data/motion.h"

#include <torch/torch.h>
#include <nlohmann/json.hpp>

#include <algorithm>
#include <cmath>

#include "hoi/core/error.h"

namespace hoi::data {
namespace {

// Centred-difference speed of the 3-vector at `column` in interior frame t.
double speed(const float* f, int64_t t, int column, double fps) {
  const float* a = f + (t - 1) * layout::kFrameDim + column;
  const float* b = f + (t + 1) * layout::kFrameDim + column;
  const double dx = double(b[0]) - double(a[0]), dy = double(b[1]) - double(a[1]), dz = double(b[2]) - double(a[2]);
  return std::sqrt(dx * dx + dy * dy + dz * dz) * fps / 2.0;
}

}  // namespace

double quantile(std::vector<double> v, double q) {
  check(q >= 0 && q <= 1, "quantile: q = " + std::to_string(q) + " must be in [0, 1]");
  if (v.empty()) return 0;
  std::sort(v.begin(), v.end());
  const double h = (v.size() - 1) * q;
  const size_t i = static_cast<size_t>(std::floor(h));
  if (i + 1 >= v.size()) return v.back();
  return v[i] + (h - i) * (v[i + 1] - v[i]);
}

MotionSamples motion_samples(const std::string& id, const float* f, int64_t T, double fps) {
  check(std::isfinite(fps) && fps > 0,
        "sequence '" + id + "': fps = " + std::to_string(fps) + " must be positive for motion statistics");
  check(T >= 0, "sequence '" + id + "': negative frame count");
  for (int64_t t = 0; t < T; ++t)
    for (int c = 0; c < layout::kFrameDim; ++c)
      check(std::isfinite(f[t * layout::kFrameDim + c]),
            "sequence '" + id + "': frame " + std::to_string(t) + " column " + std::to_string(c) +
                " is NaN or infinite; motion statistics need finite frames (re-export the sequence)");
  MotionSamples m;
  m.id = id;
  m.fps = fps;
  m.n_frames = T;
  if (T > 0) {
    double lo = f[motion_columns::kArticulation], hi = lo;
    for (int64_t t = 1; t < T; ++t) {
      const double a = f[t * layout::kFrameDim + motion_columns::kArticulation];
      lo = std::min(lo, a);
      hi = std::max(hi, a);
    }
    m.articulation_range_rad = hi - lo;
  }
  if (!m.has_speeds()) return m;
  const int wrist[2] = {motion_columns::kLeftWrist, motion_columns::kRightWrist};
  for (int s = 0; s < 2; ++s)
    for (int64_t t = 1; t + 1 < T; ++t) {
      const double v = speed(f, t, wrist[s], fps);
      m.hand_peak_mps[s] = std::max(m.hand_peak_mps[s], v);
      if (t % 2 == 1) m.hand_speeds_mps.push_back(v);
    }
  int64_t run = 0;
  for (int64_t t = 1; t + 1 < T; ++t) {
    const double v = speed(f, t, motion_columns::kObjectTranslation, fps);
    m.object_peak_mps = std::max(m.object_peak_mps, v);
    if (v > kObjectMovingMps) {
      if (m.object_first_moving < 0) m.object_first_moving = t;
      m.object_last_moving = t;
      ++run;
    } else if (run > 0) {
      m.object_bouts.push_back(run);
      run = 0;
    }
  }
  if (run > 0) m.object_bouts.push_back(run);
  return m;
}

MotionSamples motion_samples(const std::string& id, const HoiSequence& seq) {
  check(seq.frames.defined() && seq.frames.dim() == 2 && seq.frames.size(1) == layout::kFrameDim,
        "sequence '" + id + "': frames must be [T, " + std::to_string(layout::kFrameDim) + "] for motion statistics");
  const torch::Tensor f = seq.frames.to(torch::kCPU, torch::kFloat32).contiguous();
  return motion_samples(id, f.data_ptr<float>(), f.size(0), seq.fps);
}

MotionStats motion_stats(const std::vector<MotionSamples>& sequences) {
  std::vector<const MotionSamples*> p;
  for (const auto& s : sequences) p.push_back(&s);
  return motion_stats(p);
}

MotionStats motion_stats(const std::vector<const MotionSamples*>& sequences) {
  MotionStats out;
  std::vector<double> speeds, peaks, object_peaks, ranges, bouts, spans, lengths;
  int64_t over20 = 0, over30 = 0;
  for (const MotionSamples* m : sequences) {
    ++out.sequences;
    const double seconds = m->seconds();
    lengths.push_back(seconds);
    over20 += seconds > 20.0;
    over30 += seconds > 30.0;
    if (m->articulation_range_rad > kArticulationMinRad) ranges.push_back(m->articulation_range_rad);
    if (!m->has_speeds()) continue;
    ++out.speed_sequences;
    speeds.insert(speeds.end(), m->hand_speeds_mps.begin(), m->hand_speeds_mps.end());
    peaks.push_back(m->hand_peak_mps[0]);
    peaks.push_back(m->hand_peak_mps[1]);
    object_peaks.push_back(m->object_peak_mps);
    for (int64_t b : m->object_bouts) bouts.push_back(b / m->fps);
    if (m->object_first_moving >= 0) spans.push_back((m->object_last_moving - m->object_first_moving + 1) / m->fps);
  }
  out.hand_speed_samples = static_cast<int64_t>(speeds.size());
  out.hand_speed_median_mps = quantile(speeds, 0.5);
  out.hand_speed_p90_mps = quantile(speeds, 0.9);
  out.hand_peak_pairs = static_cast<int64_t>(peaks.size());
  out.hand_peak_speed_median_mps = quantile(peaks, 0.5);
  out.object_peak_speed_median_mps = quantile(object_peaks, 0.5);
  out.articulation_sequences = static_cast<int64_t>(ranges.size());
  out.articulation_range_median_rad = quantile(ranges, 0.5);
  out.object_bouts = static_cast<int64_t>(bouts.size());
  out.object_bout_median_s = quantile(bouts, 0.5);
  out.object_active_sequences = static_cast<int64_t>(spans.size());
  out.object_active_span_median_s = quantile(spans, 0.5);
  out.length_median_s = quantile(lengths, 0.5);
  out.length_p90_s = quantile(lengths, 0.9);
  out.length_max_s = quantile(lengths, 1.0);
  if (out.sequences) {
    out.share_over_20s = double(over20) / out.sequences;
    out.share_over_30s = double(over30) / out.sequences;
  }
  return out;
}

const std::vector<MotionReference>& motion_references() {
  static const std::vector<MotionReference> refs = {
      {"hand_speed_median_mps", "hand speed median (m/s)", 0.08, 0.25, ""},
      {"hand_speed_p90_mps", "hand speed p90 (m/s)", 0.45, 1.2, ""},
      {"hand_peak_speed_median_mps", "peak hand speed, median (m/s)", 1.1, 1.8, "per sequence and hand"},
      {"object_peak_speed_median_mps", "object peak speed, median (m/s)", 0.5, 1.3, "per sequence"},
      {"articulation_range_median_rad", "articulation range, median (rad)", 1.3, 2.3, "articulated sequences"},
      {"object_bout_median_s", "object motion bout, median (s)", 0.5, 1.5, ""},
      {"object_active_span_median_s", "object active span, median (s)", 3.0, 10.0, "long sequences"},
      {"length_median_s", "length median (s)", 10.0, 25.0, "long sequences"},
  };
  return refs;
}

nlohmann::json to_json(const MotionStats& m) {
  return {{"sequences", m.sequences},
          {"speed_sequences", m.speed_sequences},
          {"hand_speed_samples", m.hand_speed_samples},
          {"hand_speed_median_mps", m.hand_speed_median_mps},
          {"hand_speed_p90_mps", m.hand_speed_p90_mps},
          {"hand_peak_pairs", m.hand_peak_pairs},
          {"hand_peak_speed_median_mps", m.hand_peak_speed_median_mps},
          {"object_peak_speed_median_mps", m.object_peak_speed_median_mps},
          {"articulation_sequences", m.articulation_sequences},
          {"articulation_range_median_rad", m.articulation_range_median_rad},
          {"object_bouts", m.object_bouts},
          {"object_bout_median_s", m.object_bout_median_s},
          {"object_active_sequences", m.object_active_sequences},
          {"object_active_span_median_s", m.object_active_span_median_s},
          {"length_median_s", m.length_median_s},
          {"length_p90_s", m.length_p90_s},
          {"length_max_s", m.length_max_s},
          {"share_over_20s", m.share_over_20s},
          {"share_over_30s", m.share_over_30s}};
}

nlohmann::json motion_reference_json() {
  nlohmann::json j = nlohmann::json::object();
  for (const auto& r : motion_references())
    j[r.key] = {{"label", r.label}, {"lo", r.lo}, {"hi", r.hi}, {"note", r.note}};
  return j;
}

}  // namespace hoi::data
