// The T5 v1.1 / Flan-T5 encoder-decoder, with its parameters named exactly as Hugging Face names
// them (`encoder.block.0.layer.0.SelfAttention.q.weight`, …), so a checkpoint maps one to one.
// The decoder's keys and values live in an explicit DecoderCache handed in by the caller.
#pragma once
#include <torch/nn/module.h>
#include <torch/nn/modules/container/modulelist.h>
#include <torch/nn/modules/embedding.h>
#include <torch/nn/modules/linear.h>

#include <vector>

#include "hoi/lm/t5_config.h"

namespace hoi::lm {

// x [..., in] times weight [out, in]^T, as every projection of the model computes it: one or two
// rows through matrix-vector products, more through GEMM (t5.cpp says why).
torch::Tensor dense(const torch::Tensor& x, const torch::Tensor& weight);

// T5's bucket of each key-minus-query offset: exact for small offsets, log-spaced up to
// max_distance, saturating beyond. Bidirectional (encoder) spends half the buckets on positive
// offsets; causal (decoder) buckets only the past. Long tensor of the same shape.
torch::Tensor relative_position_bucket(const torch::Tensor& relative_position, bool bidirectional, int64_t num_buckets,
                                       int64_t max_distance);

// RMS norm without mean subtraction or bias, computed in fp32 (T5LayerNorm).
class T5LayerNormImpl : public torch::nn::Module {
 public:
  T5LayerNormImpl(int64_t dim, double eps);
  torch::Tensor forward(const torch::Tensor& x);
  torch::Tensor weight;

 private:
  double eps_;
};
TORCH_MODULE(T5LayerNorm);

// Keys and values of one attention layer, [B, H, T, d_kv]. A decoding cache's self-attention
// keeps them as the first T positions of buffers with room to grow (doubling), so that a step
// appends its position instead of copying the whole prefix.
struct KeyValue {
  torch::Tensor k, v;
  torch::Tensor k_room, v_room;  // [B, H, capacity, d_kv] behind k and v; undefined: none yet
  // Appends the new positions k_new, v_new [B, H, T', d_kv] (into the buffers when no gradient
  // is recorded, else by concatenation).
  void append(const torch::Tensor& k_new, const torch::Tensor& v_new);
};

// Decoding state: self-attention keys/values grow by the new positions every call, the
// cross-attention ones are computed from the encoder output once per input.
struct DecoderCache {
  std::vector<KeyValue> self;   // one per decoder block
  std::vector<KeyValue> cross;  // one per decoder block
  int64_t length = 0;           // decoder positions already cached
  // The decoder's position bias by distance, [1, H, 1, n]: column n - 1 - d holds distance d, so
  // a step at position p reads its keys' bias as the last p + 1 columns (T5Stack grows it).
  torch::Tensor bias_by_distance;
  // Keeps the batch rows `rows` (a Long tensor of row indices), e.g. the surviving beams.
  void select_rows(const torch::Tensor& rows);
};

class T5AttentionImpl : public torch::nn::Module {
 public:
  T5AttentionImpl(const T5Config& c, bool has_relative_bias, bool bidirectional);
  // Relative position bias [1, H, q_len, k_len] for queries at positions offset … offset+q_len-1.
  torch::Tensor compute_bias(int64_t q_len, int64_t k_len, int64_t offset) const;
  // x [B, Tq, D]. Self-attention: `memory` undefined; with `cache` the new keys/values are appended.
  // Cross-attention: `memory` [B, Ts, D] is the encoder output; with `cache` its keys/values are
  // computed on the first call and reused. `bias` [1|B, H|1, Tq|1, Tk] holds position bias and masks.
  torch::Tensor forward(const torch::Tensor& x, const torch::Tensor& memory, const torch::Tensor& bias,
                        KeyValue* cache);

  torch::nn::Linear q{nullptr}, k{nullptr}, v{nullptr}, o{nullptr};
  torch::nn::Embedding relative_attention_bias{nullptr};

 private:
  torch::Tensor heads(const torch::Tensor& x) const;  // [B, T, H*dk] -> [B, H, T, dk]
  int64_t n_heads_, d_kv_, num_buckets_, max_distance_;
  bool bidirectional_;
  double dropout_;
};
TORCH_MODULE(T5Attention);

// Pre-norm residual sub-layers of a block: layer_norm -> attention / feed-forward -> dropout -> + x.
class T5LayerSelfAttentionImpl : public torch::nn::Module {
 public:
  T5LayerSelfAttentionImpl(const T5Config& c, bool has_relative_bias, bool bidirectional);
  torch::Tensor forward(const torch::Tensor& x, const torch::Tensor& bias, KeyValue* cache);
  T5Attention SelfAttention{nullptr};
  T5LayerNorm layer_norm{nullptr};

