#include "hoi/tokenizer/evaluate.h"

#include <torch/torch.h>

#include <algorithm>
#include <chrono>
#include <map>
#include <mutex>

#include "hoi/core/error.h"
#include "hoi/core/parallel.h"
#include "hoi/core/progress.h"
#include "hoi/hand/hand_model.h"
#include "hoi/measure/contact.h"
#include "hoi/objects/library.h"
#include "hoi/tokenizer/tokenizer.h"

namespace hoi::tokenizer {

namespace {
constexpr const char* kStateNames[3] = {"held", "free_still", "free_moving"};
constexpr double kStillMPerFrame = 0.001;  // a wrist moving less than 1 mm per frame is still

// Per frame, whether the hand on `side` holds the object, from the manifest's "held" spans
// (written by the data engine; a dataset without them counts every frame as free).
std::vector<bool> held_frames(const data::SequenceInfo& info, const std::string& side, int64_t T) {
  std::vector<bool> held(static_cast<size_t>(T), false);
  if (!info.extra.contains("held") || !info.extra["held"].is_array()) return held;
  for (const auto& span : info.extra["held"]) {
    if (!span.is_object() || !span.contains("hands") || !span["hands"].is_array()) continue;
    bool mine = false;
    for (const auto& h : span["hands"]) mine = mine || (h.is_string() && h.get<std::string>() == side);
    if (!mine) continue;
    const int64_t a = std::max<int64_t>(0, span.value("start", int64_t{0}));
    const int64_t b = std::min<int64_t>(T, span.value("end", int64_t{0}));
    for (int64_t t = a; t < b; ++t) held[static_cast<size_t>(t)] = true;
  }
  return held;
}

// Per frame, the action under way for the hand on `side`: the last manifest span covering the
// frame that names that hand or no hand at all (an approach of either); "none" elsewhere.
std::vector<std::string> action_frames(const data::SequenceInfo& info, const std::string& side, int64_t T) {
  std::vector<std::string> name(static_cast<size_t>(T), "none");
  for (const auto& a : info.actions) {
    const bool mine = a.hands.empty() || std::find(a.hands.begin(), a.hands.end(), side) != a.hands.end();
    if (!mine) continue;
    for (int64_t t = std::max<int64_t>(0, a.start); t < std::min(T, a.end); ++t) name[static_cast<size_t>(t)] = a.name;
  }
  return name;
}

// Wrist translation error (mm) summed, and hand-frames counted, per named part of a split.
using ErrorSplit = std::map<std::string, std::pair<double, int64_t>>;

struct SeqResult {
  double kp_err = 0, kp_rel_err = 0, trans_err = 0, obj_t = 0, obj_r = 0, art = 0;  // sums
  int64_t frames = 0;
  bool articulated = false;
  double pen_sum[2] = {0, 0}, pen_max[2] = {0, 0};  // [recon, truth], mm
  int64_t contact_agree = 0;
  // Wrist translation error (mm) summed and hand-frames counted by state (held, free and still,
  // free and moving) and by the manifest action under way for that hand ("none" between actions).
  ErrorSplit by_state, by_action;
  std::vector<std::pair<int64_t, int>> near;  // (frame, side) hand-frames near the object
  torch::Tensor codes;
  data::HoiSequence recon;
};

// One split summed over the sequences: its parts' shares of the hand-frames and errors, with the
// names in `always` listed even when no hand-frame falls in them.
std::map<std::string, ErrorShare> error_split(const std::vector<SeqResult>& res, ErrorSplit SeqResult::*split,
                                              double hand_frames, const std::vector<std::string>& always) {
  ErrorSplit total;
  for (const auto& name : always) total[name];
  for (const auto& r : res)
    for (const auto& [name, v] : r.*split) {
      total[name].first += v.first;
      total[name].second += v.second;
    }
  std::map<std::string, ErrorShare> out;
  for (const auto& [name, v] : total) {
    auto& e = out[name];
    e.share = static_cast<double>(v.second) / hand_frames;
    if (v.second > 0) e.mm = v.first / static_cast<double>(v.second);
  }
  return out;
}
}  // namespace

ReconScores evaluate_reconstruction(const Tokenizer& tok, const data::Dataset& dataset, const ReconEvalOptions& o,
                                    std::vector<data::HoiSequence>* reconstructions) {
  const auto t0 = std::chrono::steady_clock::now();
  auto infos = dataset.split(o.split);
  if (infos.empty()) throw Error("tokenizer eval: '" + dataset.dir() + "' has no sequences in split '" + o.split + "'");
  if (o.max_sequences > 0 && static_cast<int>(infos.size()) > o.max_sequences) infos.resize(o.max_sequences);
  objects::ObjectLibrary library(objects::dataset_library_options(dataset.dir()));
  auto left = hand::load_chosen_hand(hand::Side::kLeft);
  auto right = hand::load_chosen_hand(hand::Side::kRight);
  std::vector<SeqResult> res(infos.size());
  Progress progress("tokenizer eval", static_cast<int64_t>(infos.size()), "sequences");
  parallel_for_each(infos.size(), default_workers(o.workers), [&](size_t i) {
    torch::NoGradGuard ng;
    auto gt = dataset.load(infos[i].id);
    auto& r = res[i];
    r.codes = tok.encode(gt);
    r.recon = tok.decode(r.codes, gt.object, gt.n_frames(), gt.origin, gt.fps);
    auto obj = library.get(gt.object);
    auto pg = measure::pose_sequence(gt, *left, *right);
    auto pr = measure::pose_sequence(r.recon, *left, *right);
    r.frames = gt.n_frames();
    for (int s = 0; s < 2; ++s) {
      const auto side = static_cast<hand::Side>(s);
      r.kp_err += (pr.keypoints[s] - pg.keypoints[s]).norm(2, 2).mean(1).sum().item<double>() * 1000.0 / 2.0;
      auto rel = [](const torch::Tensor& k) { return k - k.narrow(1, 0, 1); };  // keypoint 0 is the wrist
      r.kp_rel_err +=
          (rel(pr.keypoints[s]) - rel(pg.keypoints[s])).norm(2, 2).mean(1).sum().item<double>() * 1000.0 / 2.0;
      auto err =
          (r.recon.hand_translation(side) - gt.hand_translation(side)).norm(2, 1).to(torch::kFloat32).contiguous();
      r.trans_err += err.sum().item<double>() * 1000.0 / 2.0;
      auto speed = torch::zeros({r.frames});
      if (r.frames > 1)
        speed.narrow(0, 1, r.frames - 1).copy_(gt.hand_translation(side).diff(1, 0).norm(2, 1).to(torch::kFloat32));
      const auto held = held_frames(infos[i], hand::side_name(side), r.frames);
      const auto action = action_frames(infos[i], hand::side_name(side), r.frames);
      auto e = err.accessor<float, 1>();
      auto v = speed.accessor<float, 1>();
      for (int64_t t = 0; t < r.frames; ++t) {
        const int k = held[static_cast<size_t>(t)] ? 0 : (v[t] < kStillMPerFrame ? 1 : 2);
        for (auto* at : {&r.by_state[kStateNames[k]], &r.by_action[action[static_cast<size_t>(t)]]}) {
          at->first += e[t] * 1000.0;
          at->second += 1;
        }
      }
    }
    r.obj_t = (pr.translation - pg.translation).norm(2, 1).sum().item<double>() * 1000.0;
    auto rel = torch::matmul(pr.rotation.transpose(1, 2), pg.rotation);
    auto cosang = ((rel.diagonal(0, 1, 2).sum(1) - 1) / 2).clamp(-1, 1);
    r.obj_r = torch::acos(cosang).sum().item<double>() * 180.0 / M_PI;
    r.articulated = obj->articulated();
    if (r.articulated) r.art = (pr.angle - pg.angle).abs().sum().item<double>() * 180.0 / M_PI;
    auto mr = measure::measure_frames(pr, *obj);
    auto mg = measure::measure_frames(pg, *obj);
    for (int s = 0; s < 2; ++s) {
      r.pen_sum[0] += mr.penetration_m[s].sum().item<double>() * 1000.0;
      r.pen_sum[1] += mg.penetration_m[s].sum().item<double>() * 1000.0;
      r.pen_max[0] = std::max(r.pen_max[0], mr.penetration_m[s].max().item<double>() * 1000.0);
      r.pen_max[1] = std::max(r.pen_max[1], mg.penetration_m[s].max().item<double>() * 1000.0);
      r.contact_agree += (mr.contact[s] == mg.contact[s]).sum().item<int64_t>();
      auto near = ((mr.distance_m[s] < 0.005) | (mg.distance_m[s] < 0.005)).contiguous();
      auto a = near.accessor<bool, 1>();
      for (int64_t t = 0; t < near.size(0); ++t)
        if (a[t]) r.near.emplace_back(t, s);
    }
    progress.advance(1);
  });
  progress.finish();

  // Interpenetration volume on the same hand-frames for reconstruction and truth. The sampled
  // sequences are loaded and skinned again rather than kept from the first pass: posed meshes
  // of a whole split would take gigabytes, and only a few hundred hand-frames are needed.
  struct Sample {
    size_t seq;
    int64_t frame;
    int side;
  };
  std::vector<Sample> cand;
  for (size_t i = 0; i < res.size(); ++i)
    for (const auto& [t, s] : res[i].near) cand.push_back({i, t, s});
  std::vector<Sample> samples;
  const size_t k = std::min<size_t>(static_cast<size_t>(std::max(0, o.iv_frames)), cand.size());
  for (size_t j = 0; j < k; ++j) samples.push_back(cand[(2 * j + 1) * cand.size() / (2 * k)]);
  std::vector<double> iv_r(samples.size()), iv_g(samples.size());
  std::map<size_t, std::vector<size_t>> by_seq;
  for (size_t j = 0; j < samples.size(); ++j) by_seq[samples[j].seq].push_back(j);
  std::vector<size_t> seqs;
  for (const auto& [s, _] : by_seq) seqs.push_back(s);
  Progress ivp("tokenizer eval: interpenetration volume", static_cast<int64_t>(samples.size()), "hand-frames");
  parallel_for_each(seqs.size(), default_workers(o.workers), [&](size_t q) {
    torch::NoGradGuard ng;
    const size_t i = seqs[q];
    auto gt = dataset.load(infos[i].id);
    auto obj = library.get(gt.object);
    auto pg = measure::pose_sequence(gt, *left, *right);
    auto pr = measure::pose_sequence(res[i].recon, *left, *right);
    for (size_t j : by_seq[i]) {
      const auto& s = samples[j];
      const hand::HandModel& m = s.side == 0 ? *left : *right;
      iv_r[j] =
          measure::interpenetration_volume(pr, m, static_cast<hand::Side>(s.side), s.frame, *obj, o.iv_pitch_m) * 1e6;
      iv_g[j] =
          measure::interpenetration_volume(pg, m, static_cast<hand::Side>(s.side), s.frame, *obj, o.iv_pitch_m) * 1e6;
      ivp.advance(1);
    }
  });
  ivp.finish();

  double F = 0, kp = 0, kp_rel = 0, tr = 0, ot = 0, orr = 0, art = 0, art_f = 0, pen_r = 0, pen_g = 0, max_r = 0,
         max_g = 0, agree = 0;
  for (const auto& r : res) {
    F += static_cast<double>(r.frames);
    kp += r.kp_err;
    kp_rel += r.kp_rel_err;
    tr += r.trans_err;
    ot += r.obj_t;
    orr += r.obj_r;
    if (r.articulated) {
      art += r.art;
      art_f += static_cast<double>(r.frames);
    }
    pen_r += r.pen_sum[0];
    pen_g += r.pen_sum[1];
    max_r = std::max(max_r, r.pen_max[0]);
    max_g = std::max(max_g, r.pen_max[1]);
    agree += static_cast<double>(r.contact_agree);
  }
  double ivr = 0, ivg = 0;
  for (size_t j = 0; j < samples.size(); ++j) {
    ivr += iv_r[j];
    ivg += iv_g[j];
  }
  const double ns = std::max<double>(1, static_cast<double>(samples.size()));
  ReconScores out;
  out.split = o.split;
  out.sequences = static_cast<int64_t>(res.size());
  out.frames = static_cast<int64_t>(F);
  out.hand_mpjpe_mm = kp / F;
  out.hand_mpjpe_root_relative_mm = kp_rel / F;
  out.hand_translation_mm = tr / F;
  out.object_translation_mm = ot / F;
  out.object_rotation_deg = orr / F;
  if (art_f > 0) out.articulation_deg = art / art_f;
  out.depth_mean_mm[0] = pen_r / (2 * F);
  out.depth_mean_mm[1] = pen_g / (2 * F);
  out.depth_max_mm[0] = max_r;
  out.depth_max_mm[1] = max_g;
  out.iv_frames = static_cast<int64_t>(samples.size());
  out.iv_cm3[0] = ivr / ns;
  out.iv_cm3[1] = ivg / ns;
  if (ivg > 0) out.iv_ratio = ivr / ivg;
  out.contact_agreement = agree / (2 * F);
  out.translation_by_state =
      error_split(res, &SeqResult::by_state, 2 * F, {kStateNames[0], kStateNames[1], kStateNames[2]});
  out.translation_by_action = error_split(res, &SeqResult::by_action, 2 * F, {});
  if (reconstructions) {
    reconstructions->clear();
    for (auto& r : res) reconstructions->push_back(std::move(r.recon));
  }
  // Codebook usage and perplexity over the split's tokens.
  auto& model = const_cast<Tokenizer&>(tok).model();
  for (int b = 0; b < model->num_codebooks(); ++b) {
    const int64_t K = model->codebook(b)->num_codes();
    auto hist = torch::zeros({K}, torch::kFloat64);
    for (const auto& r : res)
      for (int s = 0; s < model->num_streams(); ++s)
        if (model->stream_codebook(s) == b)
          hist += torch::bincount(r.codes.select(1, s).contiguous(), {}, K).to(torch::kFloat64);
    auto p = hist / hist.sum().clamp_min(1);
    CodebookUse use;
    use.name = model->num_codebooks() == 1 ? "joint" : (b == 0 ? "hand" : "object");
    use.codes = K;
    use.used = (hist > 0).sum().item<int64_t>();
    use.usage = static_cast<double>(use.used) / static_cast<double>(K);
    use.perplexity = torch::exp(-(p * (p + 1e-12).log()).sum()).item<double>();
    out.codebooks.push_back(use);
  }
  out.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  return out;
}

nlohmann::json ReconScores::to_json() const {
  auto optional = [](const std::optional<double>& v) { return v ? nlohmann::json(*v) : nlohmann::json(nullptr); };
  auto shares = [&](const std::map<std::string, ErrorShare>& m) {
    nlohmann::json j = nlohmann::json::object();
    for (const auto& [name, e] : m) j[name] = {{"share", e.share}, {"mm", optional(e.mm)}};
    return j;
  };
  nlohmann::json j;
  j["split"] = split;
  j["sequences"] = sequences;
  j["frames"] = frames;
  j["hand_mpjpe_mm"] = hand_mpjpe_mm;
  j["hand_mpjpe_root_relative_mm"] = hand_mpjpe_root_relative_mm;
  j["hand_translation_mm"] = hand_translation_mm;
  j["object_translation_mm"] = object_translation_mm;
  j["object_rotation_deg"] = object_rotation_deg;
  j["articulation_deg"] = optional(articulation_deg);
  j["penetration_depth_mm"] = {{"recon", {{"mean", depth_mean_mm[0]}, {"max", depth_max_mm[0]}}},
                               {"truth", {{"mean", depth_mean_mm[1]}, {"max", depth_max_mm[1]}}}};
  j["interpenetration_cm3"] = {
      {"frames", iv_frames}, {"recon", iv_cm3[0]}, {"truth", iv_cm3[1]}, {"ratio", optional(iv_ratio)}};
  j["contact_agreement"] = contact_agreement;
  j["hand_translation_by_state"] = shares(translation_by_state);
  j["hand_translation_by_action"] = shares(translation_by_action);
  nlohmann::json books = nlohmann::json::array();
  for (const auto& b : codebooks)
    books.push_back(
        {{"name", b.name}, {"codes", b.codes}, {"used", b.used}, {"usage", b.usage}, {"perplexity", b.perplexity}});
  j["codebooks"] = books;
  j["seconds"] = seconds;
  return j;
}

}  // namespace hoi::tokenizer
