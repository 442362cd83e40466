// Loss curves of the trainers' log.jsonl as loss.png: the checkpoint hooks the CLI gives the
// tokenizer, evaluator and HOIGPT LM trainers (train::Run::hook), so they need no renderer.
#pragma once
#include <nlohmann/json.hpp>

#include <string>
#include <vector>

#include "hoi/render/plot.h"
#include "hoi/train/run.h"

namespace hoi::viz {

// One curve: the log lines' values of `key` against their "step", times `scale`.
struct LogCurve {
  std::string key;     // a number in the lines that have it, e.g. "loss", "val_recon"
  std::string label;   // legend entry
  double scale = 1.0;  // e.g. 5 to put a 0–1 accuracy on a loss's axis
};

// Draws the curves that have points; writes nothing when the first curve (the training loss)
// has none yet. Throws hoi::Error when the PNG cannot be written.
void write_log_plot(const std::string& path, const std::vector<nlohmann::json>& lines,
                    const std::vector<LogCurve>& curves, const render::PlotOptions& options);

// OUT/loss.png for each trainer: the tokenizer's training loss, reconstruction and validation
// reconstruction (log axis); the evaluator's InfoNCE loss and 5 x validation R-Precision top-3;
// the LM's loss, validation loss and, with more than one task, each task's validation loss.
train::CheckpointHook tokenizer_loss_plot();
train::CheckpointHook evaluator_loss_plot();
train::CheckpointHook lm_loss_plot();

}  // namespace hoi::viz