 private:
  double dropout_;
};
TORCH_MODULE(T5LayerSelfAttention);

class T5LayerCrossAttentionImpl : public torch::nn::Module {
 public:
  explicit T5LayerCrossAttentionImpl(const T5Config& c);
  torch::Tensor forward(const torch::Tensor& x, const torch::Tensor& memory, const torch::Tensor& bias,
                        KeyValue* cache);
  T5Attention EncDecAttention{nullptr};
  T5LayerNorm layer_norm{nullptr};

 private:
  double dropout_;
};
TORCH_MODULE(T5LayerCrossAttention);

// wi_0 (activated) * wi_1 -> wo when gated; wi -> activation -> wo otherwise.
class T5DenseActDenseImpl : public torch::nn::Module {
 public:
  explicit T5DenseActDenseImpl(const T5Config& c);
  torch::Tensor forward(const torch::Tensor& x);
  torch::nn::Linear wi{nullptr}, wi_0{nullptr}, wi_1{nullptr}, wo{nullptr};

 private:
  std::string act_;
  double dropout_;
};
TORCH_MODULE(T5DenseActDense);

class T5LayerFFImpl : public torch::nn::Module {
 public:
  explicit T5LayerFFImpl(const T5Config& c);
  torch::Tensor forward(const torch::Tensor& x);
  T5DenseActDense DenseReluDense{nullptr};
  T5LayerNorm layer_norm{nullptr};

 private:
  double dropout_;
};
TORCH_MODULE(T5LayerFF);

// One block: `layer` = [self-attention, (cross-attention,) feed-forward].
class T5BlockImpl : public torch::nn::Module {
 public:
  T5BlockImpl(const T5Config& c, bool is_decoder, bool has_relative_bias);
  torch::Tensor forward(const torch::Tensor& x, const torch::Tensor& self_bias, const torch::Tensor& memory,
                        const torch::Tensor& cross_bias, KeyValue* self_cache, KeyValue* cross_cache);
  torch::nn::ModuleList layer{nullptr};
  T5LayerSelfAttention self_attention{nullptr};
  T5LayerCrossAttention cross_attention{nullptr};
  T5LayerFF feed_forward{nullptr};
};
TORCH_MODULE(T5Block);

class T5StackImpl : public torch::nn::Module {
 public:
  T5StackImpl(const T5Config& c, bool is_decoder);
  // Encoder: embeds [B, T, D], mask [B, T] (1 = token). Decoder: embeds of the new positions, the
  // encoder output and its mask, and optionally the cache (positions continue from cache->length).
  torch::Tensor forward(const torch::Tensor& embeds, const torch::Tensor& mask, const torch::Tensor& memory,
                        const torch::Tensor& memory_mask, DecoderCache* cache);
  torch::nn::ModuleList block{nullptr};
  T5LayerNorm final_layer_norm{nullptr};

 private:
  std::vector<T5Block> blocks_;
  bool is_decoder_;
  double dropout_;
};
TORCH_MODULE(T5Stack);

// T5ForConditionalGeneration.
class T5ModelImpl : public torch::nn::Module {
 public:
  explicit T5ModelImpl(const T5Config& c);
  const T5Config& config() const { return config_; }

  // ids [B, Ts] (Long), mask [B, Ts] (1 = token, 0 = padding) -> [B, Ts, D].
  torch::Tensor encode(const torch::Tensor& ids, const torch::Tensor& mask);
  // Decoder ids [B, Td] -> logits [B, Td, V] (fp32). With `cache`, ids are the positions after
  // cache->length and the cache is extended.
  torch::Tensor decode(const torch::Tensor& decoder_ids, const torch::Tensor& memory, const torch::Tensor& memory_mask,
                       DecoderCache* cache = nullptr);
  torch::Tensor forward(const torch::Tensor& ids, const torch::Tensor& mask, const torch::Tensor& decoder_ids);
  // Mean cross-entropy of `labels` [B, Td] (-100 = ignored) under teacher forcing; the decoder input
  // is the labels shifted right behind decoder_start_token_id.
  torch::Tensor loss(const torch::Tensor& ids, const torch::Tensor& mask, const torch::Tensor& labels);
  DecoderCache new_cache() const;

  // Random weights with Hugging Face's T5 initialisation (scaled normals, norms at 1).
  void reset_parameters(uint64_t seed);
  // Grows or shrinks the vocabulary (shared embedding and lm_head); new rows get the mean of the old
  // rows, so added tokens start as an "average" token rather than as noise.
  void resize_vocab(int64_t vocab_size);

  torch::nn::Embedding shared{nullptr};
  T5Stack encoder{nullptr}, decoder{nullptr};
  torch::nn::Linear lm_head{nullptr};  // absent when tie_word_embeddings

 private:
  torch::Tensor head(const torch::Tensor& hidden);
  T5Config config_;
};
TORCH_MODULE(T5Model);

// Teacher-forcing decoder input: labels shifted right, start token first, -100 replaced by pad.
torch::Tensor shift_right(const torch::Tensor& labels, int64_t start_id, int64_t pad_id);

}  // namespace hoi::lm
