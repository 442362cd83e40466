// Training the tokenizer (`hoigpt tokenizer train`): random windows of the training split,
// reconstruction + velocity + commitment + geometric losses, AdamW with warm-up and cosine decay,
// gradient clipping, validation on the test split, atomic checkpoints and exact --resume.
#pragma once
#include <torch/types.h>

#include <iosfwd>
#include <memory>
#include <random>
#include <string>
#include <vector>

#include "hoi/core/adamw.h"
#include "hoi/data/dataset.h"
#include "hoi/tokenizer/config.h"
#include "hoi/tokenizer/geometry_loss.h"
#include "hoi/tokenizer/model.h"
#include "hoi/train/run.h"

namespace hoi::objects {
class Object;
class ObjectLibrary;
}  // namespace hoi::objects

namespace hoi::tokenizer {

// Sequences of one split held in memory, with their objects.
struct SplitData {
  std::vector<torch::Tensor> frames;  // [T_i, 208] each
  std::vector<int> object_index;      // into `objects`
  std::vector<std::string> object_names;
  std::vector<std::shared_ptr<const objects::Object>> objects;
  std::vector<std::vector<size_t>> by_object;  // sequence indices per object
  size_t size() const { return frames.size(); }
  int64_t total_frames() const;
};
// Loads every sequence of `split` (on `workers` threads). Throws when the split is empty.
SplitData load_split(const data::Dataset& dataset, const std::string& split, const objects::ObjectLibrary& library,
                     int workers = 0);

// Per-feature mean and std over all frames in the model's feature space (std floored at
// `min_std`): [208] each.
std::pair<torch::Tensor, torch::Tensor> feature_statistics(const SplitData& data, const HoiVqVae& model,
                                                           double min_std = 0.01);

// A batch of windows: frames [B, W, 208] (shorter sequences padded with their last frame).
struct Batch {
  torch::Tensor frames;
  std::vector<int> object_index;
};
// `batch` windows of `window` frames drawn with `rng`, in `groups` blocks that share an object:
// each block's first sequence is drawn from the whole split, the rest from the sequences of its
// object, so every window still follows the split-wide distribution while the geometric losses
// query only `groups` objects per step. Sequences are equally likely, or, with `by_length`,
// drawn with probability proportional to their frames (TrainConfig::sampling "frame"). Starts are
// uniform; shorter sequences are padded with their last frame.
Batch sample_batch(const SplitData& data, int batch, int window, std::mt19937_64& rng, int groups = 0,
                   bool by_length = false);

// PointNet inputs of `objects`, in order: [O, n, 3] (subsample_points of each), and the rows of
// a batch's windows: [B, n, 3].
torch::Tensor object_point_table(const std::vector<std::shared_ptr<const objects::Object>>& objects, int n);
torch::Tensor batch_points(const torch::Tensor& table, const Batch& batch);

// The tokenizer's optimizer: the project's AdamW (core/adamw.h) with β = (0.9, 0.99).
inline const AdamWOptions kTokenizerAdamW{0.9, 0.99, 1e-8, false};

struct StepStats {
  double loss = 0, recon = 0, velocity = 0, commit = 0, penetration = 0, contact = 0, region = 0, keypoint = 0;
  double perplexity[2] = {0, 0};
  torch::Tensor codes;  // [B, T', S]
};

// Per-feature reconstruction weights [208] (translation_weight, root_weight, else 1), mean 1.
torch::Tensor feature_weights(const LossConfig& loss);

// The geometric-loss scale at `step`: 0 before geo_start * steps, then a linear ramp to 1.
double geometry_scale(const TokenizerConfig& config, int64_t step);

// One optimisation step's forward, losses and backward for a model and its data's objects.
class LossComputer {
 public:
  LossComputer(const TokenizerConfig& config, std::vector<std::shared_ptr<const objects::Object>> objects);
  // Forward and losses for a batch; `train` selects training mode (codebook updates, masking).
  // The geometric weights are multiplied by `geo_scale` (0 skips them). Returns the total loss
  // (with graph when train) and fills `stats`.
  torch::Tensor compute(HoiVqVae& model, const Batch& batch, const torch::Tensor& points, bool train, StepStats& stats,
                        double geo_scale = 1.0);

 private:
  TokenizerConfig config_;
  torch::Tensor weights_;  // [208]
  std::vector<std::shared_ptr<const objects::Object>> objects_;
  HandSubset hands_[2];
};

// Backward of `loss`, the gradients summed over `comm`'s ranks, gradient-norm clip (0 = off), one
// AdamW step: what a training step does after LossComputer::compute.
void optimizer_step(HoiVqVae& model, AdamW& adam, const torch::Tensor& loss, double clip, double lr,
                    double weight_decay, dist::Communicator* comm = nullptr);

// Training step `step` of the schedule in `config`: the step's seed (train::step_seed), its batch
// of windows from `train` with their object points (`points`: object_point_table of
// train.objects), the losses and one AdamW step at the scheduled lr. Throws when the loss is not
// finite. What `train_tokenizer` runs every step and `tokenizer bench` times. With `comm` of
// several ranks, config.train.batch is the whole job's: every rank draws it, trains on its shard
// and the gradients are summed, so the step is one process's with the whole batch.
struct StepResult {
  StepStats stats;
  double lr = 0;
};
StepResult training_step(HoiVqVae& model, AdamW& adam, LossComputer& losses, const TokenizerConfig& config,
                         const SplitData& train, const torch::Tensor& points, int64_t step,
                         dist::Communicator* comm = nullptr);

struct TrainOptions {
  std::string data_dir;
  std::string out_dir;
  bool resume = false;
  std::string init_dir;         // fine-tune: start from this model folder's weights, statistics and sizes
  int workers = 0;              // data-loading threads (0 = all)
  int64_t stop_after = 0;       // stop (with a checkpoint) after this many steps of this run (0 = run to the end)
  std::ostream* log = nullptr;  // progress and summaries (nullptr = std::cerr)
  train::CheckpointHook on_checkpoint;  // run after each checkpoint, e.g. viz::tokenizer_loss_plot()
  std::shared_ptr<dist::Communicator> comm;  // the job's process group: the batch is per rank (null: one process)
};

struct TrainResult {
  int64_t steps = 0;
  double last_loss = 0;  // mean training loss over the last log interval
  double val_recon = 0;  // last validation reconstruction loss
};

// Trains (or resumes) into options.out_dir: model.safetensors + config.json (a model folder),
// train_state.safetensors (optimizer and step) and log.jsonl, every save_every steps and at the
// end, then options.on_checkpoint.
TrainResult train_tokenizer(TokenizerConfig config, const TrainOptions& options);

}  // namespace hoi::tokenizer
