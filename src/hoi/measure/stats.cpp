// Dataset statistics: two parallel passes over the sequences (measure every frame and take the
// motion samples, then the interpenetration volume of a few sampled hand-frames), then one
// aggregation per split.
#include "hoi/measure/stats.h"

#include <ATen/Parallel.h>
#include <torch/torch.h>
#include <nlohmann/json.hpp>

#include <algorithm>
#include <atomic>
#include <cctype>
#include <chrono>
#include <cmath>
#include <exception>
#include <mutex>
#include <set>

#include "hoi/core/error.h"
#include "hoi/core/parallel.h"

namespace hoi::measure {
namespace {

constexpr size_t kMaxExamples = 10;

// A hand-frame whose interpenetration volume is sampled.
struct Sample {
  size_t sequence;
  int64_t frame;
  int side;
  double volume_m3 = 0;
};

template <class T>
std::vector<T> to_vector(const torch::Tensor& t) {
  auto c = t.contiguous();
  return std::vector<T>(c.data_ptr<T>(), c.data_ptr<T>() + c.numel());
}

const char* side_name(int s) { return s == 0 ? "left" : "right"; }

// The statistics of the sequences `members` (indices into infos); near[i] counts sequence i's
// candidate hand-frames for the volume.
GroupStats aggregate(const std::vector<data::SequenceInfo>& infos, const std::vector<SequenceMeasures>& measures,
                     const std::vector<data::MotionSamples>& motion, const std::vector<int64_t>& near,
                     const std::vector<Sample>& samples, const std::vector<size_t>& members) {
  GroupStats g;
  std::vector<const data::MotionSamples*> group_motion;
  std::set<std::string> words;
  std::vector<float> depths;  // [hand-frames] mm
  double depth_sum = 0;
  std::vector<uint8_t> member(infos.size(), 0);
  for (size_t i : members) {
    member[i] = 1;
    group_motion.push_back(&motion[i]);
    const data::SequenceInfo& info = infos[i];
    const SequenceMeasures& m = measures[i];
    g.min_frames = g.sequences ? std::min(g.min_frames, info.n_frames) : info.n_frames;
    g.max_frames = g.sequences ? std::max(g.max_frames, info.n_frames) : info.n_frames;
    const int64_t nc = static_cast<int64_t>(info.captions.size());
    g.min_captions = g.sequences ? std::min(g.min_captions, nc) : nc;
    g.max_captions = g.sequences ? std::max(g.max_captions, nc) : nc;
    ++g.sequences;
    g.iv_candidates += near[i];
    g.frames += info.n_frames;
    ++g.length_histogram[std::min<int64_t>(info.n_frames / kLengthBinWidth, kLengthBins - 1)];
    for (const auto& a : info.actions) ++g.actions[a.name];
    ++g.objects[info.object];
    g.captions += nc;
    for (const auto& w : caption_words(info.captions)) words.insert(w);

    bool disagrees = false;
    for (int s = 0; s < 2; ++s) {
      const auto& pen = m.penetration_m[s];
      for (size_t t = 0; t < pen.size(); ++t) {
        const float mm = 1000.0f * pen[t];
        depths.push_back(mm);
        depth_sum += mm;
        if (mm > g.penetration_max_mm || g.penetration_max_at.id.empty()) {
          g.penetration_max_mm = mm;
          g.penetration_max_at = {info.id, static_cast<int64_t>(t), side_name(s)};
        }
      }
      int64_t n_contact = 0;
      for (uint8_t c : m.contact[s]) n_contact += c;
      g.contact_frames[s] += n_contact;
      const bool flag = s == 0 ? info.contact_left : info.contact_right;
      if ((n_contact > 0) != flag) {
        ++g.contact_flag_disagreements[s];
        disagrees = true;
      }
    }
    if (disagrees) {
      ++g.contact_flag_disagreeing_sequences;
      if (g.contact_flag_examples.size() < kMaxExamples) g.contact_flag_examples.push_back(info.id);
    }
    g.held_frames += m.held_frames;
    g.slip_frames += m.slip_frames;
    g.slip_sequences += m.slip_frames > 0;
    if (m.slip_frames > 0 && g.slip_examples.size() < kMaxExamples) g.slip_examples.push_back(info.id);
  }
  g.vocabulary = static_cast<int64_t>(words.size());
  g.motion = data::motion_stats(group_motion);
  if (!depths.empty()) {
    g.penetration_mean_mm = depth_sum / depths.size();
    // p99 by nearest rank: the smallest value at or above 99 % of the hand-frames.
    const size_t k = static_cast<size_t>(std::ceil(0.99 * depths.size())) - 1;
    std::nth_element(depths.begin(), depths.begin() + k, depths.end());
    g.penetration_p99_mm = depths[k];
  }
  double iv_sum = 0;
  for (const Sample& s : samples) {
    if (!member[s.sequence]) continue;
    const double cm3 = s.volume_m3 * 1e6;
    iv_sum += cm3;
    if (cm3 > g.iv_max_cm3 || g.iv_max_at.id.empty()) {
      g.iv_max_cm3 = cm3;
      g.iv_max_at = {infos[s.sequence].id, s.frame, side_name(s.side)};
    }
    ++g.iv_evaluated;
  }
  if (g.iv_evaluated) g.iv_mean_cm3 = iv_sum / g.iv_evaluated;
  return g;
}

nlohmann::json ref_json(const FrameRef& r) {
  if (r.id.empty()) return nullptr;
  return {{"id", r.id}, {"frame", r.frame}, {"hand", r.hand}};
}

}  // namespace

std::vector<HeldSpan> held_spans(const data::SequenceInfo& info) {
  std::vector<HeldSpan> out;
  if (!info.extra.contains("held")) return out;
  const auto fail = [&](const std::string& what) {
    throw Error("sequence '" + info.id + "': field 'held' " + what +
                "; write it as [{\"start\": s, \"end\": e, \"hands\": [\"left\", \"right\"]}, ...]");
  };
  const auto& held = info.extra.at("held");
  if (!held.is_array()) fail("must be an array of spans");
  for (size_t i = 0; i < held.size(); ++i) {
    const auto& h = held[i];
    const std::string at = "held[" + std::to_string(i) + "]";
    if (!h.is_object() || !h.contains("start") || !h["start"].is_number_integer() || !h.contains("end") ||
        !h["end"].is_number_integer())
      fail("entry " + at + " needs start and end (integers)");
    HeldSpan span{h["start"], h["end"], {}};
    if (span.start < 0 || span.end <= span.start || span.end > info.n_frames)
      fail("entry " + at + " spans frames [" + std::to_string(span.start) + ", " + std::to_string(span.end) +
           ") outside the sequence's " + std::to_string(info.n_frames) + " frames");
    if (h.contains("hands")) {
      if (!h["hands"].is_array()) fail("entry " + at + ".hands must be an array");
      for (const auto& side : h["hands"]) {
        if (!side.is_string() || (side != "left" && side != "right"))
          fail("entry " + at + ".hands entries must be 'left' or 'right'");
        span.hands.push_back(side);
      }
    }
    out.push_back(std::move(span));
  }
  return out;
}

std::vector<std::string> caption_words(const std::vector<std::string>& captions) {
  std::set<std::string> words;
  for (const auto& c : captions) {
    std::string w;
    auto flush = [&] {
      while (!w.empty() && w.back() == '\'') w.pop_back();
      size_t lead = w.find_first_not_of('\'');
      if (lead != std::string::npos) words.insert(w.substr(lead));
      w.clear();
    };
    for (char ch : c) {
      const auto u = static_cast<unsigned char>(ch);
      if (std::isalnum(u) || ch == '\'')
        w += static_cast<char>(std::tolower(u));
      else
        flush();
    }
    flush();
  }
  return {words.begin(), words.end()};
}

SequenceMeasures measure_sequence(const data::SequenceInfo& info, const data::HoiSequence& seq,
                                  const hand::HandModel& left, const hand::HandModel& right,
                                  const objects::Object& object, const StatsOptions& options) {
  if (seq.object != object.name())
    throw Error("measure_sequence: sequence '" + info.id + "' is of object '" + seq.object + "', not '" +
                object.name() + "'");
  torch::NoGradGuard no_grad;
  const auto spans = held_spans(info);
  const PosedSequence posed = pose_sequence(seq, left, right);
  const FrameMeasures fm = measure_frames(posed, object, options.contact);
  SequenceMeasures m;
  for (int s = 0; s < 2; ++s) {
    m.penetration_m[s] = to_vector<float>(fm.penetration_m[s].to(torch::kFloat32));
    m.distance_m[s] = to_vector<float>(fm.distance_m[s].to(torch::kFloat32));
    m.contact[s] = to_vector<uint8_t>(fm.contact[s].to(torch::kUInt8));
  }
  std::vector<uint8_t> held(static_cast<size_t>(seq.n_frames()), 0);
  for (const auto& span : spans)
    for (int64_t t = span.start; t < std::min(span.end, seq.n_frames()); ++t) held[t] = 1;
  for (size_t t = 0; t < held.size(); ++t) {
    if (!held[t]) continue;
    ++m.held_frames;
    m.slip_frames += m.distance_m[0][t] > options.slip_m && m.distance_m[1][t] > options.slip_m;
  }
  return m;
}

DatasetStats dataset_stats(const data::Dataset& dataset, const hand::HandModel& left, const hand::HandModel& right,
                           const objects::ObjectLibrary& library, const StatsOptions& options) {
  if (options.iv_frames < 0)
    throw Error("dataset_stats: iv_frames = " + std::to_string(options.iv_frames) + " must be >= 0");
  const auto start = std::chrono::steady_clock::now();
  const std::vector<data::SequenceInfo>& infos = dataset.sequences();
  DatasetStats out;
  out.dir = dataset.dir();
  out.options = options;
  out.workers = default_workers(options.workers);

  // Every object first (building the grids of scanned ones), so that workers only read them.
  std::map<std::string, std::shared_ptr<const objects::Object>> objects;
  for (const auto& info : infos) {
    if (objects.count(info.object)) continue;
    if (!library.contains(info.object))
      throw Error("sequence '" + info.id + "' is of object '" + info.object +
                  "', which the object library lacks: statistics measure library objects only");
    auto o = library.get(info.object);
    o->prepare_sdf();
    objects[info.object] = o;
  }

  std::mutex progress_mutex;
  auto report = [&](const char* pass, size_t done, size_t total) {
    if (!options.progress) return;
    std::lock_guard<std::mutex> lock(progress_mutex);
    options.progress(pass, done, total);
  };

  // Pass 1: every frame of every sequence, and its motion samples.
  std::vector<SequenceMeasures> measures(infos.size());
  std::vector<data::MotionSamples> motion(infos.size());
  std::atomic<size_t> done{0};
  parallel_for_each(infos.size(), out.workers, [&](size_t i) {
    const data::SequenceInfo& info = infos[i];
    const data::HoiSequence seq = dataset.load(info.id);
    motion[i] = data::motion_samples(info.id, seq);
    measures[i] = measure_sequence(info, seq, left, right, *objects.at(info.object), options);
    report("measure", ++done, infos.size());
  });

  // Pass 2: interpenetration volume of hand-frames spread evenly over the near ones.
  std::vector<Sample> candidates;
  std::vector<int64_t> near(infos.size(), 0);
  for (size_t i = 0; i < infos.size(); ++i)
    for (int64_t t = 0; t < infos[i].n_frames; ++t)
      for (int s = 0; s < 2; ++s)
        if (measures[i].distance_m[s][t] < options.near_m) {
          candidates.push_back({i, t, s});
          ++near[i];
        }
  std::vector<Sample> samples;
  const size_t k = std::min<size_t>(options.iv_frames, candidates.size());
  for (size_t j = 0; j < k; ++j) samples.push_back(candidates[(2 * j + 1) * candidates.size() / (2 * k)]);
  std::map<size_t, std::vector<size_t>> by_sequence;  // sequence -> indices into samples
  for (size_t j = 0; j < samples.size(); ++j) by_sequence[samples[j].sequence].push_back(j);
  std::vector<size_t> sampled;
  for (const auto& [i, _] : by_sequence) sampled.push_back(i);
  done = 0;
  parallel_for_each(sampled.size(), out.workers, [&](size_t n) {
    torch::NoGradGuard no_grad;
    const size_t i = sampled[n];
    const std::vector<size_t>& picks = by_sequence.at(i);
    data::HoiSequence seq = dataset.load(infos[i].id);
    std::vector<int64_t> frames;
    for (size_t j : picks) frames.push_back(samples[j].frame);
    data::HoiSequence sub = seq;
    sub.frames = seq.frames.index_select(0, torch::tensor(frames, torch::kInt64));  // [picks, 208]
    const PosedSequence posed = pose_sequence(sub, left, right);
    const hand::HandModel* models[2] = {&left, &right};
    for (size_t p = 0; p < picks.size(); ++p) {
      Sample& s = samples[picks[p]];
      s.volume_m3 = interpenetration_volume(posed, *models[s.side], static_cast<Side>(s.side), static_cast<int64_t>(p),
                                            *objects.at(infos[i].object), options.iv_pitch_m);
    }
    report("volume", ++done, sampled.size());
  });

  std::vector<size_t> all(infos.size());
  std::map<std::string, std::vector<size_t>> splits;
  for (size_t i = 0; i < infos.size(); ++i) {
    all[i] = i;
    splits[infos[i].split].push_back(i);
  }
  out.all = aggregate(infos, measures, motion, near, samples, all);
  for (const auto& [name, members] : splits)
    out.splits[name] = aggregate(infos, measures, motion, near, samples, members);
  out.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  return out;
}

nlohmann::json to_json(const GroupStats& g) {
  nlohmann::json hist = nlohmann::json::array();
  for (int b = 0; b < kLengthBins; ++b) {
    nlohmann::json to = b + 1 < kLengthBins ? nlohmann::json((b + 1) * kLengthBinWidth) : nlohmann::json(nullptr);
    hist.push_back({{"from", b * kLengthBinWidth}, {"to", to}, {"count", g.length_histogram[b]}});
  }
  const double n = std::max<int64_t>(1, g.sequences);
  return {
      {"sequences", g.sequences},
      {"frames", g.frames},
      {"length", {{"min", g.min_frames}, {"max", g.max_frames}, {"mean", g.frames / n}}},
      {"length_histogram", hist},
      {"actions", g.actions},
      {"objects", g.objects},
      {"captions",
       {{"total", g.captions},
        {"per_sequence", g.captions / n},
        {"min", g.min_captions},
        {"max", g.max_captions},
        {"vocabulary", g.vocabulary}}},
      {"penetration_mm",
       {{"mean", g.penetration_mean_mm},
        {"p99", g.penetration_p99_mm},
        {"max", g.penetration_max_mm},
        {"max_at", ref_json(g.penetration_max_at)}}},
      {"interpenetration_cm3",
       {{"candidates", g.iv_candidates},
        {"evaluated", g.iv_evaluated},
        {"mean", g.iv_mean_cm3},
        {"max", g.iv_max_cm3},
        {"max_at", ref_json(g.iv_max_at)}}},
      {"contact_ratio", {{"left", g.contact_ratio(Side::kLeft)}, {"right", g.contact_ratio(Side::kRight)}}},
      {"held",
       {{"frames", g.held_frames},
        {"slip_frames", g.slip_frames},
        {"slip_sequences", g.slip_sequences},
        {"slip_examples", g.slip_examples}}},
      {"contact_flags",
       {{"disagree_left", g.contact_flag_disagreements[0]},
        {"disagree_right", g.contact_flag_disagreements[1]},
        {"disagreeing_sequences", g.contact_flag_disagreeing_sequences},
        {"examples", g.contact_flag_examples}}},
      {"motion", to_json(g.motion)},
  };
}

nlohmann::json to_json(const DatasetStats& s) {
  nlohmann::json splits = nlohmann::json::object();
  for (const auto& [name, g] : s.splits) splits[name] = to_json(g);
  return {{"dir", s.dir},
          {"workers", s.workers},
          {"seconds", s.seconds},
          {"options",
           {{"iv_frames", s.options.iv_frames},
            {"near_mm", 1000.0 * s.options.near_m},
            {"slip_mm", 1000.0 * s.options.slip_m},
            {"iv_pitch_mm", 1000.0 * s.options.iv_pitch_m},
            {"contact_mm", 1000.0 * s.options.contact.contact_threshold_m},
            {"contact_vertices", s.options.contact.min_contact_vertices},
            {"object_moving_mps", data::kObjectMovingMps},
            {"articulation_min_rad", data::kArticulationMinRad}}},
          {"motion_reference", data::motion_reference_json()},
          {"all", to_json(s.all)},
          {"splits", splits}};
}

}  // namespace hoi::measure
