// `hoigpt tokenizer bench`: seconds per training step of tokenizer presets, and the encode +
// decode throughput of a model folder with nearest codes, with its code search and with its
// decode-time refinement, measured in one run.
#pragma once
#include <nlohmann/json_fwd.hpp>

#include <cstdint>
#include <string>
#include <vector>

namespace hoi::tokenizer {

struct TokenizerBenchOptions {
  std::string data_dir;   // dataset: windows from its training split, sequences from its test split
  std::string model_dir;  // model folder for the codec timing (empty: a random small model)
  std::vector<std::string> presets{"small", "paper"};  // presets whose training step is timed (random weights)
  int steps = 3;                                       // timed training steps per preset (after one warm-up)
  int sequences = 64;                                  // sequences encoded and decoded
  int paper_batch = 32;  // batch of the paper preset's step (the paper trains at 256 on GPUs)
  uint64_t seed = 0;     // the training steps' seed
};

// One preset's training step: forward, losses, backward and AdamW (trainer.h's training_step).
struct TrainStepSpeed {
  std::string preset;
  int64_t parameters = 0;
  int batch = 0, window = 0;
  double seconds_per_step = 0, frames_per_s = 0;
};

// Encoding and decoding every sequence once with one setting.
struct CodecSpeed {
  std::string key;    // "codec" (nearest codes, no refinement), "codec_searched", "codec_refined"
  std::string model;  // the folder, or "small (random weights)"
  int64_t sequences = 0, frames = 0;
  double seconds = 0, frames_per_s = 0;
  int refine_steps = 0, search_sweeps = 0;
  // With the search: its candidate decodes (calls, frames) and the seconds of decoding and of
  // measuring the candidates (SearchReport), summed over the sequences.
  int64_t search_decodes = 0, search_decoded_frames = 0;
  double search_decode_seconds = 0, search_measure_seconds = 0, search_pose_seconds = 0, search_volume_seconds = 0;
};

struct TokenizerBenchResult {
  std::string data;
  int threads = 0;
  std::vector<TrainStepSpeed> train_step;
  std::vector<CodecSpeed> codec;  // the network alone, then with the folder's search and refinement where it has them
  // {"data", "threads", "train_step": [{"preset", "parameters", "batch", "window",
  // "seconds_per_step", "frames_per_s"}], and one object per codec setting under its key:
  // {"model", "sequences", "frames", "seconds", "frames_per_s", "refine_steps", "search_sweeps"}, and with the
  // search "search_decodes", "search_decoded_frames", "search_decode_seconds", "search_measure_seconds" (of it
  // "search_pose_seconds" and "search_volume_seconds")}.
  nlohmann::json to_json() const;
};

// Runs every measurement; progress lines go to stderr.
TokenizerBenchResult run_tokenizer_bench(const TokenizerBenchOptions& options);

struct SplitData;
// One preset's training step on windows of `train` (random weights; after one warm-up, the mean
// of `steps`): window and batch 0 keep the preset's.
TrainStepSpeed time_training_step(const std::string& preset, int window, int batch, int steps, uint64_t seed,
                                  const SplitData& train);

}  // namespace hoi::tokenizer
