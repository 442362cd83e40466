#include "hoi/eval/protocol.h"

#include <torch/torch.h>

#include <algorithm>
#include <filesystem>
#include <map>
#include <random>
#include <set>
#include <sstream>

#include "hoi/core/error.h"
#include "hoi/core/files.h"
#include "hoi/data/json_lines.h"
#include "hoi/eval/caption_metrics.h"
#include "hoi/eval/metrics.h"
#include "hoi/hand/hand_model.h"
#include "hoi/objects/library.h"

namespace hoi::eval {

std::string generated_source_id(const std::string& generated_id) {
  const auto pos = generated_id.rfind("__");
  return pos == std::string::npos ? generated_id : generated_id.substr(0, pos);
}

namespace {

Estimate estimate(const std::vector<double>& values) {
  if (values.size() < 2) return {values.empty() ? 0.0 : values[0], 0.0};
  auto ci = mean_ci95(values);
  return {ci.mean, ci.half_width};
}

// Real sequences of the split that have at least one generation, with their generations.
struct Matched {
  std::vector<data::SequenceInfo> real;             // in split order
  std::vector<std::vector<std::string>> generated;  // generated ids per real sequence, sorted
};

Matched match(const data::Dataset& real, const data::Dataset& generated, const std::string& split) {
  std::map<std::string, std::vector<std::string>> by_source;
  for (const auto& g : generated.sequences()) by_source[generated_source_id(g.id)].push_back(g.id);
  Matched m;
  std::set<std::string> known;
  for (const auto& info : real.split(split)) {
    known.insert(info.id);
    auto it = by_source.find(info.id);
    if (it == by_source.end()) continue;
    std::sort(it->second.begin(), it->second.end());
    m.real.push_back(info);
    m.generated.push_back(it->second);
  }
  for (const auto& [src, ids] : by_source)
    check(known.count(src) > 0, generated.dir() + ": generated sequence '" + ids.front() + "' answers '" + src +
                                    "', which is not a " + split + " sequence of " + real.dir() +
                                    " (name generations <test id> or <test id>__<k>)");
  check(!m.real.empty(), generated.dir() + " holds no generation for the " + split + " split of " + real.dir());
  return m;
}

torch::Tensor embed_frames(const Evaluator& ev, const data::Dataset& ds, const std::vector<std::string>& ids) {
  std::vector<torch::Tensor> frames;
  frames.reserve(ids.size());
  for (const auto& id : ids) frames.push_back(ds.load(id).frames);
  return ev.embed_motions(frames);
}

// Rows of `x` in `order`.
torch::Tensor rows(const torch::Tensor& x, const std::vector<int64_t>& order) {
  return x.index_select(0, torch::tensor(order, torch::kLong));
}

// All captions of the matched sequences embedded once; caption c of sequence i is row offset[i] + c.
struct Captions {
  torch::Tensor emb;
  std::vector<int64_t> offset, count;
};

Captions embed_captions(const Evaluator& ev, const std::vector<data::SequenceInfo>& infos) {
  Captions c;
  std::vector<std::string> all;
  for (const auto& info : infos) {
    check(!info.captions.empty(), "sequence '" + info.id + "' has no caption to evaluate against");
    c.offset.push_back(static_cast<int64_t>(all.size()));
    c.count.push_back(static_cast<int64_t>(info.captions.size()));
    all.insert(all.end(), info.captions.begin(), info.captions.end());
  }
  c.emb = ev.embed_texts(all);
  return c;
}

}  // namespace

MotionScores evaluate_motion(const Evaluator& ev, const data::Dataset& real, const data::Dataset& generated,
                             const MotionProtocolOptions& o) {
  check(o.repeats >= 1, "--repeats must be at least 1");
  auto m = match(real, generated, o.split);
  const int64_t N = static_cast<int64_t>(m.real.size());
  check(N >= o.batch, "the protocol needs at least one R-Precision batch of " + std::to_string(o.batch) +
                          " matched sequences; " + generated.dir() + " answers " + std::to_string(N));
  std::vector<std::string> real_ids, first_ids;
  size_t per_text = SIZE_MAX;
  for (int64_t i = 0; i < N; ++i) {
    real_ids.push_back(m.real[i].id);
    first_ids.push_back(m.generated[i].front());
    per_text = std::min(per_text, m.generated[i].size());
  }
  auto real_emb = embed_frames(ev, real, real_ids);       // [N, D]
  auto gen_emb = embed_frames(ev, generated, first_ids);  // [N, D]
  auto caps = embed_captions(ev, m.real);
  torch::Tensor multi;  // [N, R, D] when every text has R >= 2 generations
  if (per_text >= 2) {
    std::vector<torch::Tensor> per;
    for (int64_t i = 0; i < N; ++i) {
      std::vector<std::string> ids(m.generated[i].begin(), m.generated[i].begin() + static_cast<int64_t>(per_text));
      per.push_back(embed_frames(ev, generated, ids));
    }
    multi = torch::stack(per);
  }

  const auto terms = fid_terms(real_emb, gen_emb);  // generations are fixed: the same every repeat
  std::vector<double> top1, top2, top3, mmd, div, mmod;
  const int pairs = std::min<int>(o.diversity_pairs, static_cast<int>(N));
  for (int r = 0; r < o.repeats; ++r) {
    std::mt19937_64 rng(o.seed + static_cast<uint64_t>(r));
    std::vector<int64_t> order(N), caption_rows(N);
    for (int64_t i = 0; i < N; ++i) order[i] = i;
    std::shuffle(order.begin(), order.end(), rng);
    for (int64_t k = 0; k < N; ++k) {
      const int64_t i = order[k];
      caption_rows[k] = caps.offset[i] + static_cast<int64_t>(rng() % static_cast<uint64_t>(caps.count[i]));
    }
    auto rp = r_precision(rows(caps.emb, caption_rows), rows(gen_emb, order), o.batch, 3);
    top1.push_back(rp.top1);
    top2.push_back(rp.top2);
    top3.push_back(rp.top3);
    mmd.push_back(rp.mm_dist);
    div.push_back(diversity(gen_emb, pairs, o.seed + r));
    if (multi.defined())
      mmod.push_back(
          multimodality(multi, std::min<int>(o.multimodality_pairs, static_cast<int>(per_text)), o.seed + r));
  }
  MotionScores out;
  out.sequences = N;
  out.repeats = o.repeats;
  out.fid = {std::max(terms.mean + terms.cov, 0.0), 0.0};
  out.fid_terms = terms;
  out.diversity = estimate(div);
  out.diversity_real = diversity(real_emb, pairs, o.seed);
  out.r_precision[0] = estimate(top1);
  out.r_precision[1] = estimate(top2);
  out.r_precision[2] = estimate(top3);
  out.mm_dist = estimate(mmd);
  if (multi.defined()) out.multimodality = estimate(mmod);
  if (o.iv_sequences > 0) {  // the generations' objects: built in, or imported into the real set
    objects::ObjectLibrary library(objects::dataset_library_options(real.dir()));
    auto left = hand::load_chosen_hand(hand::Side::kLeft);
    auto right = hand::load_chosen_hand(hand::Side::kRight);
    GeometryOptions g;
    g.iv_frames = o.iv_frames;
    double sum = 0;
    const int64_t n = std::min<int64_t>(o.iv_sequences, N);
    for (int64_t k = 0; k < n; ++k) {  // evenly spread over the matched sequences
      const auto& id = first_ids[static_cast<size_t>(k * N / n)];
      auto seq = generated.load(id);
      sum += hand_object_geometry(seq, *left, *right, *library.get(seq.object), g).iv_cm3;
    }
    out.iv_cm3 = Estimate{sum / static_cast<double>(n), 0.0};
    out.iv_sequences = n;
  }
  return out;
}

nlohmann::json MotionScores::to_json() const {
  nlohmann::json j{{"sequences", sequences},
                   {"repeats", repeats},
                   {"fid", fid.to_json()},
                   {"fid_mean_term", fid_terms.mean},
                   {"fid_cov_term", fid_terms.cov},
                   {"diversity", diversity.to_json()},
                   {"diversity_real", diversity_real},
                   {"r_precision_top1", r_precision[0].to_json()},
                   {"r_precision_top2", r_precision[1].to_json()},
                   {"r_precision_top3", r_precision[2].to_json()},
                   {"mm_dist", mm_dist.to_json()}};
  j["multimodality"] = multimodality ? multimodality->to_json() : nlohmann::json(nullptr);
  j["iv_cm3"] = nullptr;
  if (iv_cm3) {
    j["iv_cm3"] = iv_cm3->to_json();
    j["iv_cm3"]["sequences"] = iv_sequences;
  }
  return j;
}

std::vector<GeneratedText> load_generated_text(const std::string& path) {
  std::vector<GeneratedText> out;
  for (const auto& [where, j] : data::read_json_lines(path)) {
    check(j.is_object() && j.contains("id") && j["id"].is_string() && j.contains("text") && j["text"].is_string(),
          where + ": each line must be {\"id\": TEST_ID, \"text\": CAPTION}");
    out.push_back({j["id"].get<std::string>(), j["text"].get<std::string>()});
  }
  check(!out.empty(), path + " holds no generated caption");
  return out;
}

TextScores evaluate_text(const Evaluator& ev, const data::Dataset& real, const std::vector<GeneratedText>& texts,
                         const MotionProtocolOptions& o) {
  std::map<std::string, std::string> by_id;
  for (const auto& t : texts) by_id[t.id] = t.text;
  std::vector<std::string> ids, captions;
  std::vector<std::vector<std::string>> references;
  for (const auto& info : real.split(o.split)) {
    auto it = by_id.find(info.id);
    if (it == by_id.end()) continue;
    ids.push_back(info.id);
    captions.push_back(it->second);
    references.push_back(info.captions);
    by_id.erase(it);
  }
  check(by_id.empty(), "generated caption for '" + (by_id.empty() ? std::string() : by_id.begin()->first) +
                           "', which is not a " + o.split + " sequence of " + real.dir());
  const int64_t N = static_cast<int64_t>(ids.size());
  check(N >= o.batch,
        "the protocol needs at least " + std::to_string(o.batch) + " generated captions; got " + std::to_string(N));
  auto motion = embed_frames(ev, real, ids);
  auto text = ev.embed_texts(captions);
  std::vector<double> top1, top2, top3, mmd;
  for (int r = 0; r < o.repeats; ++r) {
    std::mt19937_64 rng(o.seed + static_cast<uint64_t>(r));
    std::vector<int64_t> order(N);
    for (int64_t i = 0; i < N; ++i) order[i] = i;
    std::shuffle(order.begin(), order.end(), rng);
    auto rp = r_precision(rows(text, order), rows(motion, order), o.batch, 3);
    top1.push_back(rp.top1);
    top2.push_back(rp.top2);
    top3.push_back(rp.top3);
    mmd.push_back(rp.mm_dist);
  }
  TextScores out;
  out.sequences = N;
  out.repeats = o.repeats;
  out.r_precision[0] = estimate(top1);
  out.r_precision[1] = estimate(top2);
  out.r_precision[2] = estimate(top3);
  out.mm_dist = estimate(mmd);
  // Overlap with the sequences' reference captions (fixed by the captions: no interval).
  bool have_refs = true;
  for (const auto& r : references) have_refs = have_refs && !r.empty();
  if (have_refs) out.overlap = caption_scores(captions, references);
  return out;
}

nlohmann::json TextScores::to_json() const {
  nlohmann::json j{{"sequences", sequences},
                   {"repeats", repeats},
                   {"r_precision_top1", r_precision[0].to_json()},
                   {"r_precision_top2", r_precision[1].to_json()},
                   {"r_precision_top3", r_precision[2].to_json()},
                   {"mm_dist", mm_dist.to_json()}};
  if (overlap)
    for (const auto& [key, v] : {std::pair<const char*, double>{"bleu1", overlap->bleu1},
                                 {"bleu4", overlap->bleu4},
                                 {"rouge_l", overlap->rouge_l},
                                 {"cider", overlap->cider}})
      j[key] = Estimate{v, 0.0}.to_json();
  return j;
}

namespace {

// Training sequence whose first caption shares the most words (Jaccard) with `caption`.
size_t nearest_by_caption(const std::vector<std::set<std::string>>& train_words, const std::string& caption) {
  auto w = caption_words(caption);
  std::set<std::string> q(w.begin(), w.end());
  size_t best = 0;
  double best_score = -1;
  for (size_t i = 0; i < train_words.size(); ++i) {
    size_t inter = 0;
    for (const auto& x : q) inter += train_words[i].count(x);
    const double score = static_cast<double>(inter) / static_cast<double>(q.size() + train_words[i].size() - inter);
    if (score > best_score) best_score = score, best = i;
  }
  return best;
}

}  // namespace

namespace {

// The mean motion of `seqs` at n frames: each resampled linearly in time to n frames, the 208
// features averaged, and every 6D rotation block made a rotation again (Gram-Schmidt).
data::HoiSequence mean_motion(const std::vector<data::HoiSequence>& seqs, int64_t n) {
  auto sum = torch::zeros({n, seqs.front().frames.size(1)});
  for (const auto& s : seqs) {
    auto f = s.frames.t().unsqueeze(0);  // [1, 208, T]
    if (s.n_frames() == 1) f = f.expand({1, f.size(1), 2});
    namespace F = torch::nn::functional;
    sum += F::interpolate(
               f, F::InterpolateFuncOptions().size(std::vector<int64_t>{n}).mode(torch::kLinear).align_corners(true))[0]
               .t();
  }
  data::HoiSequence m;
  m.frames = sum / static_cast<double>(seqs.size());
  m.object = seqs.front().object;
  m.fps = seqs.front().fps;
  using hand::Side;
  auto out = data::HoiSequence::from_components(m.hand_rotations(Side::kLeft), m.hand_translation(Side::kLeft),
                                                m.hand_rotations(Side::kRight), m.hand_translation(Side::kRight),
                                                m.object_articulation(), m.object_rotation(), m.object_translation(),
                                                m.object, m.fps);
  return out;
}

}  // namespace

void write_motion_baseline(const data::Dataset& ds, const std::string& kind, double sigma, const std::string& out,
                           const std::string& split, uint64_t seed) {
  check(kind == "real" || kind == "random" || kind == "retrieval" || kind == "noise" || kind == "mean",
        "--kind '" + kind + "': use real, random, retrieval, noise or mean");
  check(!std::filesystem::exists(std::filesystem::path(out) / "manifest.jsonl"),
        out + " already holds a dataset; choose a new --out");
  const auto test = ds.split(split);
  const auto train = ds.split("train");
  check(!test.empty(), ds.dir() + " has no " + split + " sequences");
  check(kind == "real" || kind == "noise" || !train.empty(),
        ds.dir() + " has no training sequences for the " + kind + " baseline");
  std::vector<std::set<std::string>> train_words;
  if (kind == "retrieval")
    for (const auto& t : train) {
      auto w = caption_words(t.captions.empty() ? std::string() : t.captions.front());
      train_words.emplace_back(w.begin(), w.end());
    }
  torch::Tensor std_f;
  if (kind == "noise") {  // per-feature std of the split, so sigma is in units of the data's spread
    std::vector<torch::Tensor> all;
    for (const auto& t : test) all.push_back(ds.load(t.id).frames);
    std_f = torch::cat(all).std(0).clamp_min(1e-4);
  }
  std::mt19937_64 rng(seed);
  torch::manual_seed(seed);
  data::DatasetWriter w(out);
  if (kind == "mean") {  // per object: its training sequences, loaded once, averaged at each test length
    std::map<std::string, std::vector<size_t>> test_of, train_of;
    for (size_t i = 0; i < test.size(); ++i) test_of[test[i].object].push_back(i);
    for (size_t i = 0; i < train.size(); ++i) train_of[train[i].object].push_back(i);
    for (const auto& [object, tests] : test_of) {
      std::vector<data::HoiSequence> pool;
      const auto it = train_of.find(object);
      check(it != train_of.end(),
            ds.dir() + " has no training sequence of '" + object + "' for the mean-motion baseline");
      for (size_t k : it->second) pool.push_back(ds.load(train[k].id));
      for (size_t i : tests) {
        data::SequenceInfo gen = test[i];
        gen.actions.clear();
        gen.extra = nlohmann::json::object();
        gen.extra["source"] = kind;
        w.add(gen, mean_motion(pool, test[i].n_frames), static_cast<int64_t>(i));
      }
    }
    w.finish();
    return;
  }
  for (const auto& info : test) {
    data::SequenceInfo gen = info;
    data::HoiSequence seq;
    if (kind == "real" || kind == "noise") {
      seq = ds.load(info.id);
      if (kind == "noise") seq.frames = seq.frames + sigma * std_f * torch::randn_like(seq.frames);
    } else {
      const size_t k = kind == "random"
                           ? rng() % train.size()
                           : nearest_by_caption(train_words, info.captions.empty() ? "" : info.captions.front());
      seq = ds.load(train[k].id);
      gen.actions.clear();
      gen.extra = nlohmann::json::object();
    }
    gen.extra["source"] = kind;
    w.add(gen, seq);
  }
  w.finish();
}

void write_text_baseline(const data::Dataset& ds, const std::string& kind, const std::string& out,
                         const std::string& split, uint64_t seed, const Evaluator* evaluator) {
  check(kind == "real" || kind == "random" || kind == "nearest",
        "--kind '" + kind + "' for captions: use real, random or nearest");
  check(kind != "nearest" || evaluator != nullptr, "the nearest-caption baseline needs an evaluator (--evaluator)");
  const auto test = ds.split(split);
  const auto train = ds.split("train");
  check(!test.empty(), ds.dir() + " has no " + split + " sequences");
  std::vector<int64_t> nearest;
  if (kind == "nearest") {  // the training sequence closest in the evaluator's motion space
    check(!train.empty(), ds.dir() + " has no training sequences for the nearest-caption baseline");
    std::vector<std::string> test_ids, train_ids;
    for (const auto& t : test) test_ids.push_back(t.id);
    for (const auto& t : train) train_ids.push_back(t.id);
    const auto d = torch::cdist(embed_frames(*evaluator, ds, test_ids), embed_frames(*evaluator, ds, train_ids));
    const auto idx = d.argmin(1).contiguous();
    nearest.assign(idx.data_ptr<int64_t>(), idx.data_ptr<int64_t>() + idx.numel());
  }
  std::mt19937_64 rng(seed);
  std::string text;
  for (size_t i = 0; i < test.size(); ++i) {
    const auto& info = test[i];
    std::string caption;
    if (kind == "nearest") {
      const auto& t = train[static_cast<size_t>(nearest[i])];
      caption = t.captions.empty() ? "" : t.captions.front();
    } else if (kind == "real") {
      check(!info.captions.empty(), "sequence '" + info.id + "' has no caption");
      caption = info.captions.front();
    } else {
      check(!train.empty(), ds.dir() + " has no training sequences for the random caption baseline");
      const auto& t = train[rng() % train.size()];
      caption = t.captions.empty() ? "" : t.captions.front();
    }
    text += nlohmann::json({{"id", info.id}, {"text", caption}}).dump() + "\n";
  }
  hoi::write_file_atomic(out, text);
}

namespace {
std::string cell(const nlohmann::json& j, const char* key, double scale = 1.0, int decimals = 3) {
  if (!j.contains(key) || j[key].is_null()) return "–";
  Interval ci{j[key]["mean"].get<double>() * scale, j[key]["ci95"].get<double>() * scale, 2};
  if (ci.half_width == 0.0) {  // fixed by construction (FID of fixed generations, IV): significant digits
    std::ostringstream s;
    s.precision(3);
    s << ci.mean;
    return s.str();
  }
  return format_interval(ci, decimals);
}
}  // namespace

std::string motion_table(const std::vector<std::pair<std::string, nlohmann::json>>& rows) {
  std::string t =
      "| method | FID ↓ | Diversity → | R-Precision top-3 ↑ | MM-Dist ↓ | MModality ↑ | IV (cm³) ↓ |\n"
      "| --- | --- | --- | --- | --- | --- | --- |\n";
  for (const auto& [name, j] : rows)
    t += "| " + name + " | " + cell(j, "fid") + " | " + cell(j, "diversity") + " | " +
         cell(j, "r_precision_top3", 100.0, 2) + "% | " + cell(j, "mm_dist") + " | " + cell(j, "multimodality") +
         " | " + cell(j, "iv_cm3", 1.0, 2) + " |\n";
  return t;
}

std::string text_table(const std::vector<std::pair<std::string, nlohmann::json>>& rows) {
  std::string t =
      "| method | R-Precision top-1 ↑ | top-2 ↑ | top-3 ↑ | MM-Dist ↓ | BLEU-1 ↑ | BLEU-4 ↑ | ROUGE-L ↑ | CIDEr ↑ |\n"
      "| --- | --- | --- | --- | --- | --- | --- | --- | --- |\n";
  for (const auto& [name, j] : rows)
    t += "| " + name + " | " + cell(j, "r_precision_top1", 100.0, 2) + "% | " + cell(j, "r_precision_top2", 100.0, 2) +
         "% | " + cell(j, "r_precision_top3", 100.0, 2) + "% | " + cell(j, "mm_dist") + " | " +
         cell(j, "bleu1", 100.0) + " | " + cell(j, "bleu4", 100.0) + " | " + cell(j, "rouge_l", 100.0) + " | " +
         cell(j, "cider") + " |\n";
  return t;
}

}  // namespace hoi::eval
