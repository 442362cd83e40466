#include "hoi/tasks/trainer.h"

#include <torch/torch.h>

#include <algorithm>
#include <array>
#include <chrono>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <memory>
#include <optional>
#include <sstream>

#include "hoi/core/adamw.h"
#include "hoi/core/error.h"
#include "hoi/core/files.h"
#include "hoi/core/hoi_tokens.h"
#include "hoi/core/progress.h"
#include "hoi/eval/evaluator.h"
#include "hoi/eval/metrics.h"
#include "hoi/lm/hf_checkpoint.h"
#include "hoi/lm/t5_config.h"
#include "hoi/lm/text_tokenizer.h"
#include "hoi/objects/library.h"
#include "hoi/tasks/hoigpt.h"
#include "hoi/tasks/templates.h"
#include "hoi/tokenizer/tokenizer.h"
#include "hoi/train/run.h"

namespace hoi::tasks {

namespace fs = std::filesystem;

// ---- options --------------------------------------------------------------------------------

namespace {

std::string number_text(double v) {
  std::ostringstream s;
  s << v;
  return s.str();
}

}  // namespace

void LmTrainOptions::validate() const {
  const std::string p = "lm train: ";
  check(stage == "pretrain" || stage == "instruct", p + "--stage must be pretrain or instruct (got '" + stage + "')");
  auto at_least = [&](int64_t v, int64_t min, const std::string& flag, const std::string& what) {
    check(v >= min, p + flag + " must be " + what + " (got " + std::to_string(v) + ")");
  };
  at_least(steps, 1, "--steps", "at least 1");
  at_least(batch, 1, "--batch", "at least 1 example");
  at_least(warmup, 0, "--warmup", "0 (none) or a number of steps");
  at_least(log_every, 1, "--log-every", "at least 1 step");
  at_least(val_every, 1, "--val-every", "at least 1 step");
  at_least(save_every, 1, "--save-every", "at least 1 step");
  at_least(val_examples, 0, "--val-examples", "0 (no validation losses) or a number of examples per kind");
  at_least(val_rprecision, 0, "--val-rprecision", "0 (off) or a number of sequences");
  at_least(stop_after, 0, "--stop-after", "0 (run to the end) or a number of steps");
  check(std::isfinite(lr) && lr > 0, p + "--lr must be a positive learning rate (got " + number_text(lr) + ")");
  check(min_lr_ratio >= 0 && min_lr_ratio <= 1,
        p + "--min-lr-ratio must be between 0 and 1, a share of --lr (got " + number_text(min_lr_ratio) + ")");
  check(std::isfinite(clip) && clip >= 0, p + "--clip must be 0 (off) or a positive gradient norm (got " + number_text(clip) + ")");
  check(std::isfinite(weight_decay) && weight_decay >= 0,
        p + "--weight-decay must be 0 (off) or positive (got " + number_text(weight_decay) + ")");
  check(examples.length_prob >= 0 && examples.length_prob <= 1,
        p + "--length-prob must be between 0 and 1 (got " + number_text(examples.length_prob) + ")");
  examples.spans.validate();
  double total = 0;
  for (const auto& [kind, w] : mixture.weights) {
    check(std::isfinite(w) && w >= 0, p + "--mixture weight of " + kind_name(kind) + " must be 0 or positive (got " +
                                          number_text(w) + ")");
    total += w;
  }
  check(mixture.weights.empty() || total > 0, p + "--mixture gives every kind weight 0; give one a positive weight");
}

Mixture LmTrainOptions::resolved_mixture() const {
  if (!mixture.weights.empty()) return mixture;
  return stage == "pretrain" ? Mixture::pretrain() : Mixture::instruct();
}

nlohmann::json LmTrainOptions::to_json() const {
  return {{"stage", stage},
          {"steps", steps},
          {"batch", batch},
          {"lr", lr},
          {"warmup", warmup},
          {"min_lr_ratio", min_lr_ratio},
          {"clip", clip},
          {"weight_decay", weight_decay},
          {"seed", seed},
          {"mixture", nlohmann::json::parse(resolved_mixture().to_json_text())},
          {"examples",
           {{"held_out_templates", examples.held_out_templates},
            {"length_prob", examples.length_prob},
            {"noise_density", examples.spans.noise_density},
            {"mean_span", examples.spans.mean_span}}},
          {"log_every", log_every},
          {"val_every", val_every},
          {"save_every", save_every},
          {"val_examples", val_examples},
          {"val_rprecision", val_rprecision},
          {"evaluator", evaluator}};
}

LmTrainOptions LmTrainOptions::from_json(const nlohmann::json& j, const std::string& source) {
  check(j.is_object(), source + ": the LM training options must be a JSON object");
  LmTrainOptions o;
  auto integer = [&](const nlohmann::json& v, const std::string& k, int64_t& field) {
    check(v.is_number_integer(), source + ": '" + k + "' must be an integer");
    field = v.get<int64_t>();
  };
  auto number = [&](const nlohmann::json& v, const std::string& k, double& field) {
    check(v.is_number(), source + ": '" + k + "' must be a number");
    field = v.get<double>();
  };
  for (auto it = j.begin(); it != j.end(); ++it) {
    const auto& k = it.key();
    const auto& v = *it;
    if (k == "stage" || k == "evaluator") {
      check(v.is_string(), source + ": '" + k + "' must be a string");
      (k == "stage" ? o.stage : o.evaluator) = v.get<std::string>();
    } else if (k == "steps") integer(v, k, o.steps);
    else if (k == "batch") integer(v, k, o.batch);
    else if (k == "warmup") integer(v, k, o.warmup);
    else if (k == "log_every") integer(v, k, o.log_every);
    else if (k == "val_every") integer(v, k, o.val_every);
    else if (k == "save_every") integer(v, k, o.save_every);
    else if (k == "val_examples") integer(v, k, o.val_examples);
    else if (k == "val_rprecision") integer(v, k, o.val_rprecision);
    else if (k == "lr") number(v, k, o.lr);
    else if (k == "min_lr_ratio") number(v, k, o.min_lr_ratio);
    else if (k == "clip") number(v, k, o.clip);
    else if (k == "weight_decay") number(v, k, o.weight_decay);
    else if (k == "seed") {
      check(v.is_number_unsigned(), source + ": 'seed' must be a non-negative integer");
      o.seed = v.get<uint64_t>();
    } else if (k == "mixture") {
      check(v.is_object(), source + ": 'mixture' must be an object of kind weights, e.g. {\"t2hoi\": 0.5, \"hoi2t\": 0.5}");
      o.mixture = Mixture::from_json_text(v.dump(), source + ": 'mixture'");
    } else if (k == "examples") {
      check(v.is_object(), source + ": 'examples' must be an object");
      for (auto e = v.begin(); e != v.end(); ++e) {
        const std::string ek = "examples." + e.key();
        if (e.key() == "held_out_templates") {
          check(e->is_boolean(), source + ": '" + ek + "' must be true or false");
          o.examples.held_out_templates = e->get<bool>();
        } else if (e.key() == "length_prob") number(*e, ek, o.examples.length_prob);
        else if (e.key() == "noise_density") number(*e, ek, o.examples.spans.noise_density);
        else if (e.key() == "mean_span") number(*e, ek, o.examples.spans.mean_span);
        else throw Error(source + ": unknown key '" + ek + "' (held_out_templates, length_prob, noise_density, mean_span)");
      }
    } else {
      throw Error(source + ": unknown LM training key '" + k + "'");
    }
  }
  try {
    o.validate();
  } catch (const Error& e) {
    throw Error(source + ": " + e.what());
  }
  return o;
}

// ---- the model folder -----------------------------------------------------------------------

namespace {

nlohmann::json read_json(const std::string& path) {
  try {
    return nlohmann::json::parse(hoi::read_file(path));
  } catch (const nlohmann::json::exception& e) {
    throw Error(path + ": not valid JSON (" + e.what() + ")");
  }
}

bool is_hoigpt_folder(const fs::path& dir) {
  const auto cfg = dir / "config.json";
  if (!fs::exists(cfg)) return false;
  auto j = nlohmann::json::parse(hoi::read_file(cfg.string()), nullptr, false);
  return j.is_object() && j.value("format", std::string()) == "hoigpt-model-1";
}

// `dir` relative to a model folder's config.json entry `key` (default `key` itself).
fs::path part_of(const fs::path& folder, const nlohmann::json& config, const std::string& key) {
  fs::path p = config.value(key, key);
  return p.is_absolute() ? p : folder / p;
}

// Every HOI token for the code counts is in `text`, or an error naming `where` and the fix.
void check_hoi_tokens(const lm::TextTokenizer& text, int64_t hand_codes, int64_t object_codes, const std::string& where) {
  for (const auto& t : hoi_token_names(hand_codes, object_codes))
    check(text.token_id(t).has_value(),
          where + ": the text tokenizer has no '" + t + "' token, but the corpus has " + std::to_string(hand_codes) +
              " hand and " + std::to_string(object_codes) + " object codes; start from an LM trained on a corpus of "
              "the same tokenizer, or from a preset or a Hugging Face folder");
}

// The lines the SentencePiece model learns from: every training caption, and every template with
// its placeholders blanked (their words are in every prompt).
std::string spm_training_text(const TaskCorpus& train, const PromptTemplates& templates) {
  std::string s;
  for (const auto& seq : train.sequences)
    for (const auto& c : seq.info.captions) s += c + "\n";
  for (const auto& list : PromptTemplates::list_names())
    for (const auto& t : templates.all(list)) {
      std::string line;
      bool in_slot = false;
      for (char ch : t) {
        if (ch == '{') in_slot = true;
        if (!in_slot) line += ch;
        if (ch == '}') {
          in_slot = false;
          line += ' ';
        }
      }
      s += line + "\n";
    }
  return s;
}

}  // namespace

void prepare_model_folder(const std::string& out, const std::string& tokenizer_dir, const std::string& lm_start,
                          const TaskCorpus& train, int spm_vocab, uint64_t seed) {
  const std::string p = "lm prepare: ";
  check(!out.empty(), p + "give the model folder to create (--out DIR)");
  check(!fs::exists(out), p + "'" + out + "' already exists; choose another --out, or delete it to start over");
  check(train.size() > 0, p + "the training corpus is empty; build it from a dataset split that holds sequences");
  check(train.hand_codes > 0 && train.object_codes > 0,
        p + "the training corpus has no code counts (hand " + std::to_string(train.hand_codes) + ", object " +
            std::to_string(train.object_codes) + "); rebuild it with the tokenizer");
  const auto tok_config = tokenizer::load_config(tokenizer_dir);
  check(fs::exists(fs::path(tokenizer_dir) / "model.safetensors"),
        p + "tokenizer folder '" + tokenizer_dir + "' has no model.safetensors; pass a trained tokenizer folder");
  check(tok_config.model.hand_codes == train.hand_codes && tok_config.model.object_codes == train.object_codes,
        p + "tokenizer '" + tokenizer_dir + "' has " + std::to_string(tok_config.model.hand_codes) + " hand and " +
            std::to_string(tok_config.model.object_codes) + " object codes, the corpus " +
            std::to_string(train.hand_codes) + " and " + std::to_string(train.object_codes) +
            "; pass the tokenizer the corpus was encoded with");

  // Assembled beside `out`, renamed into place at the end; a failure removes the partial folder.
  fs::path final_dir(out);
  if (final_dir.filename().empty()) final_dir = final_dir.parent_path();
  const fs::path dir = final_dir.string() + ".partial";
  fs::remove_all(dir);
  try {
    fs::create_directories(dir / "tokenizer");
    // The files Tokenizer::load reads; a tokenizer's own training state and logs stay behind.
    for (const char* f : {"config.json", "model.safetensors"})
      fs::copy_file(fs::path(tokenizer_dir) / f, dir / "tokenizer" / f);
    const fs::path lm_dir = dir / "lm";
    const auto hoi_tokens =
        lm::TextTokenizer::hoi_tokens(static_cast<int>(train.hand_codes), static_cast<int>(train.object_codes));

    PromptTemplates templates = PromptTemplates::builtin();
    nlohmann::json extra{{"corpus_search_sweeps", train.search_sweeps}, {"lm_start", lm_start}, {"steps", 0}};
    const auto presets = lm::t5_preset_names();
    const fs::path start(lm_start);
    if (std::find(presets.begin(), presets.end(), lm_start) != presets.end()) {
      const auto text_path = dir / "spm_input.txt";
      hoi::write_file_atomic(text_path.string(), spm_training_text(train, templates));
      lm::train_sentencepiece(text_path.string(), spm_vocab, lm_dir.string(), 100, seed);
      fs::remove(text_path);
      auto text = lm::TextTokenizer::load(lm_dir.string());
      text.add_tokens(hoi_tokens);
      auto config = lm::t5_preset(lm_start);
      config.vocab_size = text.size();
      lm::T5Model model(config);
      model->reset_parameters(seed);
      // Hugging Face's N(0, 1) lm_head makes the first logits ~sqrt(D) wide (a first loss near 60
      // for `small`); from scratch it starts at N(0, 1/D), logits of unit scale, a loss near ln V.
      if (model->lm_head) {
        torch::NoGradGuard no_grad;
        model->lm_head->weight.mul_(1.0 / std::sqrt(static_cast<double>(config.d_model)));
      }
      lm::save_t5(*model, lm_dir.string());
      text.save(lm_dir.string());
    } else if (is_hoigpt_folder(start)) {
      const auto config = read_json((start / "config.json").string());
      const fs::path source_lm = part_of(start, config, "lm");
      auto text = lm::TextTokenizer::load(source_lm.string());
      check_hoi_tokens(text, train.hand_codes, train.object_codes, source_lm.string());
      const auto lm_config = lm::load_t5_config(source_lm.string());
      check(lm_config.vocab_size >= text.size(),
            p + "'" + source_lm.string() + "' has a vocabulary of " + std::to_string(lm_config.vocab_size) +
                " rows for a text tokenizer of " + std::to_string(text.size()) + " tokens; the folder is damaged");
      fs::copy(source_lm, lm_dir, fs::copy_options::recursive);
      if (fs::exists(start / "templates.json")) templates = PromptTemplates::load((start / "templates.json").string());
      if (config.contains("stage")) extra["lm_start_stage"] = config["stage"];
    } else if (fs::exists(start / "spiece.model")) {
      auto text = lm::TextTokenizer::load(start.string());
      text.add_tokens(hoi_tokens);
      auto model = lm::load_t5(start.string());
      // Hugging Face checkpoints keep spare rows (flan-t5: 32128 for 32100 tokens); grow only when needed.
      if (text.size() > model->config().vocab_size) model->resize_vocab(text.size());
      lm::save_t5(*model, lm_dir.string());
      text.save(lm_dir.string());
    } else {
      std::string names;
      for (const auto& n : presets) names += (names.empty() ? "" : ", ") + n;
      throw Error(p + "--lm '" + lm_start + "' is neither a preset (" + names +
                  "), a Hugging Face T5 folder with spiece.model, nor a hoigpt model folder (config.json of format "
                  "hoigpt-model-1)");
    }
    HoiGpt::write_config(dir.string(), templates, extra);
  } catch (...) {
    std::error_code ec;
    fs::remove_all(dir, ec);
    throw;
  }
  fs::rename(dir, final_dir);
}

// ---- the training loop ----------------------------------------------------------------------

namespace {

// β = (0.9, 0.999); weight decay on weight matrices only, not on the RMS-norm scales.
const AdamWOptions kLmAdamW{0.9, 0.999, 1e-8, true};

// Every step draws from its own seed, so a resumed run sees the examples and dropout masks the
// uninterrupted run would have.
constexpr uint64_t kStepSalt = 41;  // train::step_seed's salt of the LM's batches
// The fixed validation examples of a kind.
uint64_t validation_seed(uint64_t seed, ExampleKind kind) {
  return seed * 1000003ull + 900001ull + static_cast<uint64_t>(kind) * 7919ull;
}

// A padded batch of examples.
struct Batch {
  torch::Tensor ids;     // [B, Ts] inputs, pad 0
  torch::Tensor mask;    // [B, Ts] 1 = token
  torch::Tensor labels;  // [B, Td] targets, -100 on padding
  int64_t tokens = 0;    // input and target tokens, padding not counted
};

Batch make_batch(const std::vector<const Example*>& examples, torch::Device device) {
  const int64_t B = static_cast<int64_t>(examples.size());
  size_t ts = 1, td = 1;
  for (const auto* e : examples) {
    ts = std::max(ts, e->input.size());
    td = std::max(td, e->target.size());
  }
  auto ids = torch::zeros({B, static_cast<int64_t>(ts)}, torch::kLong);
  auto mask = torch::zeros({B, static_cast<int64_t>(ts)}, torch::kLong);
  auto labels = torch::full({B, static_cast<int64_t>(td)}, -100, torch::kLong);
  auto ia = ids.accessor<int64_t, 2>(), ma = mask.accessor<int64_t, 2>(), la = labels.accessor<int64_t, 2>();
  Batch b;
  for (int64_t r = 0; r < B; ++r) {
    const auto& e = *examples[static_cast<size_t>(r)];
    for (size_t i = 0; i < e.input.size(); ++i) {
      ia[r][static_cast<int64_t>(i)] = e.input[i];
      ma[r][static_cast<int64_t>(i)] = 1;
    }
    for (size_t i = 0; i < e.target.size(); ++i) la[r][static_cast<int64_t>(i)] = e.target[i];
    b.tokens += static_cast<int64_t>(e.input.size() + e.target.size());
  }
  b.ids = ids.to(device);
  b.mask = mask.to(device);
  b.labels = labels.to(device);
  return b;
}

// Teacher-forced cross-entropy: the batch's token mean (what is optimised) and each example's
// summed token loss and target token count [B] (CPU float64), for the per-kind losses.
struct BatchLoss {
  torch::Tensor loss;
  torch::Tensor sums, counts;
};

BatchLoss batch_loss(lm::T5ModelImpl& model, const Batch& b) {
  const auto& c = model.config();
  auto logits = model.forward(b.ids, b.mask, lm::shift_right(b.labels, c.decoder_start_token_id, c.pad_token_id));  // [B, Td, V]
  namespace F = torch::nn::functional;
  auto per_token = F::cross_entropy(logits.reshape({-1, logits.size(-1)}), b.labels.reshape({-1}),
                                    F::CrossEntropyFuncOptions().ignore_index(-100).reduction(torch::kNone))
                       .reshape(b.labels.sizes());  // [B, Td], 0 on padding
  auto valid = (b.labels != -100).to(torch::kFloat);
  BatchLoss out;
  out.loss = per_token.sum() / valid.sum();
  out.sums = per_token.detach().sum(1).to(torch::kCPU, torch::kDouble);
  out.counts = valid.sum(1).to(torch::kCPU, torch::kDouble);
  return out;
}

// Token-mean loss per example kind, accumulated over batches.
struct KindLosses {
  std::array<double, kExampleKinds> sum{}, count{};
  void add(const BatchLoss& l, const std::vector<ExampleKind>& kinds) {
    auto s = l.sums.accessor<double, 1>(), n = l.counts.accessor<double, 1>();
    for (size_t i = 0; i < kinds.size(); ++i) {
      sum[static_cast<size_t>(kinds[i])] += s[static_cast<int64_t>(i)];
      count[static_cast<size_t>(kinds[i])] += n[static_cast<int64_t>(i)];
    }
  }
  bool has(ExampleKind k) const { return count[static_cast<size_t>(k)] > 0; }
  double mean(ExampleKind k) const { return sum[static_cast<size_t>(k)] / count[static_cast<size_t>(k)]; }
};

// "--min-lr-ratio" for the options key "min_lr_ratio".
std::string flag_of(const std::string& key) {
  std::string f = "--" + key;
  std::replace(f.begin(), f.end(), '_', '-');
  return f;
}

// A resumed run must draw what the first run drew: the stage, batch and seed must match; other
// changes of the schedule or the examples are allowed and reported.
void check_resume_options(const nlohmann::json& saved, const nlohmann::json& now, const std::string& source,
                          std::ostream& log) {
  for (const char* key : {"stage", "batch", "seed"}) {
    check(saved.contains(key), source + ": metadata 'options' lacks '" + key + "'; the run cannot be resumed exactly");
    const auto was = saved[key].is_string() ? saved[key].get<std::string>() : saved[key].dump();
    const auto is = now[key].is_string() ? now[key].get<std::string>() : now[key].dump();
    check(was == is, "lm train --resume: the run was started with " + flag_of(key) + " " + was + ", not " + is + "; pass " +
                         flag_of(key) + " " + was + " to continue it, or start a new run in another folder");
  }
  // What a resume is expected to change: how far the run goes, how often it logs, saves and validates.
  static const std::vector<std::string> expected = {"steps", "log_every", "val_every", "save_every",
                                                    "val_examples", "val_rprecision", "evaluator"};
  auto report = [&](const std::string& key, const nlohmann::json& was, const nlohmann::json& is) {
    if (was == is) return;
    log << "lm train --resume: " << flag_of(key) << " changed from " << (was.is_null() ? std::string("(unset)") : was.dump())
        << " to " << is.dump() << "; the run goes on with the new value and no longer matches an uninterrupted one\n";
  };
  for (auto it = now.begin(); it != now.end(); ++it) {
    if (std::find(expected.begin(), expected.end(), it.key()) != expected.end()) continue;
    const auto was = saved.contains(it.key()) ? saved[it.key()] : nlohmann::json();
    if (it->is_object() && it.key() == "examples") {  // one flag per field
      for (auto e = it->begin(); e != it->end(); ++e)
        report(e.key(), was.is_object() && was.contains(e.key()) ? was[e.key()] : nlohmann::json(), *e);
    } else {
      report(it.key(), was, *it);
    }
  }
}

// config.json with the stage and step reached; the keys prepare_model_folder wrote are kept.
void write_model_config(const fs::path& out, const PromptTemplates& templates, const std::string& stage, int64_t step) {
  nlohmann::json extra = nlohmann::json::object();
  const auto path = out / "config.json";
  if (fs::exists(path)) {
    auto j = read_json(path.string());
    if (j.is_object())
      for (auto it = j.begin(); it != j.end(); ++it)
        if (it.key() != "format" && it.key() != "tokenizer" && it.key() != "lm") extra[it.key()] = *it;
  }
  extra["stage"] = stage;
  extra["steps"] = step;
  HoiGpt::write_config(out.string(), templates, extra);
}

}  // namespace

namespace {

// Refuses what cannot train, naming the fix: an unprepared folder, a corpus that another
// tokenizer's weights encoded, empty corpora, and corpora of different code counts.
void check_inputs(const fs::path& out, const TaskCorpus& train, const TaskCorpus& val, const LmTrainOptions& o) {
  const fs::path lm_dir = out / "lm";
  check(fs::exists(lm_dir / "config.json") && fs::exists(lm_dir / "spiece.model"),
        "lm train: '" + out.string() + "' is not a prepared model folder (no lm/config.json and lm/spiece.model); "
        "prepare it from a tokenizer and an LM start (a preset, a Hugging Face T5 folder or a stage-1 model folder) "
        "first");
  // The corpus must come from the tokenizer the model folder holds (a later fine-tune of the
  // tokenizer folder given on the command line changes every code).
  if (!train.tokenizer_digest.empty() && fs::exists(out / "tokenizer" / "model.safetensors"))
    check(train.tokenizer_digest == tokenizer_digest((out / "tokenizer").string()),
          "lm train: the corpus was encoded by other tokenizer weights than " + (out / "tokenizer").string() +
              " (the model's own copy); pass --tokenizer " + (out / "tokenizer").string());
  check(train.size() > 0, "lm train: the training corpus is empty (0 sequences); build it from a dataset split that "
                          "holds sequences");
  check(train.hand_codes > 0 && train.object_codes > 0,
        "lm train: the training corpus has no code counts; rebuild it with the tokenizer");
  const bool need_val = o.val_examples > 0 || (!o.evaluator.empty() && o.val_rprecision > 0);
  check(!need_val || val.size() > 0, "lm train: the validation corpus is empty (0 sequences); build it from a split "
                                     "that holds sequences, or pass --val-examples 0 and --val-rprecision 0");
  check(val.size() == 0 || (val.hand_codes == train.hand_codes && val.object_codes == train.object_codes),
        "lm train: the validation corpus has " + std::to_string(val.hand_codes) + " hand and " +
            std::to_string(val.object_codes) + " object codes, the training corpus " + std::to_string(train.hand_codes) +
            " and " + std::to_string(train.object_codes) + "; encode both with the same tokenizer");
}

// The text tokenizer, templates and example maker of a prepared folder; {object} is filled as
// inference fills it (HoiGpt::from_parts): with the captions' names of the objects.
struct Prompting {
  std::shared_ptr<lm::TextTokenizer> text;
  PromptTemplates templates;
  std::unique_ptr<ExampleMaker> maker;
};

Prompting load_prompting(const fs::path& out, const TaskCorpus& train, const LmTrainOptions& o) {
  Prompting p;
  const fs::path lm_dir = out / "lm";
  p.text = std::make_shared<lm::TextTokenizer>(lm::TextTokenizer::load(lm_dir.string()));
  check_hoi_tokens(*p.text, train.hand_codes, train.object_codes, lm_dir.string());
  p.templates = fs::exists(out / "templates.json") ? PromptTemplates::load((out / "templates.json").string())
                                                   : PromptTemplates::builtin();
  p.maker = std::make_unique<ExampleMaker>(*p.text, p.templates, o.examples, train.hand_codes, train.object_codes);
  std::map<std::string, std::string> display;
  for (const auto& n : object_names(objects::ObjectLibrary())) display[n.name] = n.display;
  p.maker->set_display_names(std::move(display));
  return p;
}

// A resume: the moments from train_state and the weights of the same step (its own copy, not
// lm/'s, which a stop may have left a step ahead), after checking that the run's options allow an
// exact continuation. Returns the step.
int64_t resume_state(train::Run& run, lm::T5ModelImpl& model, AdamW& adam, const nlohmann::json& options,
                     const std::string& lm_dir, std::ostream& log) {
  const auto state_path = run.state_path();
  auto saved = run.resume(adam);
  auto it = saved.metadata.find("options");
  check(it != saved.metadata.end(), state_path + ": metadata 'options' is missing; the run cannot be resumed exactly");
  auto saved_options = nlohmann::json::parse(it->second, nullptr, false);
  check(saved_options.is_object(), state_path + ": metadata 'options' is not a JSON object; the run cannot be resumed");
  check_resume_options(saved_options, options, state_path, log);
  torch::NoGradGuard ng;
  for (auto& p : model.named_parameters()) {
    auto w = saved.weights.find(p.key());
    check(w != saved.weights.end(),
          state_path + ": weight copy 'model." + p.key() + "' is missing; the run cannot be resumed exactly");
    check(w->second.sizes() == p.value().sizes(),
          state_path + ": weight copy 'model." + p.key() + "' has the wrong shape for '" + lm_dir +
              "'; the folder and its train state do not belong together");
    p.value().copy_(w->second);
  }
  return saved.step;
}

// Text -> HOI R-Precision through the evaluator on the first `count` validation sequences that
// one stream can hold: generated at their true lengths, decoded, ranked against their captions.
// The evaluator and the folder's HOI tokenizer load up front, so a wrong path fails at once.
class RPrecisionCheck {
 public:
  RPrecisionCheck(const fs::path& out, const TaskCorpus& train, const std::string& evaluator)
      : evaluator_(eval::Evaluator::load(evaluator)),
        tokenizer_(std::make_shared<tokenizer::Tokenizer>(tokenizer::Tokenizer::load((out / "tokenizer").string()))) {
    const auto& mc = tokenizer_->config().model;
    check(mc.hand_codes == train.hand_codes && mc.object_codes == train.object_codes,
          "lm train: '" + (out / "tokenizer").string() + "' has " + std::to_string(mc.hand_codes) + " hand and " +
              std::to_string(mc.object_codes) + " object codes, the corpus " + std::to_string(train.hand_codes) +
              " and " + std::to_string(train.object_codes) + "; the corpus was encoded by another tokenizer");
  }

