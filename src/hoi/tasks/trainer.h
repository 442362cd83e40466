// Training the language model (`hoigpt train`): stage 1 pre-training (span corruption plus the
// supervised text <-> HOI pairs) and stage 2 instruction tuning (the five tasks), and the model
// folder both stages train in place. AdamW with warm-up and cosine decay, gradient clipping,
// per-task validation losses, text -> HOI R-Precision through the evaluator, atomic checkpoints and
// exact --resume.
#pragma once
#include <torch/types.h>

#include <nlohmann/json.hpp>

#include <cstdint>
#include <iosfwd>
#include <string>

#include "hoi/tasks/corpus.h"
#include "hoi/tasks/examples.h"
#include "hoi/train/run.h"

namespace hoi::lm {
class T5ModelImpl;
}

namespace hoi::tasks {

struct LmTrainOptions {
  std::string stage = "instruct";  // "pretrain" (span corruption + supervised pairs) or "instruct" (the five tasks)
  int64_t steps = 2000;            // optimizer steps (the total; --resume continues to it)
  int64_t batch = 16;              // examples per step
  double lr = 5e-4;                // peak learning rate
  int64_t warmup = 100;            // linear warm-up steps
  double min_lr_ratio = 0.1;       // cosine floor, of lr
  double clip = 1.0;               // global gradient-norm clip (0 = off)
  double weight_decay = 0.01;      // AdamW decoupled decay (matrices only)
  uint64_t seed = 0;               // example draws, dropout
  std::string loss_per = "token";  // "token": one token mean over the batch; "example": each example weighs the same
  double decoder_noise = 0;        // share of teacher-forced HOI code inputs replaced by random codes (T2M-GPT)
  bool task_batches = false;       // every batch holds one task, drawn from the mixture (MotionGPT's loader)
  Mixture mixture;                 // empty = Mixture::pretrain() / instruct() for the stage
  ExampleOptions examples;         // template split, length prompts, span noise
  int64_t log_every = 20;          // steps per log.jsonl line (and per running-loss reset)
  int64_t val_every = 250;         // steps per validation
  int64_t save_every = 250;        // steps per checkpoint
  int64_t val_examples = 32;       // fixed validation examples per kind of the mixture (loss per task)
  int64_t val_rprecision =
      32;  // test sequences for text→HOI R-Precision through the evaluator at each validation (0 = off)
  std::string evaluator;  // evaluator folder for that R-Precision ("" = off)
  std::string data;       // the dataset the corpora come from: its imported objects (DATASET/objects/) are known
  // Not part of the run's record (to_json leaves them out):
  int64_t stop_after = 0;  // stop (with a checkpoint) after this many steps of this run (0 = run to the end)
  torch::Device device = torch::kCPU;   // where the LM trains
  std::shared_ptr<dist::Communicator> comm;  // the job's process group: `batch` examples per rank (null: one process)
  std::ostream* log = nullptr;          // progress and summaries (nullptr = std::cerr)
  train::CheckpointHook on_checkpoint;  // run after each checkpoint, e.g. viz::lm_loss_plot()

  // Throws hoi::Error naming the field (as its --flag) and the range it must be in.
  void validate() const;
  // Every field above the "not part of the record" line; the mixture as the stage resolves it.
  nlohmann::json to_json() const;
  // Unknown keys and wrong types are errors naming `source` and the key; the result is validated.
  static LmTrainOptions from_json(const nlohmann::json& j, const std::string& source);
  // The mixture a run draws from: `mixture`, or the stage's default when it is empty.
  Mixture resolved_mixture() const;
};

struct LmTrainResult {
  int64_t steps = 0;               // the step reached
  double last_loss = 0;            // mean training loss over the last log interval
  nlohmann::json last_validation;  // the last validation line of log.jsonl (null when none ran)
};

// Trains out/lm in place. Each step draws `batch` examples: kind from the mixture, a random training sequence, then
// ExampleMaker::make — every example draws its own kind, so the tasks are shuffled inside each batch. Inputs and
// targets are padded per batch (pad id 0, mask, labels -100 on padding). AdamW (decay on matrices only), warm-up +
// cosine, clipping. Every step re-seeds torch (dropout) and its example generator from (seed, step), so a resumed
// run draws what the uninterrupted one would have and no generator state needs saving.
// Progress line: step, rate, ETA, loss, tokens/s and the running loss per kind. log.jsonl lines {step, lr, loss,
// loss_<kind>…, tokens_per_s; on several ranks also step_s and comm_s, seconds per step and in collectives} and
// validation lines {step, val_loss, val_loss_<kind>…, val_rprecision_top1/2/3};
// options.on_checkpoint may plot them (viz::lm_loss_plot). Checkpoints every save_every steps, at a stop and at
// the end: out/lm (save_t5 + the text tokenizer), out/config.json ("stage", "steps") and out/train_state.safetensors
// (AdamW moments, step, a copy of the weights, the options JSON in metadata "options"), each atomic. `resume` continues
// from train_state exactly; a different stage / batch / seed is an error naming the flag, other changed settings are
// reported and used. Validation (eval mode): val_examples fixed examples per kind of the mixture, drawn once from `val`
// with a fixed seed, loss per kind; with an evaluator and val_rprecision > 0, the first val_rprecision sequences of
// `val` are generated greedily from the first seen t2hoi_length template (caption and true length, the true window
// count), decoded by out/tokenizer and ranked by eval::r_precision in batches of min(32, N).
LmTrainResult train_lm(const std::string& out, const TaskCorpus& train, const TaskCorpus& val, const LmTrainOptions& o,
                       bool resume);

// Each example's teacher-forced loss per scored target token, in the model's current mode (eval
// for what validation averages): the decoder is fed the whole target, Example::given positions included,
// and the given positions are not scored. Batches of `batch` examples, padded as in training.
std::vector<double> scored_losses(lm::T5ModelImpl& model, const std::vector<Example>& examples, int64_t batch = 8,
                                  torch::Device device = torch::kCPU);

}  // namespace hoi::tasks
