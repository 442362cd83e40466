#include "hoi/tasks/trainer.h"

#include <torch/torch.h>

#include <algorithm>
#include <array>
#include <chrono>
#include <cmath>
#include <filesystem>
#include <iostream>
#include <memory>
#include <optional>
#include <sstream>

#include "hoi/core/adamw.h"
#include "hoi/core/error.h"
#include "hoi/core/hoi_tokens.h"
#include "hoi/core/json_file.h"
#include "hoi/core/progress.h"
#include "hoi/dist/communicator.h"
#include "hoi/eval/evaluator.h"
#include "hoi/eval/metrics.h"
#include "hoi/lm/hf_checkpoint.h"
#include "hoi/lm/t5_config.h"
#include "hoi/lm/text_tokenizer.h"
#include "hoi/objects/library.h"
#include "hoi/tasks/hoigpt.h"
#include "hoi/tasks/model_folder.h"
#include "hoi/tasks/templates.h"
#include "hoi/tokenizer/tokenizer.h"
#include "hoi/train/rank_seed.h"
#include "hoi/train/run.h"

namespace hoi::tasks {

namespace fs = std::filesystem;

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
  torch::Tensor ids;      // [B, Ts] inputs, pad 0
  torch::Tensor mask;     // [B, Ts] 1 = token
  torch::Tensor targets;  // [B, Td] targets, -100 on padding: what the decoder is fed (shifted right)
  torch::Tensor labels;   // [B, Td] the targets with -100 also on the given positions: what is scored
  int64_t tokens = 0;     // input and target tokens, padding not counted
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
  auto targets = torch::full({B, static_cast<int64_t>(td)}, -100, torch::kLong);
  auto labels = torch::full({B, static_cast<int64_t>(td)}, -100, torch::kLong);
  auto ia = ids.accessor<int64_t, 2>(), ma = mask.accessor<int64_t, 2>(), ta = targets.accessor<int64_t, 2>(),
       la = labels.accessor<int64_t, 2>();
  Batch b;
  for (int64_t r = 0; r < B; ++r) {
    const auto& e = *examples[static_cast<size_t>(r)];
    for (size_t i = 0; i < e.input.size(); ++i) {
      ia[r][static_cast<int64_t>(i)] = e.input[i];
      ma[r][static_cast<int64_t>(i)] = 1;
    }
    check(e.given.empty() || e.given.size() == e.target.size(), "an example's given flags do not match its target");
    for (size_t i = 0; i < e.target.size(); ++i) {
      ta[r][static_cast<int64_t>(i)] = e.target[i];
      if (e.given.empty() || !e.given[i]) la[r][static_cast<int64_t>(i)] = e.target[i];
    }
    b.tokens += static_cast<int64_t>(e.input.size() + e.target.size());
  }
  b.ids = ids.to(device);
  b.mask = mask.to(device);
  b.targets = targets.to(device);
  b.labels = labels.to(device);
  return b;
}

// Teacher-forced cross-entropy: the batch's token mean (what is optimised) and each example's
// summed token loss and target token count [B] (CPU float64), for the per-kind losses.
struct BatchLoss {
  torch::Tensor loss;
  torch::Tensor sums, counts;
};

// How a training step's loss is formed and its decoder inputs are fed (validation uses neither).
struct LossForm {
  bool per_example = false;  // each example's token mean, averaged over the batch (else one token mean)
  double decoder_noise = 0;  // share of teacher-forced HOI code inputs replaced by a random code of the stream
  HoiVocab vocab;            // the code token ranges, for decoder_noise
};

// The teacher-forced decoder inputs with a `noise` share of the hand and object code tokens
// replaced by uniformly drawn codes of the same stream (T2M-GPT's corrupted inputs, which keep the
// decoder from leaning on its own history alone). Draws from torch's generator.
torch::Tensor corrupt_codes(const torch::Tensor& ids, double noise, const HoiVocab& v) {
  if (noise <= 0) return ids;
  auto hit = torch::rand(ids.sizes(), torch::TensorOptions().device(ids.device())) < noise;
  auto hand = (ids >= v.hand_first) & (ids < v.hand_first + v.hand_count);
  auto object = (ids >= v.object_first) & (ids < v.object_first + v.object_count);
  auto random_hand = torch::randint(v.hand_first, v.hand_first + v.hand_count, ids.sizes(), ids.options());
  auto random_object = torch::randint(v.object_first, v.object_first + v.object_count, ids.sizes(), ids.options());
  auto out = torch::where(hit & hand, random_hand, ids);
  return torch::where(hit & object, random_object, out);
}

