// T5 v1.1 / Flan-T5 sizes and options, read and written with Hugging Face's config.json keys so a
// downloaded folder loads unchanged and a folder we save loads in `transformers`.
#pragma once
#include <nlohmann/json_fwd.hpp>

#include <cstdint>
#include <string>
#include <vector>

namespace hoi::lm {

struct T5Config {
  int64_t vocab_size = 32128;                     // rows of the shared embedding and of lm_head
  int64_t d_model = 768;                          // hidden width
  int64_t d_kv = 64;                              // width of one attention head
  int64_t d_ff = 2048;                            // feed-forward width
  int64_t num_layers = 12;                        // encoder blocks
  int64_t num_decoder_layers = 12;                // decoder blocks
  int64_t num_heads = 12;                         // attention heads
  int64_t relative_attention_num_buckets = 32;    // position buckets (half per direction in the encoder)
  int64_t relative_attention_max_distance = 128;  // distance beyond which buckets saturate
  double dropout_rate = 0.1;                      // dropout on every residual branch, in training only
  double layer_norm_epsilon = 1e-6;               // RMS norm epsilon
  std::string feed_forward_proj =
      "gated-gelu";                  // "gated-gelu" (v1.1, Flan) | "relu" (original T5) | "gated-relu" | "gated-silu"
  bool tie_word_embeddings = false;  // true: lm_head is the shared embedding and outputs are scaled by d_model^-0.5
  int64_t pad_token_id = 0;
  int64_t eos_token_id = 1;
  int64_t decoder_start_token_id = 0;  // T5 starts decoding from pad
  double initializer_factor = 1.0;     // scale of the random initialisation (HF's `initializer_factor`)

  bool gated() const { return feed_forward_proj.rfind("gated-", 0) == 0; }
  // "gelu_new" (tanh approximation), "relu" or "silu": the activation of the feed-forward.
  std::string activation() const;
  int64_t inner_dim() const { return num_heads * d_kv; }
  // Throws hoi::Error naming `source` and the field when a value is out of range.
  void validate(const std::string& source) const;
};

// `tiny` (tests), `small` (trains on CPU), `base` (Flan-T5-Base sizes).
T5Config t5_preset(const std::string& name);
std::vector<std::string> t5_preset_names();

nlohmann::json to_hf_json(const T5Config& c);
// Reads Hugging Face's keys (num_decoder_layers defaults to num_layers, feed_forward_proj to "relu"
// and tie_word_embeddings to true, as in `transformers`); other keys are ignored.
T5Config t5_config_from_hf_json(const nlohmann::json& j, const std::string& source);

}  // namespace hoi::lm