  void measure(nlohmann::json& j, const std::string& out_dir, const lm::T5Model& model, const Prompting& p,
               const TaskCorpus& val, int64_t count, std::ostream& log) {
    std::vector<const TaskSequence*> seqs;
    for (const auto& s : val.sequences)
      if (static_cast<int64_t>(seqs.size()) < count && s.windows() <= kMaxWindows) seqs.push_back(&s);
    if (seqs.size() < 2) {
      log << "\nlm train: R-Precision needs at least 2 validation sequences of at most " << kMaxWindows
          << " windows (there are " << seqs.size() << "); skipped\n";
      return;
    }
    auto gpt = HoiGpt::from_parts(out_dir, tokenizer_, model, p.text, p.templates);
    std::vector<std::string> captions;
    std::vector<HoiGpt::StreamRequest> requests;
    for (const auto* s : seqs) {
      check(!s->info.captions.empty(), "lm train: validation sequence '" + s->info.id + "' has no caption; every "
                                       "sequence needs one for R-Precision");
      captions.push_back(s->info.captions.front());
      // What `hoigpt generate` asks with the caption and the true length, held to the true window count.
      const double seconds = static_cast<double>(s->info.n_frames) / s->info.fps;
      requests.push_back({gpt.text_prompt(captions.back(), s->info.object, seconds, TaskOptions{}), {s->windows(), {}}});
    }
    const auto streams = gpt.generate_streams(requests, TaskOptions{});
    std::vector<torch::Tensor> frames;
    for (size_t i = 0; i < seqs.size(); ++i)
      frames.push_back(tokenizer_->decode(streams[i].front().cpu(), seqs[i]->info.object, seqs[i]->info.n_frames).frames);
    auto r = eval::r_precision(evaluator_.embed_texts(captions), evaluator_.embed_motions(frames),
                               static_cast<int>(std::min<size_t>(32, seqs.size())), 3);
    j["val_rprecision_top1"] = r.top1;
    j["val_rprecision_top2"] = r.top2;
    j["val_rprecision_top3"] = r.top3;
  }