BatchLoss batch_loss(lm::T5ModelImpl& model, const Batch& b, const LossForm& form = {}) {
  const auto& c = model.config();
  auto decoder_ids = corrupt_codes(lm::shift_right(b.targets, c.decoder_start_token_id, c.pad_token_id),
                                   form.decoder_noise, form.vocab);
  auto logits = model.forward(b.ids, b.mask, decoder_ids);  // [B, Td, V]
  namespace F = torch::nn::functional;
  auto per_token = F::cross_entropy(logits.reshape({-1, logits.size(-1)}), b.labels.reshape({-1}),
                                    F::CrossEntropyFuncOptions().ignore_index(-100).reduction(torch::kNone))
                       .reshape(b.labels.sizes());  // [B, Td], 0 on padding
  auto valid = (b.labels != -100).to(torch::kFloat);
  BatchLoss out;
  out.loss = form.per_example ? (per_token.sum(1) / valid.sum(1).clamp_min(1)).mean() : per_token.sum() / valid.sum();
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
  // The sums of every rank's examples: this rank's, then summed over the job.
  KindLosses all_ranks(dist::Communicator& comm) const {
    std::vector<double> v(sum.begin(), sum.end());
    v.insert(v.end(), count.begin(), count.end());
    v = dist::sum(comm, v);
    KindLosses out;
    std::copy(v.begin(), v.begin() + kExampleKinds, out.sum.begin());
    std::copy(v.begin() + kExampleKinds, v.end(), out.count.begin());
    return out;
  }
  void add(const KindLosses& o) {
    for (size_t i = 0; i < sum.size(); ++i) {
      sum[i] += o.sum[i];
      count[i] += o.count[i];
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
    if (std::string(key) == "batch")  // the whole job's batch: --batch times the processes
      check(was == is, "lm train --resume: the run was started with " + was +
                           " examples per step (--batch times the processes), not " + is + "; pass --batch " + was +
                           " on one process (on several, --batch times the processes must be " + was +
                           "), or start a new run in another folder");
    check(was == is, "lm train --resume: the run was started with " + flag_of(key) + " " + was + ", not " + is +
                         "; pass " + flag_of(key) + " " + was +
                         " to continue it, or start a new run in another folder");
  }
  // What a resume is expected to change: how far the run goes, how often it logs, saves and validates.
  static const std::vector<std::string> expected = {"steps",        "log_every",      "val_every", "save_every",
                                                    "val_examples", "val_rprecision", "evaluator", "data"};
  auto report = [&](const std::string& key, const nlohmann::json& was, const nlohmann::json& is) {
    if (was == is) return;
    log << "lm train --resume: " << flag_of(key) << " changed from "
        << (was.is_null() ? std::string("(unset)") : was.dump()) << " to " << is.dump()
        << "; the run goes on with the new value and no longer matches an uninterrupted one\n";
  };
  // A key the saved options lack is one added since the run started; it ran with its default,
  // which reproduces what the run did before the key existed.
  static const nlohmann::json defaults = LmTrainOptions{}.to_json();
  auto value_in = [](const nlohmann::json& j, const std::string& key, const nlohmann::json& fallback) {
    return j.is_object() && j.contains(key) ? j[key] : fallback;
  };
  for (auto it = now.begin(); it != now.end(); ++it) {
    if (std::find(expected.begin(), expected.end(), it.key()) != expected.end()) continue;
    const auto fallback = value_in(defaults, it.key(), nlohmann::json());
    const auto was = value_in(saved, it.key(), fallback);
    if (it->is_object() && it.key() == "examples") {  // one flag per field
      for (auto e = it->begin(); e != it->end(); ++e)
        report(e.key(), value_in(was, e.key(), value_in(fallback, e.key(), nlohmann::json())), *e);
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
    auto j = read_json_file(path.string());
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
  check(
      fs::exists(lm_dir / "config.json") && fs::exists(lm_dir / "spiece.model"),
      "lm train: '" + out.string() +
          "' is not a prepared model folder (no lm/config.json and lm/spiece.model); "
          "prepare it from a tokenizer and an LM start (a preset, a Hugging Face T5 folder or a stage-1 model folder) "
          "first");
  // The corpus must come from the tokenizer the model folder holds (a later fine-tune of the
  // tokenizer folder given on the command line changes every code).
  if (!train.tokenizer_digest.empty() && fs::exists(out / "tokenizer" / "model.safetensors"))
    check(train.tokenizer_digest == tokenizer_digest((out / "tokenizer").string()),
          "lm train: the corpus was encoded by other tokenizer weights than " + (out / "tokenizer").string() +
              " (the model's own copy); pass --tokenizer " + (out / "tokenizer").string());
  check(train.size() > 0,
        "lm train: the training corpus is empty (0 sequences); build it from a dataset split that "
        "holds sequences");
  check(train.hand_codes > 0 && train.object_codes > 0,
        "lm train: the training corpus has no code counts; rebuild it with the tokenizer");
  const bool need_val = o.val_examples > 0 || (!o.evaluator.empty() && o.val_rprecision > 0);
  check(!need_val || val.size() > 0,
        "lm train: the validation corpus is empty (0 sequences); build it from a split "
        "that holds sequences, or pass --val-examples 0 and --val-rprecision 0");
  check(val.size() == 0 || (val.hand_codes == train.hand_codes && val.object_codes == train.object_codes),
        "lm train: the validation corpus has " + std::to_string(val.hand_codes) + " hand and " +
            std::to_string(val.object_codes) + " object codes, the training corpus " +
            std::to_string(train.hand_codes) + " and " + std::to_string(train.object_codes) +
            "; encode both with the same tokenizer");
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
  for (const auto& n : object_names(objects::ObjectLibrary(objects::dataset_library_options(o.data))))
    display[n.name] = n.display;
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
    check(w->second.sizes() == p.value().sizes(), state_path + ": weight copy 'model." + p.key() +
                                                      "' has the wrong shape for '" + lm_dir +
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
  RPrecisionCheck(const fs::path& out, const TaskCorpus& train, const std::string& evaluator, const std::string& data)
      : evaluator_(eval::Evaluator::load(evaluator)),
        tokenizer_(std::make_shared<tokenizer::Tokenizer>(tokenizer::Tokenizer::load((out / "tokenizer").string()))) {
    if (!data.empty()) tokenizer_->use_objects_of(data);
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
      check(!s->info.captions.empty(), "lm train: validation sequence '" + s->info.id +
                                           "' has no caption; every "
                                           "sequence needs one for R-Precision");
      captions.push_back(s->info.captions.front());
      // What `hoigpt generate` asks with the caption and the true length, held to the true window count.
      const double seconds = static_cast<double>(s->info.n_frames) / s->info.fps;
      requests.push_back(
          {gpt.text_prompt(captions.back(), s->info.object, seconds, TaskOptions{}), {s->windows(), {}},
           captions.back(), s->info.object});
    }
    const auto streams = gpt.generate_streams(requests, TaskOptions{});
    std::vector<torch::Tensor> frames;
    for (size_t i = 0; i < seqs.size(); ++i)
      frames.push_back(
          tokenizer_->decode(streams[i].front().cpu(), seqs[i]->info.object, seqs[i]->info.n_frames).frames);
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

// The per-kind teacher-forced losses of fixed examples, in batches.
KindLosses example_losses(lm::T5ModelImpl& model, const std::vector<Example>& examples, int64_t batch,
                          torch::Device device) {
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
  return kl;
}

// The examples with each target paired with the input of the next example of its kind that has
// another input (another sequence): what the loss would be if the model ignored what it is given.
// An example whose kind has no other input is left out.
std::vector<Example> mismatched_inputs(const std::vector<Example>& examples) {
  std::vector<Example> out;
  for (size_t i = 0; i < examples.size(); ++i)
    for (size_t step = 1; step < examples.size(); ++step) {
      const auto& other = examples[(i + step) % examples.size()];
      if (other.kind == examples[i].kind && other.input != examples[i].input) {
        out.push_back(examples[i]);
        out.back().input = other.input;
        break;
      }
    }
  return out;
}

// val_loss_<kind> for each kind and val_loss, their mean (every kind weighs the same), and
// val_gap_<kind>: how much the loss rises when each target is given another example's input. A gap
// near 0 means the decoder does not read its input (it has become an unconditional model).
void add_validation_losses(nlohmann::json& j, lm::T5ModelImpl& model, const std::vector<Example>& examples,
                           const std::vector<ExampleKind>& kinds, int64_t batch, torch::Device device) {
  const auto kl = example_losses(model, examples, batch, device);
  const auto mismatched = example_losses(model, mismatched_inputs(examples), batch, device);
  double total = 0;
  int n = 0;
  for (auto k : kinds)
    if (kl.has(k)) {
      j["val_loss_" + kind_name(k)] = kl.mean(k);
      if (mismatched.has(k)) j["val_gap_" + kind_name(k)] = mismatched.mean(k) - kl.mean(k);
      total += kl.mean(k);
      ++n;
    }
  if (n > 0) j["val_loss"] = total / n;
}

// A training batch: `batch` examples on sequences drawn uniformly, each of a kind drawn from the
// mixture, or all of one kind drawn once (`one_task`).
std::vector<Example> draw_examples(const ExampleMaker& maker, const TaskCorpus& train, const Mixture& mixture,
                                   int64_t batch, bool one_task, std::mt19937_64& rng) {
  std::vector<Example> examples;
  examples.reserve(static_cast<size_t>(batch));
  // Drawn only for one-task batches, so mixed runs see the examples they always saw.
  const std::optional<ExampleKind> batch_kind = one_task ? std::optional(mixture.draw(rng)) : std::nullopt;
  for (int64_t i = 0; i < batch; ++i) {
    const auto kind = batch_kind ? *batch_kind : mixture.draw(rng);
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

// One optimisation step of the schedule: the step's examples (seeded by train::step_seed), their
// loss, backward, gradient clipping and AdamW at the scheduled lr.
// On several ranks the step draws the whole job's batch (world × batch examples) from the step's
// seed and each rank takes its shard; the loss is scaled so that the gradients summed over the
// ranks are those of the whole batch, as one process with world × batch would compute them.
struct LmStep {
  KindLosses kinds;  // the whole batch's summed token losses and counts per kind
  double value = 0, lr = 0;
  int64_t tokens = 0;         // of the whole batch
  double comm_seconds = 0;    // spent in collectives (several ranks)
};
LmStep lm_step(lm::T5ModelImpl& model, AdamW& adam, const ExampleMaker& maker, const TaskCorpus& train,
               const Mixture& mixture, const LmTrainOptions& o, dist::Communicator& comm, int64_t step) {
  const uint64_t seed = train::step_seed(o.seed, step, kStepSalt);
  torch::manual_seed(seed);
  std::mt19937_64 rng(seed);
  const int64_t world = comm.world_size();
  const auto examples = draw_examples(maker, train, mixture, o.batch * world, o.task_batches, rng);
  const auto mine = dist::shard(static_cast<int64_t>(examples.size()), comm);
  // Dropout and decoder noise differ between ranks (rank 0 draws what one process draws).
  train::seed_rank_draws(seed, comm);
  std::vector<const Example*> ptrs;
  std::vector<ExampleKind> kinds;
  for (int64_t i = mine.begin; i < mine.end; ++i) {
    ptrs.push_back(&examples[static_cast<size_t>(i)]);
    kinds.push_back(examples[static_cast<size_t>(i)].kind);
  }
  const auto batch = make_batch(ptrs, o.device);
  const bool per_example = o.loss_per == "example";
  auto loss = batch_loss(model, batch, {per_example, o.decoder_noise, maker.vocab()});
  LmStep r;
  r.kinds.add(loss, kinds);
  const auto c0 = std::chrono::steady_clock::now();
  if (world > 1) {
    // This rank's share of the whole batch's mean: its examples' (or tokens') part of the total.
    const double local_units = per_example ? static_cast<double>(ptrs.size()) : loss.counts.sum().item<double>();
    const auto totals = dist::sum(comm, {local_units, static_cast<double>(batch.tokens)});
    loss.loss = loss.loss * (local_units / std::max(totals[0], 1.0));
    r.tokens = static_cast<int64_t>(totals[1]);
    r.kinds = r.kinds.all_ranks(comm);
  } else {
    r.tokens = batch.tokens;
  }
  r.value = dist::sum(comm, loss.loss.item<double>());
  if (world > 1) r.comm_seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - c0).count();
  std::vector<std::pair<std::string, double>> terms;
  for (int k = 0; k < kExampleKinds; ++k)
    if (r.kinds.has(static_cast<ExampleKind>(k)))
      terms.emplace_back(kind_name(static_cast<ExampleKind>(k)), r.kinds.mean(static_cast<ExampleKind>(k)));
  terms.emplace_back("loss", r.value);
  train::check_loss_terms("lm train", step + 1, terms);
  model.zero_grad();
  loss.loss.backward();
  const auto c1 = std::chrono::steady_clock::now();
  dist::sum_gradients(comm, model);
  if (world > 1) r.comm_seconds += std::chrono::duration<double>(std::chrono::steady_clock::now() - c1).count();
  if (o.clip > 0) torch::nn::utils::clip_grad_norm_(model.parameters(), o.clip);
  r.lr = warmup_cosine_lr(o.lr, o.warmup, o.steps, o.min_lr_ratio, step);
  adam.step(r.lr, o.weight_decay);
  return r;
}

// The training losses of one log interval: the mean, per kind, and tokens per second.
struct LogInterval {
  KindLosses running;
  double loss = 0, seconds = 0, comm_seconds = 0;
  int64_t n = 0, tokens = 0;
  void add(const LmStep& s, double step_seconds) {
    running.add(s.kinds);
    loss += s.value;
    tokens += s.tokens;
    ++n;
    seconds += step_seconds;
    comm_seconds += s.comm_seconds;
  }
  double mean_loss() const { return loss / static_cast<double>(n); }
  double tokens_per_s() const { return static_cast<double>(tokens) / std::max(seconds, 1e-9); }
  // The log.jsonl line of the interval ending at `step`; starts the next interval.
  nlohmann::json close(int64_t step, double lr, const std::vector<ExampleKind>& kinds) {
    nlohmann::json j{{"step", step}, {"lr", lr}, {"loss", mean_loss()}, {"tokens_per_s", tokens_per_s()}};
    if (comm_seconds > 0) {  // several ranks: the share of the step spent communicating
      j["step_s"] = seconds / static_cast<double>(n);
      j["comm_s"] = comm_seconds / static_cast<double>(n);
    }
    for (auto k : kinds)
      if (running.has(k)) j["loss_" + kind_name(k)] = running.mean(k);
    *this = LogInterval{};
    return j;
  }
};

}  // namespace

std::vector<double> scored_losses(lm::T5ModelImpl& model, const std::vector<Example>& examples, int64_t batch,
                                  torch::Device device) {
  check(batch >= 1, "scored_losses: the batch must hold at least one example");
  torch::NoGradGuard ng;
  std::vector<double> out;
  for (size_t from = 0; from < examples.size(); from += static_cast<size_t>(batch)) {
    std::vector<const Example*> chunk;
    for (size_t i = from; i < std::min(examples.size(), from + static_cast<size_t>(batch)); ++i)
      chunk.push_back(&examples[i]);
    const auto l = batch_loss(model, make_batch(chunk, device));
    auto s = l.sums.accessor<double, 1>(), n = l.counts.accessor<double, 1>();
    for (int64_t i = 0; i < l.sums.size(0); ++i) out.push_back(s[i] / std::max(n[i], 1.0));
  }
  return out;
}

LmTrainResult train_lm(const std::string& out_dir, const TaskCorpus& train, const TaskCorpus& val,
                       const LmTrainOptions& o, bool resume) {
  o.validate();
  check(!out_dir.empty(), "lm train: give the model folder to train (--out DIR)");
  const fs::path out(out_dir);
  const fs::path lm_dir = out / "lm";
  check_inputs(out, train, val, o);
  train::Run run("lm train", out_dir, resume, "prepare another model folder", o.comm);
  run.hook = o.on_checkpoint;
  auto& comm = run.comm();
  std::ostream& log = run.log_stream(o.log ? *o.log : std::cerr);
  const auto prompting = load_prompting(out, train, o);
  lm::T5Model model = lm::load_t5(lm_dir.string(), o.device);
  check(model->config().vocab_size >= prompting.text->size(),
        "lm train: '" + lm_dir.string() + "' has a vocabulary of " + std::to_string(model->config().vocab_size) +
            " rows for a text tokenizer of " + std::to_string(prompting.text->size()) +
            " tokens; prepare the folder again");
  AdamW adam(*model, kLmAdamW);
  // The record holds the whole job's batch, so a run resumes at any number of processes.
  nlohmann::json options_json = o.to_json();
  options_json["batch"] = o.batch * comm.world_size();
  const int64_t start_step = resume ? resume_state(run, *model, adam, options_json, lm_dir.string(), log) : 0;
  run.synchronize(*model, adam);
  if (resume) log << "lm train: resuming at step " << start_step << " of " << o.steps << "\n";
  // A new run saves its starting state at once: a kill before (or inside) the first checkpoint then leaves a run to
  // --resume exactly, even when lm/ already holds that checkpoint's weights.
  if (!resume && run.main()) run.checkpoint(0, adam, lm::t5_state_dict(*model), {{"options", options_json.dump()}}, log);

  const Mixture mixture = o.resolved_mixture();
  std::vector<ExampleKind> kinds;
  for (const auto& [k, w] : mixture.weights)
    if (w > 0 && std::find(kinds.begin(), kinds.end(), k) == kinds.end()) kinds.push_back(k);
  const auto val_examples = validation_examples(prompting.maker->without_null_prompts(), val, kinds, o);
  std::optional<RPrecisionCheck> rprecision;  // rank 0 validates; the others wait at the next step
  if (!o.evaluator.empty() && o.val_rprecision > 0 && run.main()) rprecision.emplace(out, train, o.evaluator, o.data);
  int64_t params = 0;
  for (const auto& p : model->parameters()) params += p.numel();
  log << "lm train: stage " << o.stage << ", " << train.size() << " training and " << val.size()
      << " validation sequences, " << params << " parameters, vocabulary " << model->config().vocab_size << ", mixture "
      << mixture.to_json_text()
      << (comm.world_size() > 1 ? ", " + std::to_string(comm.world_size()) + " processes (" + comm.backend() + ") of " +
                                      std::to_string(o.batch) + " examples each"
                                : std::string())
      << "\n";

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
  LogInterval interval;
  for (int64_t step = start_step; step < o.steps; ++step) {
    const auto t0 = std::chrono::steady_clock::now();
    const auto st = lm_step(*model, adam, *prompting.maker, train, mixture, o, comm, step);
    interval.add(st, std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count());
    const int64_t done = step + 1;
    const auto status =
        status_text(done, interval.mean_loss(), interval.running, kinds, interval.tokens_per_s(), st.lr);
    if (train::due(done, o.log_every, o.steps)) {
      result.last_loss = interval.mean_loss();
      run.add(interval.close(done, st.lr, kinds));
    }
    if (train::due(done, o.val_every, o.steps) && run.main()) {
      auto j = validate(done);
      if (j.size() > 1) {
        run.add(j);
        result.last_validation = j;
        log << "\nlm train: step " << done << " " << j.dump() << "\n";
      }
    }
    progress.advance(1, status);
    const bool stopping = o.stop_after > 0 && done - start_step >= o.stop_after;
    if ((train::due(done, o.save_every, o.steps) || stopping) && run.main()) {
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
