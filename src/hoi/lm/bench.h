// `hoigpt lm bench`: decoder tokens/s with and without the KV cache against the floor of the
// step's matrix products, training tokens/s and achieved GFLOP/s, and the same machine's GEMM
// GFLOP/s as the roofline, measured in one run.
#pragma once
#include <torch/types.h>
#include <nlohmann/json_fwd.hpp>

#include <string>
#include <vector>

#include "hoi/lm/t5_config.h"

namespace hoi::lm {

class T5ModelImpl;

struct LmBenchOptions {
  std::string model_dir;                                 // non-empty: time this folder instead of the presets
  std::vector<std::string> presets = {"small", "base"};  // random-weight models built in memory
  std::vector<int> batches = {1, 8};                     // decoding batch sizes
  int small_tokens = 200;                                // tokens decoded per run for every preset but base
  int base_tokens = 32;                      // for base (uncached decoding is quadratic; 200 takes minutes on 2 cores)
  int input_tokens = 32;                     // encoder input length
  int train_batch = 8;                       // training step: sequences
  int train_source = 64, train_target = 64;  // training step: encoder / decoder lengths
  int train_steps = 3;                       // timed steps (after one warm-up)
  int gemm_size = 1024;                      // roofline GEMM size (n x n x n)
  torch::Device device = torch::kCPU;
};

// Decoding speed at one batch size, with and without the KV cache, and the floor the weights set.
struct DecodeSpeed {
  int batch = 0, tokens = 0;
  double cached_tokens_per_s = 0, uncached_tokens_per_s = 0;
  double floor_tokens_per_s = 0;  // the step's matrix products alone (decode_step_products_per_s)
  double floor_gb_per_s = 0;      // the weight bytes those products read per second
};

// One training step (forward, backward, AdamW) of a batch of random ids.
struct TrainSpeed {
  double seconds_per_step = 0, tokens_per_s = 0, gflops = 0;
  double roofline_fraction = 0;  // gflops / the GEMM roofline
  int batch = 0, source = 0, target = 0;
};

struct ModelSpeed {
  std::string name;  // preset or folder
  int64_t parameters = 0;
  std::vector<DecodeSpeed> decode;
  TrainSpeed train;
};

struct LmBenchResult {
  double gemm_gflops = 0;  // the machine's roofline: an n x n x n float GEMM
  int gemm_size = 0;
  int threads = 0;
  std::vector<ModelSpeed> models;
  // {"gemm_gflops", "gemm_size", "threads", "models": [{"name", "parameters", "decode": [{"batch",
  // "tokens", "cached_tokens_per_s", "uncached_tokens_per_s", "speedup", "floor_tokens_per_s",
  // "floor_gb_per_s", "of_floor"}], "train":
  // {"seconds_per_step", "tokens_per_s", "gflops", "roofline_fraction", "batch", "source", "target"}}]}.
  nlohmann::json to_json() const;
};

// Runs every measurement; progress lines go to stderr.
LmBenchResult run_lm_bench(const LmBenchOptions& options);

// Seconds of one training step (forward, backward, AdamW; after one warm-up, the mean of `steps`)
// on random ids, batch x (source + target) tokens; roofline_fraction against `roofline` GFLOP/s
// (0: left 0). The model is left in eval mode. `name` labels the progress line.
TrainSpeed time_training_step(T5ModelImpl& model, int batch, int source, int target, int steps, double roofline,
                              torch::Device device, const std::string& name);

// The weight matrices one cached decoding step multiplies by, in the order it reads them: each
// decoder layer's self-attention q, k, v, o, its cross-attention q and o (the memory's k and v
// are computed once per sequence), its feed-forward matrices, then lm_head (or the shared
// embedding when tied).
std::vector<torch::Tensor> decode_step_weights(T5ModelImpl& model);
// Steps per second of the products alone: `batch` rows through every decode_step_weights matrix
// (one row through the matrix-vector product the model uses), repeated for `seconds`. The
// rest of a step (norms, attention over the cache, the softmax, the choice of the token) is what
// separates a decoder's speed from this floor.
double decode_step_products_per_s(const std::vector<torch::Tensor>& weights, int batch, double seconds = 1.0);

// Analytic FLOPs of one forward pass (matrix products only) for a batch of `batch` pairs.
double t5_forward_flops(const T5Config& c, int64_t batch, int64_t source, int64_t target);

}  // namespace hoi::lm
