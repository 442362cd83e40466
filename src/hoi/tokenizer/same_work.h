// `hoigpt tokenizer bench --same-work`: the official HOIGPT tokenizer's computation (its
// dual-codebook VQ-VAE with T2M-GPT's encoder and decoder, PointNet off) rebuilt from this
// project's layers, so that its training step and its encode + decode can be timed against the
// PyTorch original at exactly the same work (bench/hoi_tokenizer_torch.py drives that side;
// docs/benchmarks.md, "Against PyTorch eager: the tokenizer"). The graph per step: a hand encoder
// shared by both hands plus a learned per-hand offset, an object encoder, an EMA codebook for the
// hands and one for the object, the object decoder, the decoded object motion encoded again by the
// object encoder, and the hand decoder run once per hand on its code and that re-encoding; loss
// smooth-L1 reconstruction + commit × the commitment; AdamW (0.9, 0.99), no clipping.
#pragma once
#include <nlohmann/json_fwd.hpp>

#include <cstdint>
#include <vector>

namespace hoi::tokenizer {

struct SameWorkOptions {
  std::vector<int> widths{512, 256};  // conv width = code width of each timed model
  int codes = 512;                    // codes in each of the two codebooks
  int depth = 3;                      // residual blocks per resolution (T2M-GPT's default)
  int down_t = 2;                     // stride-2 stages (4 frames per code)
  int growth = 3;                     // dilation growth
  int batch = 32;                     // training step: windows per batch
  int window = 64;                    // frames per window
  int steps = 3;                      // timed training steps (after one warm-up)
  int forward_batch = 256;            // encode + decode: windows per call
  int forward_repeats = 2;            // timed encode + decode calls (after one warm-up)
  double commit = 0.02;               // commitment weight
  double lr = 2e-4;                   // AdamW learning rate (T2M-GPT's)
  uint64_t seed = 0;                  // weights and random features
};

struct SameWorkSpeed {
  int width = 0;
  int64_t parameters = 0;
  double seconds_per_step = 0;  // training step: forward, loss, backward, AdamW
  double step_frames_per_s = 0;
  double forward_frames_per_s = 0;  // encode + nearest codes + decode, no gradient
};

struct SameWorkResult {
  int threads = 0;
  SameWorkOptions options;
  std::vector<SameWorkSpeed> models;
  // {"threads", "batch", "window", "forward_batch", "codes", "depth", "down_t", "models": [{"width",
  // "parameters", "seconds_per_step", "step_frames_per_s", "forward_frames_per_s"}]}, the keys
  // bench/hoi_tokenizer_torch.py prints too.
  nlohmann::json to_json() const;
};

// Times every width; features are random normals (the work does not depend on the values).
// Progress lines go to stderr.
SameWorkResult run_same_work_bench(const SameWorkOptions& options);

}  // namespace hoi::tokenizer
