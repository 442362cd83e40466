// `hoigpt scaling`: how the cost of each stage grows with its work, so a user can predict a run
// from a short one: a tokenizer training step against the window length, an LM training step
// against the sequence length, and text → HOI generation against the requested seconds (by
// continuation past one chunk). Each stage's growth exponent is fitted on log-log axes (1 =
// linear), and the points are drawn relative to each stage's smallest size.
#pragma once
#include <nlohmann/json_fwd.hpp>

#include <cstdint>
#include <string>
#include <vector>

#include "hoi/render/image.h"

namespace hoi::tasks {

struct ScalingOptions {
  std::string data_dir;                         // dataset whose training split gives the tokenizer windows
  std::string tokenizer_preset = "small";       // tokenizer whose training step is timed (random weights)
  std::vector<int> windows{64, 128, 256};       // tokenizer window lengths (frames)
  int tokenizer_batch = 8;                      // windows per tokenizer step
  std::string lm_preset = "small";              // LM whose training step is timed (random weights)
  std::vector<int> lm_lengths{128, 512, 1024};  // tokens per LM example, half source and half target
  int lm_batch = 2;                             // examples per LM step
  int steps = 2;                                // timed training steps per size (after one warm-up)
  std::string model_dir;                        // hoigpt model folder for generation ("" = no generation stage)
  std::vector<double> seconds{5, 30, 60};       // requested generation lengths
  std::string sentence = "The right hand picks up the mug and drinks from it.";  // the generation prompt
  uint64_t seed = 0;                                                             // training steps' and sampling's seed
};

// One measured size of one stage.
struct ScalingPoint {
  double size = 0;     // frames per window, tokens per example, or seconds requested
  double seconds = 0;  // wall time of one step (training) or of the whole request (generation)
};

struct ScalingStage {
  std::string name;  // "tokenizer step", "LM step", "generation"
  std::string unit;  // what `size` counts: "frames", "tokens", "seconds"
  std::vector<ScalingPoint> points;
  double exponent = 0;  // least-squares slope of log(seconds) on log(size): 1 = linear
};

struct ScalingResult {
  int threads = 0;
  std::vector<ScalingStage> stages;
  // {"threads", "stages": [{"name", "unit", "exponent", "points": [{"size", "seconds"}]}]}.
  nlohmann::json to_json() const;
  // A Markdown table: stage, size, seconds, seconds relative to the stage's smallest size, exponent.
  std::string markdown() const;
};

// Least-squares slope of log(seconds) against log(size) over the points (0 for fewer than two).
double growth_exponent(const std::vector<ScalingPoint>& points);

// Runs every stage; progress lines go to stderr. Throws hoi::Error for an empty size list, a
// non-positive size, or a missing dataset or model folder.
ScalingResult run_scaling(const ScalingOptions& options);

// Time relative to each stage's smallest size against size relative to it, on log2 axes, with
// the linear and quadratic references.
render::Image scaling_plot(const ScalingResult& result);

}  // namespace hoi::tasks
