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
#include "hoi/core/json_file.h"
#include "hoi/core/parallel.h"
#include "hoi/core/progress.h"
#include "hoi/dist/communicator.h"
#include "hoi/io/safetensors.h"
#include "hoi/objects/library.h"
#include "hoi/train/rank_seed.h"
#include "hoi/train/run.h"

namespace hoi::eval {

namespace fs = std::filesystem;

nlohmann::json to_json(const EvaluatorTrainConfig& c) {
  return {{"steps", c.steps},
          {"batch", c.batch},
          {"lr", c.lr},
          {"min_lr_ratio", c.min_lr_ratio},
          {"warmup", c.warmup},
          {"weight_decay", c.weight_decay},
          {"temperature", c.temperature},
          {"clip", c.clip},
          {"log_every", c.log_every},
          {"val_every", c.val_every},
          {"save_every", c.save_every},
          {"seed", c.seed}};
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
    if (k == "steps")
      integer(v, k, c.steps);
    else if (k == "batch")
      integer(v, k, c.batch);
    else if (k == "warmup")
      integer(v, k, c.warmup);
    else if (k == "log_every")
      integer(v, k, c.log_every);
    else if (k == "val_every")
      integer(v, k, c.val_every);
    else if (k == "save_every")
      integer(v, k, c.save_every);
    else if (k == "lr")
      number(v, k, c.lr);
    else if (k == "min_lr_ratio")
      number(v, k, c.min_lr_ratio);
    else if (k == "weight_decay")
      number(v, k, c.weight_decay);
    else if (k == "temperature")
      number(v, k, c.temperature);
    else if (k == "clip")
      number(v, k, c.clip);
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
  return {{"step", step},       {"val_top1", top[0]},     {"val_top2", top[1]},
          {"val_top3", top[2]}, {"val_mm_dist", mm_dist}, {"val_batches", batches}};
}

namespace {

// β = (0.9, 0.999); weight decay on weight matrices only, not biases or norms.
const AdamWOptions kEvaluatorAdamW{0.9, 0.999, 1e-8, true};

constexpr uint64_t kStepSalt = 29;  // train::step_seed's salt of the evaluator's batches

struct Split {
  std::vector<torch::Tensor> frames;               // [T_i, 208]
  std::vector<std::vector<std::string>> captions;  // paraphrases per sequence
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
  parallel_for_each(infos.size(), default_workers(workers),
                    [&](size_t i) { s.frames[i] = dataset.load(infos[i].id).frames.contiguous(); });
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

// The model, vocabulary and optimizer a run starts from: a resume's own config, vocabulary and
// weights (only the step count may change), or fresh ones with the training split's vocabulary
// and motion statistics.
struct Start {
  EvaluatorConfig model_config;
  EvaluatorTrainConfig train_config;
  Vocabulary vocab;
  EvaluatorNet model{nullptr};
  std::unique_ptr<AdamW> adam;
  int64_t step = 0;
};

Start start_run(train::Run& run, EvaluatorConfig mcfg, EvaluatorTrainConfig tcfg, const Split& train) {
  Start s;
  const fs::path out(run.out_dir());
  if (run.resuming()) {
    const std::string cfg_path = (out / "config.json").string();
    const int steps = tcfg.steps;  // the one setting a resume may change: run on further
    auto j = read_json_file(cfg_path);
    check(j.contains("model") && j.contains("train"), cfg_path + ": needs 'model' and 'train' to resume");
    s.model_config = evaluator_config_from_json(j["model"], cfg_path);
    s.train_config = train_config_from_json(j["train"], cfg_path);
    s.train_config.steps = steps;
    const auto model_path = (out / "model.safetensors").string();
    s.vocab = vocabulary_from_metadata(io::load_safetensors(model_path).metadata, model_path);
    s.model = EvaluatorNet(s.model_config);
    s.adam = std::make_unique<AdamW>(*s.model, kEvaluatorAdamW);
    auto saved = run.resume(*s.adam);
    s.step = saved.step;
    load_net_tensors(s.model, saved.weights, run.state_path());
    return s;
  }
  std::vector<std::string> all;
  for (const auto& c : train.captions) all.insert(all.end(), c.begin(), c.end());
  s.vocab = Vocabulary::from_captions(all);
  mcfg.vocab = s.vocab.size();
  s.model_config = mcfg;
  s.train_config = tcfg;
  torch::manual_seed(tcfg.seed);  // initial weights depend on the seed only
  s.model = EvaluatorNet(mcfg);
  auto [mean, std] = feature_statistics(train);
  {
    torch::NoGradGuard ng;
    s.model->motion_mean.copy_(mean);
    s.model->motion_std.copy_(std);
  }
  s.adam = std::make_unique<AdamW>(*s.model, kEvaluatorAdamW);
  return s;
}

// One contrastive step's batch: B distinct sequences (a partial Fisher-Yates over the indices),
// a random paraphrase each, and the pairs whose caption another sequence shares (false negatives).
struct PairBatch {
  std::vector<torch::Tensor> frames;
  std::vector<std::string> text;
  torch::Tensor false_negatives;  // [B, B] bool
};

PairBatch draw_pairs(const Split& train, int B, std::mt19937_64& rng) {
  PairBatch p;
  std::vector<size_t> pick(train.size());
  std::iota(pick.begin(), pick.end(), size_t{0});
  for (int i = 0; i < B; ++i) {
    const auto u = static_cast<size_t>(i);
    std::swap(pick[u], pick[std::uniform_int_distribution<size_t>(u, pick.size() - 1)(rng)]);
    p.frames.push_back(train.frames[pick[u]]);
    const auto& cs = train.captions[pick[u]];
    p.text.push_back(cs[std::uniform_int_distribution<size_t>(0, cs.size() - 1)(rng)]);
  }
  p.false_negatives = torch::zeros({B, B}, torch::kBool);
  for (int i = 0; i < B; ++i)
    for (int k = 0; k < B; ++k) {
      const auto& cs = train.captions[pick[static_cast<size_t>(k)]];
      if (i != k && std::find(cs.begin(), cs.end(), p.text[static_cast<size_t>(i)]) != cs.end())
        p.false_negatives[i][k] = true;
    }
  return p;
}

// "(n of m val caption words unknown)": how much of the validation text the vocabulary covers.
std::string unknown_words(const Vocabulary& vocab, const Split& val, const std::string& val_name) {
  size_t unknown = 0, words = 0;
  for (const auto& cs : val.captions)
    for (const auto& c : cs)
      for (const auto& w : caption_words(c)) {
        ++words;
        unknown += vocab.id(w) == Vocabulary::kUnk;
      }
  return "(" + std::to_string(unknown) + " of " + std::to_string(words) + " " + val_name + " caption words unknown)";
}

// One optimisation step: the step's batch of distinct sequences (seeded by train::step_seed),
// symmetric InfoNCE, backward, clipping and AdamW at the scheduled lr. Returns the loss, the
// batch's text-to-motion top-1 and the lr.
struct ContrastiveStep {
  double loss = 0, top1 = 0, lr = 0;
};
// On several ranks every rank draws the whole batch (tc.batch, the job's) from the step's seed
// and embeds its shard; the embeddings are gathered so that every rank scores the whole batch's
// [B, B] logits with its own shard's rows and columns differentiable. The gradients summed over
// the ranks are then those of one process with the whole batch.
ContrastiveStep contrastive_step(EvaluatorNet& model, AdamW& adam, const Vocabulary& vocab, const Split& train,
                                 const EvaluatorTrainConfig& tc, dist::Communicator& comm, int64_t step) {
  const uint64_t seed = train::step_seed(tc.seed, step, kStepSalt);
  torch::manual_seed(seed);
  std::mt19937_64 rng(seed);
  auto pairs = draw_pairs(train, tc.batch, rng);
  const auto mine = dist::shard(tc.batch, comm);
  train::seed_rank_draws(seed, comm);
  std::vector<std::string> text(pairs.text.begin() + mine.begin, pairs.text.begin() + mine.end);
  std::vector<torch::Tensor> frames(pairs.frames.begin() + mine.begin, pairs.frames.begin() + mine.end);
  auto tb = make_text_batch(vocab, text);
  auto mb = make_motion_batch(model, frames);
  auto t = model->text->forward(tb.ids, tb.lengths);  // [b, D]
  auto m = model->motion->forward(mb.x, mb.lengths);  // [b, D]
  if (comm.world_size() > 1) {
    auto whole = [&](const torch::Tensor& local) {
      auto parts = comm.all_gather(local.detach());
      parts[static_cast<size_t>(comm.rank())] = local;
      return torch::cat(parts);  // [B, D]
    };
    t = whole(t);
    m = whole(m);
  }
  // Unit vectors: ||t - m||^2 = 2 - 2 t.m, so these logits are InfoNCE on negative squared
  // Euclidean distances (up to a constant), the distance R-Precision and MM-Dist rank by.
  auto logits = torch::matmul(t, m.t()) / tc.temperature;  // [B, B]
  auto loss = info_nce(logits, pairs.false_negatives);
  ContrastiveStep r;
  r.loss = loss.item<double>();
  train::check_loss_terms("eval train-evaluator", step + 1, {{"contrastive", r.loss}});
  model->zero_grad();
  loss.backward();
  dist::sum_gradients(comm, *model);
  if (tc.clip > 0) torch::nn::utils::clip_grad_norm_(model->parameters(), tc.clip);
  r.lr = warmup_cosine_lr(tc.lr, tc.warmup, tc.steps, tc.min_lr_ratio, step);
  adam.step(r.lr, tc.weight_decay);
  r.top1 =
      (logits.detach().argmax(1) == torch::arange(tc.batch, torch::kLong)).to(torch::kFloat64).mean().item<double>();
  return r;
}

}  // namespace

EvaluatorTrainResult train_evaluator(EvaluatorConfig mcfg, EvaluatorTrainConfig tcfg,
                                     const EvaluatorTrainOptions& opt) {
  check(!opt.data_dir.empty() && !opt.out_dir.empty(), "eval train-evaluator: give --data DIR and --out DIR");
  train::Run run("eval train-evaluator", opt.out_dir, opt.resume, "choose another --out", opt.comm);
  run.hook = opt.on_checkpoint;
  auto& comm = run.comm();
  std::ostream& log = run.log_stream(opt.log ? *opt.log : std::cerr);
  tcfg.batch *= static_cast<int>(comm.world_size());  // the job's batch; a resume reads it from the folder
  auto dataset = data::Dataset::open(opt.data_dir, objects::dataset_object_names(opt.data_dir));
  log << "eval train-evaluator: loading '" << opt.data_dir << "'\n";
  auto train = load_split(dataset, "train", opt.workers);
  const std::string val_name = dataset.split("val").empty() ? "test" : "val";
  auto val = load_split(dataset, val_name, opt.workers);
  auto s = start_run(run, mcfg, tcfg, train);
  auto& model = s.model;
  const auto& tc = s.train_config;
  check(tc.batch % comm.world_size() == 0,
        "eval train-evaluator: the run's batch of " + std::to_string(tc.batch) + " does not split evenly over " +
            std::to_string(comm.world_size()) + " processes; use a number of processes that divides it");
  run.synchronize(*model, *s.adam);
  if (run.resuming()) log << "eval train-evaluator: resuming at step " << s.step << " of " << tc.steps << "\n";
  check(tc.batch >= 2 && static_cast<size_t>(tc.batch) <= train.size(),
        "eval train-evaluator: --batch " + std::to_string(tc.batch) + " needs between 2 and " +
            std::to_string(train.size()) + " (the training sequences); contrastive batches hold distinct sequences");
  int64_t params = 0;
  for (const auto& p : model->parameters()) params += p.numel();
  log << "eval train-evaluator: " << train.size() << " training sequences, " << val.size() << " " << val_name
      << " sequences, vocabulary " << s.vocab.size() << " words " << unknown_words(s.vocab, val, val_name) << ", "
      << params << " parameters\n";

  // Validation: the first caption of each sequence, fixed order.
  std::vector<std::string> val_text;
  for (const auto& cs : val.captions) val_text.push_back(cs.front());
  const auto val_order = validation_order(val.size());
  auto validate = [&](int64_t step) {
    Evaluator ev(s.model_config, s.vocab, model);  // shares the weights; eval mode for the pass
    auto v = score_pairs(ev.embed_texts(val_text), ev.embed_motions(val.frames), val_order);
    model->train();
    if (v.batches == 0) {
      log << "\neval train-evaluator: step " << step << ": the " << val_name << " split has " << val.size()
          << " sequences, fewer than one batch of 32; R-Precision is not scored\n";
      return v;
    }
    run.add(v.to_json(step));
    log << "\neval train-evaluator: step " << step << " " << val_name << " R-Precision top-1 " << v.top[0] << " top-2 "
        << v.top[1] << " top-3 " << v.top[2] << ", MM-Dist " << v.mm_dist << " (" << v.batches << " batches of 32)\n";
    return v;
  };

  EvaluatorTrainResult result;
  result.split = val_name;
  if (s.step >= tc.steps) {
    log << "eval train-evaluator: already at step " << s.step << "; validating only\n";
    result.steps = s.step;
    result.validation = validate(s.step);
    return result;
  }
  model->train();
  Progress progress("eval train-evaluator", tc.steps - s.step, "steps", &log);
  double acc_loss = 0, acc_top1 = 0;
  int acc_n = 0;
  bool first_interval = true;
  auto t_last = std::chrono::steady_clock::now();
  for (int64_t step = s.step; step < tc.steps; ++step) {
    const auto [lv, top1, lr] = contrastive_step(model, *s.adam, s.vocab, train, tc, comm, step);
    acc_loss += lv;
    acc_top1 += top1;
    ++acc_n;
    const int64_t done = step + 1;
    std::ostringstream status;
    status.precision(4);
    status << "step " << done << " loss " << lv << " lr " << lr;
    if (train::due(done, tc.log_every, tc.steps)) {
      const auto now = std::chrono::steady_clock::now();
      const double rate = acc_n / std::max(std::chrono::duration<double>(now - t_last).count(), 1e-9);
      t_last = now;
      run.add({{"step", done},
               {"lr", lr},
               {"loss", acc_loss / acc_n},
               {"batch_top1", acc_top1 / acc_n},
               {"steps_per_s", rate}});
      if (first_interval) result.first_loss = acc_loss / acc_n;
      first_interval = false;
      result.last_loss = acc_loss / acc_n;
      status.str("");
      status << "step " << done << " loss " << acc_loss / acc_n << " batch top-1 " << acc_top1 / acc_n << " lr " << lr
             << " " << rate << " steps/s";
      acc_loss = acc_top1 = 0;
      acc_n = 0;
    }
    progress.advance(1, status.str());
    if (train::due(done, tc.val_every, tc.steps) && run.main()) result.validation = validate(done);
    const bool stopping = opt.stop_after > 0 && done - s.step >= opt.stop_after;
    if ((train::due(done, tc.save_every, tc.steps) || stopping) && run.main()) {
      Evaluator(s.model_config, s.vocab, model)
          .save(opt.out_dir, {{"step", std::to_string(done)}, {"data", opt.data_dir}}, to_json(tc));
      model->train();
      run.checkpoint(done, *s.adam, net_tensors(model), {}, log);
    }
    result.steps = done;
    if (stopping) {
      log << "\neval train-evaluator: stopped after " << opt.stop_after << " steps at step " << done
          << " (continue with --resume)\n";
      return result;
    }
  }
  progress.finish();
  if (acc_n > 0 && first_interval) result.first_loss = result.last_loss = acc_loss / acc_n;
  return result;
}

}  // namespace hoi::eval
