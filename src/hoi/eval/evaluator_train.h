// Training the text–HOI evaluator (`hoigpt eval train-evaluator`): symmetric InfoNCE over each
// batch's caption–motion similarities (docs/evaluator.md says why), AdamW with warm-up and cosine
// decay, R-Precision / MM-Dist validation in batches of 32, atomic checkpoints and exact --resume.
#pragma once
#include <nlohmann/json.hpp>

#include <cstdint>
#include <iosfwd>
#include <string>

#include "hoi/eval/evaluator.h"
#include "hoi/train/run.h"

namespace hoi::eval {

struct EvaluatorTrainConfig {
  int steps = 6000;            // optimisation steps
  int batch = 64;              // caption–motion pairs per step (the other 63 are each pair's negatives)
  double lr = 1e-3;            // peak learning rate
  double min_lr_ratio = 0.05;  // the cosine decay ends at lr * this
  int warmup = 200;            // linear warm-up steps
  double weight_decay = 0.01;  // AdamW's decoupled decay
  double temperature = 0.1;    // InfoNCE: logits = cosine / temperature
  double clip = 1.0;           // gradient-norm clip (0 = off)
  int log_every = 50;          // steps per log.jsonl line
  int val_every = 500;         // steps per validation
  int save_every = 500;        // steps per checkpoint
  uint64_t seed = 0;           // initial weights and every step's batch
};
nlohmann::json to_json(const EvaluatorTrainConfig& c);
// Unknown keys and wrong types are errors naming `source` and the key.
EvaluatorTrainConfig train_config_from_json(const nlohmann::json& j, const std::string& source);

struct EvaluatorTrainOptions {
  std::string data_dir;
  std::string out_dir;
  bool resume = false;
  int workers = 0;              // data-loading threads (0 = all)
  int64_t stop_after = 0;       // stop (with a checkpoint) after this many steps of this run (0 = run to the end)
  std::ostream* log = nullptr;  // progress and summaries (nullptr = std::cerr)
  train::CheckpointHook on_checkpoint;  // run after each checkpoint, e.g. viz::evaluator_loss_plot()
  std::shared_ptr<dist::Communicator> comm;  // the job's process group: the batch is per rank (null: one process)
};

// R-Precision and MM-Dist on the validation split: each sequence with its first caption, in a
// fixed shuffled order, in whole batches of 32 (a last partial batch is not scored; a split of
// fewer than 32 sequences is not scored at all: batches == 0).
struct ValidationScores {
  double top[3] = {0, 0, 0};  // R-Precision top-1/2/3
  double mm_dist = 0;         // mean Euclidean distance of matched pairs
  int64_t batches = 0;
  nlohmann::json to_json(int64_t step) const;
};

struct EvaluatorTrainResult {
  int64_t steps = 0;
  double first_loss = 0;        // mean training loss over the first log interval of this run
  double last_loss = 0;         // mean training loss over the last log interval
  ValidationScores validation;  // the last validation
  std::string split;            // the split validated on ("val" when the data set has one, else "test")
};

// Trains (or resumes) into options.out_dir: an evaluator folder (config.json, model.safetensors),
// train_state.safetensors (AdamW moments, step and a copy of the weights) and log.jsonl, every
// save_every steps and at the end, then options.on_checkpoint. `model.vocab` is set from the
// training captions.
// A resumed run that is already at `train.steps` only validates.
EvaluatorTrainResult train_evaluator(EvaluatorConfig model, EvaluatorTrainConfig train,
                                     const EvaluatorTrainOptions& options);

}  // namespace hoi::eval