 private:
  eval::Evaluator evaluator_;
  std::shared_ptr<tokenizer::Tokenizer> tokenizer_;
};

// Fixed validation examples: the validation sequences in turn, each kind from its own seed.
std::vector<Example> validation_examples(const ExampleMaker& maker, const TaskCorpus& val,
                                         const std::vector<ExampleKind>& kinds, const LmTrainOptions& o) {
  std::vector<Example> out;
  if (o.val_examples <= 0) return out;
  for (auto k : kinds) {
    std::mt19937_64 vrng(validation_seed(o.seed, k));
    for (int64_t i = 0; i < o.val_examples; ++i)
      out.push_back(maker.make(k, val.sequences[static_cast<size_t>(i) % val.size()], vrng));
  }
  return out;
}

// val_loss_<kind> for each kind and val_loss, their mean (every kind weighs the same).
void add_validation_losses(nlohmann::json& j, lm::T5ModelImpl& model, const std::vector<Example>& examples,
                           const std::vector<ExampleKind>& kinds, int64_t batch, torch::Device device) {
  torch::NoGradGuard ng;
  KindLosses kl;
  for (size_t from = 0; from < examples.size(); from += static_cast<size_t>(batch)) {
    std::vector<const Example*> chunk;
    std::vector<ExampleKind> ck;
    for (size_t i = from; i < std::min(examples.size(), from + static_cast<size_t>(batch)); ++i) {
      chunk.push_back(&examples[i]);
      ck.push_back(examples[i].kind);
    }
    kl.add(batch_loss(model, make_batch(chunk, device)), ck);
  }
  double total = 0;
  int n = 0;
  for (auto k : kinds)
    if (kl.has(k)) {
      j["val_loss_" + kind_name(k)] = kl.mean(k);
      total += kl.mean(k);
      ++n;
    }
  if (n > 0) j["val_loss"] = total / n;
}

// A training batch: `batch` examples, each of a kind drawn from the mixture and on a sequence
// drawn uniformly (as examples.cpp draws).
std::vector<Example> draw_examples(const ExampleMaker& maker, const TaskCorpus& train, const Mixture& mixture,
                                   int64_t batch, std::mt19937_64& rng) {
  std::vector<Example> examples;
  examples.reserve(static_cast<size_t>(batch));
  for (int64_t i = 0; i < batch; ++i) {
    const auto kind = mixture.draw(rng);
    const auto& s = train.sequences[static_cast<size_t>(rng() % train.size())];
    examples.push_back(maker.make(kind, s, rng));
  }
  return examples;
}

// "step N loss L (t2hoi a hoi2t b …) T tok/s lr R": the progress line's status.
std::string status_text(int64_t done, double loss, const KindLosses& running, const std::vector<ExampleKind>& kinds,
                        double tokens_per_s, double lr) {
  std::ostringstream status;
  status.precision(4);
  status << "step " << done << " loss " << loss << " (";
  bool first = true;
  for (auto k : kinds)
    if (running.has(k)) {
      status << (first ? "" : " ") << kind_name(k) << " " << running.mean(k);
      first = false;
    }
  status << ") " << static_cast<int64_t>(tokens_per_s) << " tok/s lr " << lr;
  return status.str();
}

}  // namespace

LmTrainResult train_lm(const std::string& out_dir, const TaskCorpus& train, const TaskCorpus& val,
                       const LmTrainOptions& o, bool resume) {
  std::ostream& log = o.log ? *o.log : std::cerr;
  o.validate();
  check(!out_dir.empty(), "lm train: give the model folder to train (--out DIR)");
  const fs::path out(out_dir);
  const fs::path lm_dir = out / "lm";
  check_inputs(out, train, val, o);
  train::Run run("lm train", out_dir, resume, "prepare another model folder");
  run.hook = o.on_checkpoint;
  const auto prompting = load_prompting(out, train, o);
  lm::T5Model model = lm::load_t5(lm_dir.string(), o.device);
  check(model->config().vocab_size >= prompting.text->size(),
        "lm train: '" + lm_dir.string() + "' has a vocabulary of " + std::to_string(model->config().vocab_size) +
            " rows for a text tokenizer of " + std::to_string(prompting.text->size()) + " tokens; prepare the folder again");
  AdamW adam(*model, kLmAdamW);
  const nlohmann::json options_json = o.to_json();
  const int64_t start_step = resume ? resume_state(run, *model, adam, options_json, lm_dir.string(), log) : 0;
  if (resume) log << "lm train: resuming at step " << start_step << " of " << o.steps << "\n";

  const Mixture mixture = o.resolved_mixture();
  std::vector<ExampleKind> kinds;
  for (const auto& [k, w] : mixture.weights)
    if (w > 0 && std::find(kinds.begin(), kinds.end(), k) == kinds.end()) kinds.push_back(k);
  const auto val_examples = validation_examples(*prompting.maker, val, kinds, o);
  std::optional<RPrecisionCheck> rprecision;
  if (!o.evaluator.empty() && o.val_rprecision > 0) rprecision.emplace(out, train, o.evaluator);
  int64_t params = 0;
  for (const auto& p : model->parameters()) params += p.numel();
  log << "lm train: stage " << o.stage << ", " << train.size() << " training and " << val.size()
      << " validation sequences, " << params << " parameters, vocabulary " << model->config().vocab_size
      << ", mixture " << mixture.to_json_text() << "\n";

  auto validate = [&](int64_t step) {
    nlohmann::json j{{"step", step}};
    model->eval();
    add_validation_losses(j, *model, val_examples, kinds, o.batch, o.device);
    if (rprecision) {
      torch::NoGradGuard ng;
      rprecision->measure(j, out_dir, model, prompting, val, o.val_rprecision, log);
    }
    model->train();
    return j;
  };
  LmTrainResult result;
  if (start_step >= o.steps) {
    log << "lm train: already at step " << start_step << " of " << o.steps << "; validating only\n";
    result.steps = start_step;
    result.last_validation = validate(start_step);
    log << "lm train: step " << start_step << " " << result.last_validation.dump() << "\n";
    return result;
  }

  model->train();
  // Counts this run's steps (so rate and ETA are right after a resume); the status names the step.
  Progress progress("lm train", o.steps - start_step, "steps", &log);
  KindLosses running;
  double acc_loss = 0, acc_seconds = 0;
  int64_t acc_n = 0, acc_tokens = 0;
  for (int64_t step = start_step; step < o.steps; ++step) {
    const auto t0 = std::chrono::steady_clock::now();
    const uint64_t seed = train::step_seed(o.seed, step, kStepSalt);
    torch::manual_seed(seed);
    std::mt19937_64 rng(seed);
    const auto examples = draw_examples(*prompting.maker, train, mixture, o.batch, rng);
    std::vector<const Example*> ptrs;
    std::vector<ExampleKind> batch_kinds;
    for (const auto& e : examples) {
      ptrs.push_back(&e);
      batch_kinds.push_back(e.kind);
    }
    const auto batch = make_batch(ptrs, o.device);
    auto l = batch_loss(*model, batch);
    const double lv = l.loss.item<double>();
    check(std::isfinite(lv), "lm train: the loss became " + std::to_string(lv) + " at step " + std::to_string(step) +
                                 "; lower --lr or resume from the last checkpoint");
    model->zero_grad();
    l.loss.backward();
    if (o.clip > 0) torch::nn::utils::clip_grad_norm_(model->parameters(), o.clip);
    const double lr = warmup_cosine_lr(o.lr, o.warmup, o.steps, o.min_lr_ratio, step);
    adam.step(lr, o.weight_decay);

    running.add(l, batch_kinds);
    acc_loss += lv;
    acc_tokens += batch.tokens;
    ++acc_n;
    acc_seconds += std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    const int64_t done = step + 1;
    const double tokens_per_s = static_cast<double>(acc_tokens) / std::max(acc_seconds, 1e-9);
    const auto status = status_text(done, acc_loss / static_cast<double>(acc_n), running, kinds, tokens_per_s, lr);
    if (train::due(done, o.log_every, o.steps)) {
      nlohmann::json j{{"step", done}, {"lr", lr}, {"loss", acc_loss / static_cast<double>(acc_n)},
                       {"tokens_per_s", tokens_per_s}};
      for (auto k : kinds)
        if (running.has(k)) j["loss_" + kind_name(k)] = running.mean(k);
      run.add(j);
      result.last_loss = acc_loss / static_cast<double>(acc_n);
      running = KindLosses{};
      acc_loss = acc_seconds = 0;
      acc_n = acc_tokens = 0;
    }
    if (train::due(done, o.val_every, o.steps)) {
      auto j = validate(done);
      if (j.size() > 1) {
        run.add(j);
        result.last_validation = j;
        log << "\nlm train: step " << done << " " << j.dump() << "\n";
      }
    }
    progress.advance(1, status);
    const bool stopping = o.stop_after > 0 && done - start_step >= o.stop_after;
    if (train::due(done, o.save_every, o.steps) || stopping) {
      lm::save_t5(*model, lm_dir.string());
      prompting.text->save(lm_dir.string());
      write_model_config(out, prompting.templates, o.stage, done);
      run.checkpoint(done, adam, lm::t5_state_dict(*model), {{"options", options_json.dump()}}, log);
    }
    result.steps = done;
    if (stopping && done < o.steps) {
      log << "\nlm train: stopped after " << o.stop_after << " steps at step " << done << " (continue with --resume)\n";
      return result;
    }
  }
  progress.finish();
  return result;
}

}  // namespace hoi::tasks
