// The bookkeeping every trainer of the project shares (tokenizer, evaluator, the HOIGPT LM): a
// run folder that is started, resumed or refused; its log.jsonl; atomic checkpoints of the AdamW
// state with a copy of the weights and the step; the step seeds; and a hook through which the
// caller (the CLI) draws pictures after each checkpoint, so no trainer depends on `render`.
#pragma once
#include <torch/types.h>
#include <nlohmann/json.hpp>

#include <cstdint>
#include <functional>
#include <iosfwd>
#include <map>
#include <memory>
#include <string>
#include <vector>

#include "hoi/dist/communicator.h"

namespace hoi {
class AdamW;
}

namespace hoi::train {

// Called after every checkpoint with the run folder and the log so far (e.g. to draw loss.png).
// An hoi::Error it throws is reported on the run's log; training goes on.
using CheckpointHook = std::function<void(const std::string& out_dir, const std::vector<nlohmann::json>& log)>;

// The seed of a step: batches and dropout of step `step` depend on it alone, so a resumed run
// draws what an uninterrupted one would. `salt` keeps the trainers' streams apart.
uint64_t step_seed(uint64_t seed, int64_t step, uint64_t salt);

// True on the steps where something done every `every` steps happens, and on the last one.
inline bool due(int64_t done, int64_t every, int64_t last) { return (every > 0 && done % every == 0) || done == last; }

// The loss terms (name, value) of training step `step`, checked before the step changes any weight: the first
// that is NaN or infinite (or that HOIGPT_FAULT's nan@TERM#STEP poisons, for the tests) is an hoi::Error naming
// `who`, the term, its value and the step, with the fix. The run folder then still holds the last checkpoint.
void check_loss_terms(const std::string& who, int64_t step, const std::vector<std::pair<std::string, double>>& terms);

// The log lines of a log.jsonl up to step `up_to` (later ones belong to steps a resume redoes);
// none when the file is absent. Unreadable lines are skipped.
std::vector<nlohmann::json> read_log(const std::string& path, int64_t up_to);

class Run {
 public:
  // `name` prefixes every message ("tokenizer train"); `out_dir` is the run folder. A new run
  // (resume false) refuses a folder that already holds train_state.safetensors; a resume refuses
  // one that does not. `another` says what to do instead of overwriting ("choose another --out").
  // `comm` is the job's process group (null: this process alone); only its rank 0 writes.
  Run(std::string name, std::string out_dir, bool resume, std::string another = "choose another --out",
      std::shared_ptr<dist::Communicator> comm = nullptr);

  dist::Communicator& comm() const { return *comm_; }
  bool main() const { return comm_->main(); }
  // `log` on rank 0; on the other ranks a stream that drops everything (progress, summaries).
  std::ostream& log_stream(std::ostream& log) const;
  // Every rank takes rank 0's weights, buffers and AdamW state (after a resume or a seeded init),
  // so the ranks start identical whatever each read or drew. Nothing to do for one process.
  void synchronize(torch::nn::Module& model, AdamW& adam) const;

  const std::string& name() const { return name_; }
  const std::string& out_dir() const { return out_dir_; }
  bool resuming() const { return resume_; }
  std::string state_path() const;
  std::string log_path() const;

  // What a checkpoint holds besides the optimizer's moments.
  struct Saved {
    int64_t step = 0;
    std::map<std::string, torch::Tensor> weights;  // the weight copy, "model." removed
    std::map<std::string, std::string> metadata;   // the checkpoint's metadata ("step", …)
  };
  // Loads train_state.safetensors: the moments and step into `adam`, the log lines up to that
  // step into lines(); returns the weight copy and the metadata. Throws hoi::Error naming the file.
  Saved resume(AdamW& adam);

  std::vector<nlohmann::json>& lines() { return lines_; }
  void add(nlohmann::json line) { lines_.push_back(std::move(line)); }

  // Rank 0 writes train_state.safetensors (the moments, `weights` as "model.<name>", `metadata` with
  // "step") atomically, then log.jsonl, then runs `hook`. Write the model folder's own files
  // first: train_state carries its own weights, so a stop between the two cannot pair weights
  // and moments of different steps.
  void checkpoint(int64_t step, const AdamW& adam, const std::map<std::string, torch::Tensor>& weights,
                  std::map<std::string, std::string> metadata, std::ostream& log);

  CheckpointHook hook;

 private:
  std::string name_, out_dir_;
  bool resume_;
  std::shared_ptr<dist::Communicator> comm_;
  std::vector<nlohmann::json> lines_;
};

}  // namespace hoi::train
