#include "hoi/eval/evaluator_train.h"

#include <torch/torch.h>

#include <chrono>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <numeric>
#include <random>
#include <set>
#include <sstream>

#include "hoi/core/adamw.h"
#include "hoi/core/error.h"
#include "hoi/core/parallel.h"
#include "hoi/core/progress.h"
#include "hoi/io/safetensors.h"
#include "hoi/objects/library.h"
#include "hoi/render/plot.h"
#include "hoi/render/png.h"

namespace hoi::eval {

namespace fs = std::filesystem;

nlohmann::json to_json(const EvaluatorTrainConfig& c) {
  return {{"steps", c.steps},         {"batch", c.batch},       {"lr", c.lr},
          {"min_lr_ratio", c.min_lr_ratio}, {"warmup", c.warmup}, {"weight_decay", c.weight_decay},
          {"temperature", c.temperature}, {"clip", c.clip},     {"log_every", c.log_every},
          {"val_every", c.val_every}, {"save_every", c.save_every}, {"seed", c.seed}};
}

EvaluatorTrainConfig train_config_from_json(const nlohmann::json& j, const std::string& source) {
  check(j.is_object(), source + ": the evaluator 'train' config must be a JSON object");
  EvaluatorTrainConfig c;
  auto integer = [&](const nlohmann::json& v, const std::string& k, int& field) {
    check(v.is_number_integer() && v.get<int64_t>() > 0, source + ": train '" + k + "' must be a positive integer");
    field = v.get<int>();
  };
  auto number = [&](const nlohmann::json& v, const std::string& k, double& field) {
    check(v.is_number() && v.get<double>() >= 0, source + ": train '" + k + "' must be a non-negative number");
    field = v.get<double>();
  };
  for (auto it = j.begin(); it != j.end(); ++it) {
    const auto& k = it.key();
    const auto& v = *it;
    if (k == "steps") integer(v, k, c.steps);
    else if (k == "batch") integer(v, k, c.batch);
    else if (k == "warmup") integer(v, k, c.warmup);
    else if (k == "log_every") integer(v, k, c.log_every);
    else if (k == "val_every") integer(v, k, c.val_every);
    else if (k == "save_every") integer(v, k, c.save_every);
    else if (k == "lr") number(v, k, c.lr);
    else if (k == "min_lr_ratio") number(v, k, c.min_lr_ratio);
    else if (k == "weight_decay") number(v, k, c.weight_decay);
    else if (k == "temperature") number(v, k, c.temperature);
    else if (k == "clip") number(v, k, c.clip);
    else if (k == "seed") {
      check(v.is_number_unsigned(), source + ": train 'seed' must be a non-negative integer");
      c.seed = v.get<uint64_t>();
    } else {
      throw Error(source + ": unknown evaluator train key '" + k + "'");
    }
  }
  check(c.temperature > 0, source + ": train 'temperature' must be positive");
  return c;
}

nlohmann::json ValidationScores::to_json(int64_t step) const {
  return {{"step", step}, {"val_top1", top[0]}, {"val_top2", top[1]}, {"val_top3", top[2]},
          {"val_mm_dist", mm_dist}, {"val_batches", batches}};
}

namespace {

// β = (0.9, 0.999); weight decay on weight matrices only, not biases or norms.
const AdamWOptions kEvaluatorAdamW{0.9, 0.999, 1e-8, true};

// Every step draws from its own seed, so a resumed run sees the batches and dropout masks the
// uninterrupted run would have.
uint64_t step_seed(uint64_t seed, int64_t step) { return seed * 1000003ull + static_cast<uint64_t>(step) * 7919ull + 29; }

struct Split {
  std::vector<torch::Tensor> frames;                // [T_i, 208]
  std::vector<std::vector<std::string>> captions;   // paraphrases per sequence
  size_t size() const { return frames.size(); }
};

Split load_split(const data::Dataset& dataset, const std::string& split, int workers) {
  auto infos = dataset.split(split);
  check(!infos.empty(), "eval train-evaluator: dataset '" + dataset.dir() + "' has no '" + split +
                            "' sequences (make one with `hoigpt data synth --out DIR`)");
  Split s;
  s.frames.resize(infos.size());
  for (const auto& info : infos) {
    check(!info.captions.empty(), "eval train-evaluator: sequence '" + info.id + "' in '" + dataset.dir() +
                                      "' has no captions; every sequence needs at least one");
    s.captions.push_back(info.captions);
  }
  parallel_for_each(infos.size(), default_workers(workers), [&](size_t i) { s.frames[i] = dataset.load(infos[i].id).frames.contiguous(); });
  return s;
}

// Per-feature mean and std over every training frame (float64 sums); std floored so constant
// features (a rigid object's articulation) do not divide by zero.
std::pair<torch::Tensor, torch::Tensor> feature_statistics(const Split& s, double min_std = 0.01) {
  auto sum = torch::zeros({data::layout::kFrameDim}, torch::kFloat64), sq = torch::zeros_like(sum);
  double n = 0;
  for (const auto& f : s.frames) {
    auto d = f.to(torch::kFloat64);
    sum += d.sum(0);
    sq += d.pow(2).sum(0);
    n += static_cast<double>(f.size(0));
  }
  auto mean = sum / n;
  auto var = (sq / n - mean.pow(2)).clamp_min(0);
  return {mean.to(torch::kFloat32), var.sqrt().clamp_min(min_std).to(torch::kFloat32)};
}

// Symmetric InfoNCE: row i of `logits` [B, B] scores caption i against every motion; the matched
// pair is the diagonal. `false_neg` [B, B] marks off-diagonal pairs that are in fact matches (the
// caption is one of that motion's paraphrases: a repeated script on the same object), which are
// left out of both softmaxes rather than pushed apart.
torch::Tensor info_nce(const torch::Tensor& logits, const torch::Tensor& false_neg) {
  auto masked = logits.masked_fill(false_neg, -1e9);
  auto target = torch::arange(logits.size(0), torch::kLong);
  return 0.5 * (torch::nn::functional::cross_entropy(masked, target) +
                torch::nn::functional::cross_entropy(masked.t(), target));
}

// The validation pairs in a fixed shuffled order: batches of 32 mix sequences from the whole
// split, as Guo et al.'s evaluation does, and stay the same at every validation.
std::vector<size_t> validation_order(size_t n) {
  std::vector<size_t> order(n);
  std::iota(order.begin(), order.end(), size_t{0});
  std::mt19937_64 rng(20220601);
  std::shuffle(order.begin(), order.end(), rng);
  return order;
}

// R-Precision (Euclidean distance, batches of 32) and MM-Dist on embedded pairs; a local copy for
// validation only (metrics.h holds the official one).
ValidationScores score_pairs(const torch::Tensor& text, const torch::Tensor& motion, const std::vector<size_t>& order) {
  constexpr int64_t kPool = 32;
  ValidationScores s;
  const auto idx = torch::tensor(std::vector<int64_t>(order.begin(), order.end()), torch::kLong);
  const auto t = text.index_select(0, idx), m = motion.index_select(0, idx);
  double hits[3] = {0, 0, 0}, dist = 0;
  for (int64_t b = 0; b + kPool <= t.size(0); b += kPool) {
    auto d = torch::cdist(t.narrow(0, b, kPool), m.narrow(0, b, kPool));  // [32, 32]
    auto diag = d.diagonal().unsqueeze(1);
    auto rank = (d < diag).sum(1);  // motions closer than the match
    for (int k = 0; k < 3; ++k) hits[k] += (rank < k + 1).sum().item<double>();
    dist += diag.sum().item<double>();
    ++s.batches;
  }
  if (s.batches == 0) return s;
  const double n = static_cast<double>(s.batches * kPool);
  for (int k = 0; k < 3; ++k) s.top[k] = hits[k] / n;
  s.mm_dist = dist / n;
  return s;
}

void write_log(const std::string& path, const std::vector<nlohmann::json>& lines) {
  std::string s;
  for (const auto& l : lines) s += l.dump() + "\n";
  io::write_file_atomic(path, s);
}

void plot_log(const std::string& path, const std::vector<nlohmann::json>& lines) {
  render::Series loss{"train loss", {}, {}, {}}, top3{"val top-3 x 5", {}, {}, {}};
  for (const auto& l : lines) {
    if (l.contains("loss")) {
      loss.xs.push_back(l["step"].get<double>());
      loss.ys.push_back(l["loss"].get<double>());
    }
    if (l.contains("val_top3")) {  // scaled so both curves share one axis (loss starts near ln 64 ~ 4.2)
      top3.xs.push_back(l["step"].get<double>());
      top3.ys.push_back(5 * l["val_top3"].get<double>());
    }
  }
  if (loss.xs.empty()) return;
  render::PlotOptions o;
  o.title = "evaluator training";
  o.x_label = "step";
  o.y_label = "InfoNCE loss / 5 x R-Precision top-3";
  render::write_png(path, render::plot({loss, top3}, o));
}

nlohmann::json read_json(const std::string& path) {
  try {
    return nlohmann::json::parse(io::read_file(path));
  } catch (const nlohmann::json::exception& e) {
    throw Error(path + ": not valid JSON (" + e.what() + ")");
  }
}

}  // namespace

EvaluatorTrainResult train_evaluator(EvaluatorConfig mcfg, EvaluatorTrainConfig tcfg, const EvaluatorTrainOptions& opt) {
  std::ostream& log = opt.log ? *opt.log : std::cerr;
  check(!opt.data_dir.empty() && !opt.out_dir.empty(), "eval train-evaluator: give --data DIR and --out DIR");
  const fs::path out(opt.out_dir);
  const std::string state_path = (out / "train_state.safetensors").string();
  const std::string log_path = (out / "log.jsonl").string();
  const std::string cfg_path = (out / "config.json").string();

  objects::ObjectLibrary library;
  auto dataset = data::Dataset::open(opt.data_dir, std::set<std::string>(library.names().begin(), library.names().end()));
  if (!opt.resume && fs::exists(state_path))
    throw Error("eval train-evaluator: '" + opt.out_dir +
                "' already holds a training run; pass --resume to continue it or choose another --out");
  if (opt.resume && !fs::exists(state_path))
    throw Error("eval train-evaluator --resume: '" + opt.out_dir + "' holds no train_state.safetensors to resume from");

  log << "eval train-evaluator: loading '" << opt.data_dir << "'\n";
  auto train = load_split(dataset, "train", opt.workers);
  const std::string val_name = dataset.split("val").empty() ? "test" : "val";
  auto val = load_split(dataset, val_name, opt.workers);

  Vocabulary vocab;
  EvaluatorNet model{nullptr};
  std::unique_ptr<AdamW> adam;
  int64_t start_step = 0;
  std::vector<nlohmann::json> lines;
  if (opt.resume) {
    const int steps = tcfg.steps;  // the one setting a resume may change: run on further
    auto j = read_json(cfg_path);
    check(j.contains("model") && j.contains("train"), cfg_path + ": needs 'model' and 'train' to resume");
    mcfg = evaluator_config_from_json(j["model"], cfg_path);
    tcfg = train_config_from_json(j["train"], cfg_path);
    tcfg.steps = steps;
    vocab = vocabulary_from_metadata(io::load_safetensors((out / "model.safetensors").string()).metadata,
                                     (out / "model.safetensors").string());
    model = EvaluatorNet(mcfg);
    adam = std::make_unique<AdamW>(*model, kEvaluatorAdamW);
    auto st = io::load_safetensors(state_path);
    adam->load_state(st.tensors, state_path);
    start_step = adam->steps();
    // train_state carries its own copy of the weights ("model.<name>"), so a stop between the
    // two files' writes cannot pair weights and moments of different steps.
    std::map<std::string, torch::Tensor> weights;
    for (const auto& [k, t] : st.tensors)
      if (k.rfind("model.", 0) == 0) weights[k.substr(6)] = t;
    load_net_tensors(model, weights, state_path);
    if (fs::exists(log_path)) {
      std::ifstream in(log_path);
      for (std::string line; std::getline(in, line);) {
        auto l = nlohmann::json::parse(line, nullptr, false);
        if (!l.is_discarded() && l.value("step", int64_t{0}) <= start_step) lines.push_back(l);
      }
    }
    log << "eval train-evaluator: resuming at step " << start_step << " of " << tcfg.steps << "\n";
  } else {
    std::vector<std::string> all;
    for (const auto& c : train.captions) all.insert(all.end(), c.begin(), c.end());
    vocab = Vocabulary::from_captions(all);
    mcfg.vocab = vocab.size();
    torch::manual_seed(tcfg.seed);  // initial weights depend on the seed only
    model = EvaluatorNet(mcfg);
    auto [mean, std] = feature_statistics(train);
    torch::NoGradGuard ng;
    model->motion_mean.copy_(mean);
    model->motion_std.copy_(std);
    adam = std::make_unique<AdamW>(*model, kEvaluatorAdamW);
  }
  check(tcfg.batch >= 2 && static_cast<size_t>(tcfg.batch) <= train.size(),
        "eval train-evaluator: --batch " + std::to_string(tcfg.batch) + " needs between 2 and " +
            std::to_string(train.size()) + " (the training sequences); contrastive batches hold distinct sequences");
  size_t unknown = 0, words = 0;
  for (const auto& cs : val.captions)
    for (const auto& c : cs)
      for (const auto& w : caption_words(c)) {
        ++words;
        unknown += vocab.id(w) == Vocabulary::kUnk;
      }
  int64_t params = 0;
  for (const auto& p : model->parameters()) params += p.numel();
  log << "eval train-evaluator: " << train.size() << " training sequences, " << val.size() << " " << val_name
      << " sequences, vocabulary " << vocab.size() << " words (" << unknown << " of " << words << " " << val_name
      << " caption words unknown), " << params << " parameters\n";

  // Validation: the first caption of each sequence, fixed order.
  std::vector<std::string> val_text;
  for (const auto& cs : val.captions) val_text.push_back(cs.front());
  const auto val_order = validation_order(val.size());
  auto validate = [&](int64_t step) {
    Evaluator ev(mcfg, vocab, model);  // shares the weights; eval mode for the pass
    auto s = score_pairs(ev.embed_texts(val_text), ev.embed_motions(val.frames), val_order);
    model->train();
    if (s.batches == 0) {
      log << "\neval train-evaluator: step " << step << ": the " << val_name << " split has " << val.size()
          << " sequences, fewer than one batch of 32; R-Precision is not scored\n";
      return s;
    }
    lines.push_back(s.to_json(step));
    log << "\neval train-evaluator: step " << step << " " << val_name << " R-Precision top-1 " << s.top[0] << " top-2 "
        << s.top[1] << " top-3 " << s.top[2] << ", MM-Dist " << s.mm_dist << " (" << s.batches << " batches of 32)\n";
    return s;
  };
  auto save = [&](int64_t step) {
    Evaluator ev(mcfg, vocab, model);
    ev.save(opt.out_dir, {{"step", std::to_string(step)}, {"data", opt.data_dir}}, to_json(tcfg));
    auto state = adam->state();
    for (auto& [k, t] : net_tensors(model)) state["model." + k] = t;
    io::save_safetensors(state_path, state, {{"step", std::to_string(step)}});
    write_log(log_path, lines);
    try {
      plot_log((out / "loss.png").string(), lines);
    } catch (const Error& e) {
      log << "eval train-evaluator: could not draw loss.png (" << e.what() << ")\n";
    }
    model->train();
  };

  EvaluatorTrainResult result;
  result.split = val_name;
  if (start_step >= tcfg.steps) {
    log << "eval train-evaluator: already at step " << start_step << "; validating only\n";
    result.steps = start_step;
    result.validation = validate(start_step);
    return result;
  }

  model->train();
  Progress progress("eval train-evaluator", tcfg.steps - start_step, "steps", &log);
  double acc_loss = 0, acc_top1 = 0;
  int acc_n = 0;
  bool first_interval = true;
  auto t_last = std::chrono::steady_clock::now();
  const int B = tcfg.batch;
  for (int64_t step = start_step; step < tcfg.steps; ++step) {
    const uint64_t seed = step_seed(tcfg.seed, step);
    torch::manual_seed(seed);
    std::mt19937_64 rng(seed);
    // B distinct sequences (a partial Fisher-Yates over the indices), a random paraphrase each.
    std::vector<size_t> pick(train.size());
    std::iota(pick.begin(), pick.end(), size_t{0});
    std::vector<torch::Tensor> frames;
    std::vector<std::string> text;
    for (int i = 0; i < B; ++i) {
      std::swap(pick[static_cast<size_t>(i)], pick[std::uniform_int_distribution<size_t>(static_cast<size_t>(i), pick.size() - 1)(rng)]);
      const size_t s = pick[static_cast<size_t>(i)];
      frames.push_back(train.frames[s]);
      const auto& cs = train.captions[s];
      text.push_back(cs[std::uniform_int_distribution<size_t>(0, cs.size() - 1)(rng)]);
    }
    auto false_neg = torch::zeros({B, B}, torch::kBool);
    for (int i = 0; i < B; ++i)
      for (int k = 0; k < B; ++k) {
        const auto& cs = train.captions[pick[static_cast<size_t>(k)]];
        if (i != k && std::find(cs.begin(), cs.end(), text[static_cast<size_t>(i)]) != cs.end()) false_neg[i][k] = true;
      }
    auto tb = make_text_batch(vocab, text);
    auto mb = make_motion_batch(model, frames);
    auto t = model->text->forward(tb.ids, tb.lengths);     // [B, D]
    auto m = model->motion->forward(mb.x, mb.lengths);     // [B, D]
    // Unit vectors: ||t - m||^2 = 2 - 2 t.m, so these logits are InfoNCE on negative squared
    // Euclidean distances (up to a constant), the distance R-Precision and MM-Dist rank by.
    auto logits = torch::matmul(t, m.t()) / tcfg.temperature;  // [B, B]
    auto loss = info_nce(logits, false_neg);
    const double lv = loss.item<double>();
    check(std::isfinite(lv), "eval train-evaluator: the loss became " + std::to_string(lv) + " at step " +
                                 std::to_string(step) + "; lower --lr or resume from the last checkpoint");
    model->zero_grad();
    loss.backward();
    if (tcfg.clip > 0) torch::nn::utils::clip_grad_norm_(model->parameters(), tcfg.clip);
    const double lr = warmup_cosine_lr(tcfg.lr, tcfg.warmup, tcfg.steps, tcfg.min_lr_ratio, step);
    adam->step(lr, tcfg.weight_decay);

    acc_loss += lv;
    acc_top1 += (logits.detach().argmax(1) == torch::arange(B, torch::kLong)).to(torch::kFloat64).mean().item<double>();
    ++acc_n;
    const int64_t done = step + 1;
    std::ostringstream status;
    status.precision(4);
    status << "step " << done << " loss " << lv << " lr " << lr;
    if (done % tcfg.log_every == 0 || done == tcfg.steps) {
      const auto now = std::chrono::steady_clock::now();
      const double secs = std::chrono::duration<double>(now - t_last).count();
      t_last = now;
      const double n = acc_n;
      lines.push_back({{"step", done}, {"lr", lr}, {"loss", acc_loss / n}, {"batch_top1", acc_top1 / n},
                       {"steps_per_s", n / std::max(secs, 1e-9)}});
      if (first_interval) result.first_loss = acc_loss / n;
      first_interval = false;
      result.last_loss = acc_loss / n;
      status.str("");
      status << "step " << done << " loss " << acc_loss / n << " batch top-1 " << acc_top1 / n << " lr " << lr << " "
             << n / std::max(secs, 1e-9) << " steps/s";
      acc_loss = acc_top1 = 0;
      acc_n = 0;
    }
    progress.advance(1, status.str());
    if (done % tcfg.val_every == 0 || done == tcfg.steps) result.validation = validate(done);
    const bool stopping = opt.stop_after > 0 && done - start_step >= opt.stop_after;
    if (done % tcfg.save_every == 0 || done == tcfg.steps || stopping) save(done);
    result.steps = done;
    if (stopping) {
      log << "\neval train-evaluator: stopped after " << opt.stop_after << " steps at step " << done << " (continue with --resume)\n";
      return result;
    }
  }
  progress.finish();
  if (acc_n > 0 && first_interval) result.first_loss = result.last_loss = acc_loss / acc_n;
  return result;
}

}  // namespace hoi::eval
