#include "hoi/lm/t5.h"

#include <ATen/ATen.h>
#include <ATen/CPUGeneratorImpl.h>
#include <torch/nn/init.h>
#include <torch/utils.h>

#include <algorithm>
#include <cmath>
#include <limits>

#include "hoi/core/dropout.h"
#include "hoi/core/error.h"

namespace hoi::lm {

namespace F = torch::nn::functional;

torch::Tensor relative_position_bucket(const torch::Tensor& relative_position, bool bidirectional, int64_t num_buckets,
                                       int64_t max_distance) {
  auto rel = relative_position.to(torch::kLong);
  auto buckets = torch::zeros_like(rel);
  if (bidirectional) {
    num_buckets /= 2;
    buckets = buckets + (rel > 0).to(torch::kLong) * num_buckets;
    rel = rel.abs();
  } else {
    rel = -torch::clamp_max(rel, 0);
  }
  const int64_t max_exact = num_buckets / 2;
  auto is_small = rel < max_exact;
  // log-spaced between max_exact and max_distance; the log of 0 is never selected (is_small)
  auto large = (torch::log(rel.to(torch::kFloat) / static_cast<float>(max_exact)) /
                std::log(static_cast<double>(max_distance) / static_cast<double>(max_exact)) *
                static_cast<double>(num_buckets - max_exact));
  large = torch::nan_to_num(large, 0.0, 0.0, 0.0).to(torch::kLong) + max_exact;
  large = torch::clamp_max(large, num_buckets - 1);
  return buckets + torch::where(is_small, rel, large);
}

// x [..., in] times weight [out, in]^T. One row (batch-1 decoding) goes through a matrix-vector
// product: OpenBLAS's GEMM with a single row ran 5-6x slower than its GEMV on these shapes
// (384x384: 46 vs 8 us; 5248x384: 379 vs 71 us, one thread), and batch-1 decoding is nothing
// but such products. Two rows (batch-1 decoding with classifier-free guidance) go through two:
// a two-row GEMM still took longer than two passes over the weight (docs/benchmarks.md,
// "Threads"); from four rows on GEMM wins.
torch::Tensor dense(const torch::Tensor& x, const torch::Tensor& weight) {
  const int64_t rows = x.numel() / std::max<int64_t>(x.size(-1), 1);
  const bool recorded = at::GradMode::is_enabled() && (x.requires_grad() || weight.requires_grad());
  if (rows != 1 && (rows != 2 || recorded)) return at::linear(x, weight);
  auto shape = x.sizes().vec();
  shape.back() = weight.size(0);
  if (rows == 1) return at::mv(weight, x.reshape({-1})).view(shape);
  const auto x2 = x.reshape({2, -1});
  auto y = torch::empty({2, weight.size(0)}, x.options());
  for (int64_t r = 0; r < 2; ++r) {
    auto row = y[r];
    at::mv_out(row, weight, x2[r]);
  }
  return y.view(shape);
}

// ---- norm -----------------------------------------------------------------------------------

T5LayerNormImpl::T5LayerNormImpl(int64_t dim, double eps) : eps_(eps) {
  weight = register_parameter("weight", torch::ones({dim}));
}

torch::Tensor T5LayerNormImpl::forward(const torch::Tensor& x) {
  auto variance = x.to(torch::kFloat).pow(2).mean(-1, /*keepdim=*/true);
  auto h = x.to(torch::kFloat) * torch::rsqrt(variance + eps_);
  if (weight.scalar_type() == torch::kHalf || weight.scalar_type() == torch::kBFloat16) h = h.to(weight.scalar_type());
  return weight * h;
}

// ---- attention ------------------------------------------------------------------------------

T5AttentionImpl::T5AttentionImpl(const T5Config& c, bool has_relative_bias, bool bidirectional)
    : n_heads_(c.num_heads),
      d_kv_(c.d_kv),
      num_buckets_(c.relative_attention_num_buckets),
      max_distance_(c.relative_attention_max_distance),
      bidirectional_(bidirectional),
      dropout_(c.dropout_rate) {
  auto lin = [&](const char* name, int64_t in, int64_t out) {
    return register_module(name, torch::nn::Linear(torch::nn::LinearOptions(in, out).bias(false)));
  };
  q = lin("q", c.d_model, c.inner_dim());
  k = lin("k", c.d_model, c.inner_dim());
  v = lin("v", c.d_model, c.inner_dim());
  o = lin("o", c.inner_dim(), c.d_model);
  if (has_relative_bias)
    relative_attention_bias =
        register_module("relative_attention_bias", torch::nn::Embedding(c.relative_attention_num_buckets, c.num_heads));
}

torch::Tensor T5AttentionImpl::compute_bias(int64_t q_len, int64_t k_len, int64_t offset) const {
  auto opts = torch::TensorOptions().dtype(torch::kLong).device(relative_attention_bias->weight.device());
  auto query = torch::arange(offset, offset + q_len, opts).unsqueeze(1);  // [q, 1]
  auto key = torch::arange(k_len, opts).unsqueeze(0);                     // [1, k]
  auto buckets = relative_position_bucket(key - query, bidirectional_, num_buckets_, max_distance_);
  auto values = torch::embedding(relative_attention_bias->weight, buckets);  // [q, k, H]
  return values.permute({2, 0, 1}).unsqueeze(0);                             // [1, H, q, k]
}

torch::Tensor T5AttentionImpl::heads(const torch::Tensor& x) const {
  return x.view({x.size(0), x.size(1), n_heads_, d_kv_}).transpose(1, 2);
}

torch::Tensor T5AttentionImpl::forward(const torch::Tensor& x, const torch::Tensor& memory, const torch::Tensor& bias,
                                       KeyValue* cache) {
  const int64_t B = x.size(0), Tq = x.size(1);
  auto qh = heads(dense(x, q->weight));  // [B, H, Tq, dk]
  torch::Tensor kh, vh;
  if (memory.defined()) {  // cross-attention: keys/values of the encoder output, once per input
    if (cache && cache->k.defined()) {
      kh = cache->k;
      vh = cache->v;
    } else {
      kh = heads(dense(memory, k->weight));
      vh = heads(dense(memory, v->weight));
      if (cache) {
        cache->k = kh;
        cache->v = vh;
      }
    }
  } else {
    kh = heads(dense(x, k->weight));
    vh = heads(dense(x, v->weight));
    if (cache) {
      cache->append(kh, vh);
      kh = cache->k;
      vh = cache->v;
    }
  }
  // One query row per head (a decoding step): the products as broadcast multiply-and-sum, which
  // the element-wise kernels vectorise, where a matrix product per head would pack each head's
  // keys first; more rows: batched matrix products.
  const bool one_row = Tq == 1 && !is_training();
  auto scores = one_row ? (qh * kh).sum(-1, /*keepdim=*/false).unsqueeze(2)  // [B, H, 1, Tk]
                        : torch::matmul(qh, kh.transpose(-1, -2));           // [B, H, Tq, Tk]
  // (T5 does not scale the scores by 1/sqrt(dk).)
  if (bias.defined()) scores = scores + bias;
  auto weights = torch::softmax(scores.to(torch::kFloat), -1).to(scores.scalar_type());
  weights = hoi::dropout(weights, dropout_, is_training());
  auto mixed = one_row ? (weights.transpose(-1, -2) * vh).sum(2, /*keepdim=*/true)  // [B, H, 1, dk]
                       : torch::matmul(weights, vh);
  auto out = mixed.transpose(1, 2).reshape({B, Tq, n_heads_ * d_kv_});
  return dense(out, o->weight);
}

void KeyValue::append(const torch::Tensor& k_new, const torch::Tensor& v_new) {
  if (torch::GradMode::is_enabled() &&
      (k_new.requires_grad() || v_new.requires_grad() || (k.defined() && k.requires_grad()))) {
    // Writing into a buffer would overwrite what autograd saved: concatenate instead.
    k = k.defined() ? torch::cat({k, k_new}, 2) : k_new;
    v = v.defined() ? torch::cat({v, v_new}, 2) : v_new;
    k_room = v_room = torch::Tensor();
    return;
  }
  const int64_t len = k.defined() ? k.size(2) : 0, add = k_new.size(2);
  const bool fits = k_room.defined() && k_room.size(0) == k_new.size(0) && len + add <= k_room.size(2) &&
                    k_room.scalar_type() == k_new.scalar_type() && k_room.device() == k_new.device();
  if (!fits) {
    const int64_t capacity = std::max<int64_t>(64, 2 * (len + add));
    auto grow = [&](const torch::Tensor& old, const torch::Tensor& fresh) {
      auto room = torch::empty({fresh.size(0), fresh.size(1), capacity, fresh.size(3)}, fresh.options());
      if (len > 0) room.narrow(2, 0, len).copy_(old);
      return room;
    };
    k_room = grow(k, k_new);
    v_room = grow(v, v_new);
  }
  k_room.narrow(2, len, add).copy_(k_new);
  v_room.narrow(2, len, add).copy_(v_new);
  k = k_room.narrow(2, 0, len + add);
  v = v_room.narrow(2, 0, len + add);
}

// ---- sub-layers -----------------------------------------------------------------------------

T5LayerSelfAttentionImpl::T5LayerSelfAttentionImpl(const T5Config& c, bool has_relative_bias, bool bidirectional)
    : dropout_(c.dropout_rate) {
  SelfAttention = register_module("SelfAttention", T5Attention(c, has_relative_bias, bidirectional));
  layer_norm = register_module("layer_norm", T5LayerNorm(c.d_model, c.layer_norm_epsilon));
}

torch::Tensor T5LayerSelfAttentionImpl::forward(const torch::Tensor& x, const torch::Tensor& bias, KeyValue* cache) {
  auto h = SelfAttention->forward(layer_norm->forward(x), {}, bias, cache);
  return x + hoi::dropout(h, dropout_, is_training());
}

T5LayerCrossAttentionImpl::T5LayerCrossAttentionImpl(const T5Config& c) : dropout_(c.dropout_rate) {
  EncDecAttention = register_module("EncDecAttention", T5Attention(c, false, true));
  layer_norm = register_module("layer_norm", T5LayerNorm(c.d_model, c.layer_norm_epsilon));
}

torch::Tensor T5LayerCrossAttentionImpl::forward(const torch::Tensor& x, const torch::Tensor& memory,
                                                 const torch::Tensor& bias, KeyValue* cache) {
  auto h = EncDecAttention->forward(layer_norm->forward(x), memory, bias, cache);
  return x + hoi::dropout(h, dropout_, is_training());
}

T5DenseActDenseImpl::T5DenseActDenseImpl(const T5Config& c) : act_(c.activation()), dropout_(c.dropout_rate) {
  auto lin = [&](const char* name, int64_t in, int64_t out) {
    return register_module(name, torch::nn::Linear(torch::nn::LinearOptions(in, out).bias(false)));
  };
  if (c.gated()) {
    wi_0 = lin("wi_0", c.d_model, c.d_ff);
    wi_1 = lin("wi_1", c.d_model, c.d_ff);
  } else {
    wi = lin("wi", c.d_model, c.d_ff);
  }
  wo = lin("wo", c.d_ff, c.d_model);
}

torch::Tensor T5DenseActDenseImpl::forward(const torch::Tensor& x) {
  auto act = [&](const torch::Tensor& t) {
    if (act_ == "gelu_new") return at::gelu(t, "tanh");
    if (act_ == "gelu") return at::gelu(t);
    if (act_ == "silu") return at::silu(t);
    return torch::relu(t);
  };
  auto h = wi_0 ? act(dense(x, wi_0->weight)) * dense(x, wi_1->weight) : act(dense(x, wi->weight));
  h = hoi::dropout(h, dropout_, is_training());
  return dense(h.to(wo->weight.scalar_type()), wo->weight);
}

T5LayerFFImpl::T5LayerFFImpl(const T5Config& c) : dropout_(c.dropout_rate) {
  DenseReluDense = register_module("DenseReluDense", T5DenseActDense(c));
  layer_norm = register_module("layer_norm", T5LayerNorm(c.d_model, c.layer_norm_epsilon));
}

torch::Tensor T5LayerFFImpl::forward(const torch::Tensor& x) {
  return x + hoi::dropout(DenseReluDense->forward(layer_norm->forward(x)), dropout_, is_training());
}

// ---- blocks and stacks ----------------------------------------------------------------------

T5BlockImpl::T5BlockImpl(const T5Config& c, bool is_decoder, bool has_relative_bias) {
  layer = register_module("layer", torch::nn::ModuleList());
  self_attention = T5LayerSelfAttention(c, has_relative_bias, !is_decoder);
  layer->push_back(self_attention);
  if (is_decoder) {
    cross_attention = T5LayerCrossAttention(c);
    layer->push_back(cross_attention);
  }
  feed_forward = T5LayerFF(c);
  layer->push_back(feed_forward);
}

torch::Tensor T5BlockImpl::forward(const torch::Tensor& x, const torch::Tensor& self_bias, const torch::Tensor& memory,
                                   const torch::Tensor& cross_bias, KeyValue* self_cache, KeyValue* cross_cache) {
  auto h = self_attention->forward(x, self_bias, self_cache);
  if (cross_attention) h = cross_attention->forward(h, memory, cross_bias, cross_cache);
  return feed_forward->forward(h);
}

T5StackImpl::T5StackImpl(const T5Config& c, bool is_decoder) : is_decoder_(is_decoder), dropout_(c.dropout_rate) {
  block = register_module("block", torch::nn::ModuleList());
  const int64_t n = is_decoder ? c.num_decoder_layers : c.num_layers;
  for (int64_t i = 0; i < n; ++i) {
    blocks_.emplace_back(c, is_decoder, /*has_relative_bias=*/i == 0);
    block->push_back(blocks_.back());
  }
  final_layer_norm = register_module("final_layer_norm", T5LayerNorm(c.d_model, c.layer_norm_epsilon));
}

namespace {
// The dtype's lowest finite value: what masked positions get added (as Hugging Face does).
double lowest(torch::ScalarType dtype) {
  switch (dtype) {
    case torch::kDouble: return std::numeric_limits<double>::lowest();
    case torch::kBFloat16: return -3.3895313892515355e38;
    case torch::kHalf: return -65504.0;
    default: return std::numeric_limits<float>::lowest();
  }
}
// Additive mask [B, 1, 1, T] from a 0/1 mask [B, T]: 0 where attended, lowest() where not.
torch::Tensor additive_mask(const torch::Tensor& mask, torch::ScalarType dtype) {
  auto m = mask.to(dtype).unsqueeze(1).unsqueeze(2);
  return (1.0 - m) * lowest(dtype);
}
}  // namespace

torch::Tensor T5StackImpl::forward(const torch::Tensor& embeds, const torch::Tensor& mask, const torch::Tensor& memory,
                                   const torch::Tensor& memory_mask, DecoderCache* cache) {
  const auto dtype = embeds.scalar_type();
  const int64_t Tq = embeds.size(1);
  const int64_t offset = cache ? cache->length : 0;
  const int64_t Tk = offset + Tq;
  // Block 0 owns the position bias; every block reuses it with the masks already added. A
  // decoding step's bias depends on its keys' distances only: read from the cache's table.
  const auto& attention = blocks_[0]->self_attention->SelfAttention;
  torch::Tensor self_bias;
  if (is_decoder_ && cache && Tq == 1) {
    auto& table = cache->bias_by_distance;
    if (!table.defined() || table.size(-1) < Tk || table.scalar_type() != dtype) {
      const int64_t n = std::max<int64_t>(64, 2 * Tk);
      table = attention->compute_bias(1, n, n - 1).to(dtype);  // keys 0 … n-1 from the last: distance n-1-j
    }
    self_bias = table.narrow(-1, table.size(-1) - Tk, Tk);
  } else {
    self_bias = attention->compute_bias(Tq, Tk, offset).to(dtype);
  }
  torch::Tensor cross_bias;
  if (is_decoder_) {
    if (Tq > 1) {  // causal: query at offset+i sees keys 0 … offset+i
      auto opts = torch::TensorOptions().dtype(torch::kLong).device(embeds.device());
      auto future = torch::arange(Tk, opts).unsqueeze(0) > torch::arange(offset, Tk, opts).unsqueeze(1);
      self_bias = self_bias.masked_fill(future.unsqueeze(0).unsqueeze(0), lowest(dtype));
    }
    if (memory_mask.defined()) cross_bias = additive_mask(memory_mask, dtype);
  } else if (mask.defined()) {
    self_bias = self_bias + additive_mask(mask, dtype);
  }
  if (cache && cache->self.empty()) {
    cache->self.resize(blocks_.size());
    cache->cross.resize(blocks_.size());
  }
  auto h = hoi::dropout(embeds, dropout_, is_training());
  for (size_t i = 0; i < blocks_.size(); ++i)
    h = blocks_[i]->forward(h, self_bias, memory, cross_bias, cache ? &cache->self[i] : nullptr,
                            cache ? &cache->cross[i] : nullptr);
  if (cache) cache->length = Tk;
  return hoi::dropout(final_layer_norm->forward(h), dropout_, is_training());
}

void DecoderCache::select_rows(const torch::Tensor& rows) {
  for (auto& kv : self) {
    if (!kv.k.defined()) continue;
    auto r = rows.to(kv.k.device());
    kv.k = kv.k.index_select(0, r);
    kv.v = kv.v.index_select(0, r);
    kv.k_room = kv.v_room = torch::Tensor();  // the next append makes room for the new rows
  }
  for (auto& kv : cross) {
    if (!kv.k.defined()) continue;
    auto r = rows.to(kv.k.device());
    kv.k = kv.k.index_select(0, r);
    kv.v = kv.v.index_select(0, r);
  }
}

// ---- the model ------------------------------------------------------------------------------

T5ModelImpl::T5ModelImpl(const T5Config& c) : config_(c) {
  c.validate("T5 config");
  shared = register_module("shared", torch::nn::Embedding(c.vocab_size, c.d_model));
  encoder = register_module("encoder", T5Stack(c, false));
  decoder = register_module("decoder", T5Stack(c, true));
  if (!c.tie_word_embeddings)
    lm_head =
        register_module("lm_head", torch::nn::Linear(torch::nn::LinearOptions(c.d_model, c.vocab_size).bias(false)));
  reset_parameters(0);
}

DecoderCache T5ModelImpl::new_cache() const { return DecoderCache{}; }

torch::Tensor T5ModelImpl::encode(const torch::Tensor& ids, const torch::Tensor& mask) {
  return encoder->forward(shared->forward(ids), mask, {}, {}, nullptr);
}

torch::Tensor T5ModelImpl::head(const torch::Tensor& hidden) {
  if (config_.tie_word_embeddings)
    return dense(hidden * std::pow(static_cast<double>(config_.d_model), -0.5), shared->weight);
  return dense(hidden, lm_head->weight);
}

torch::Tensor T5ModelImpl::decode(const torch::Tensor& decoder_ids, const torch::Tensor& memory,
                                  const torch::Tensor& memory_mask, DecoderCache* cache) {
  auto h = decoder->forward(shared->forward(decoder_ids), {}, memory, memory_mask, cache);
  return head(h).to(torch::kFloat);
}

torch::Tensor T5ModelImpl::forward(const torch::Tensor& ids, const torch::Tensor& mask,
                                   const torch::Tensor& decoder_ids) {
  return decode(decoder_ids, encode(ids, mask), mask);
}

torch::Tensor shift_right(const torch::Tensor& labels, int64_t start_id, int64_t pad_id) {
  auto shifted = torch::full_like(labels, start_id);
  shifted.narrow(1, 1, labels.size(1) - 1).copy_(labels.narrow(1, 0, labels.size(1) - 1));
  return shifted.masked_fill(shifted == -100, pad_id);
}

torch::Tensor T5ModelImpl::loss(const torch::Tensor& ids, const torch::Tensor& mask, const torch::Tensor& labels) {
  auto logits = forward(ids, mask, shift_right(labels, config_.decoder_start_token_id, config_.pad_token_id));
  return F::cross_entropy(logits.reshape({-1, logits.size(-1)}), labels.reshape({-1}),
                          F::CrossEntropyFuncOptions().ignore_index(-100));
}

void T5ModelImpl::reset_parameters(uint64_t seed) {
  torch::NoGradGuard guard;
  auto gen = at::detail::createCPUGenerator(seed);
  const double f = config_.initializer_factor;
  const double d = static_cast<double>(config_.d_model);
  auto normal = [&](torch::Tensor& w, double std) {
    auto cpu = at::normal(0.0, std, w.sizes(), gen, torch::TensorOptions().dtype(torch::kFloat));
    w.copy_(cpu);
  };
  for (auto& p : named_parameters()) {
    const std::string& name = p.key();
    auto& w = p.value();
    auto ends = [&](const std::string& s) {
      return name.size() >= s.size() && name.compare(name.size() - s.size(), s.size(), s) == 0;
    };
    if (ends("layer_norm.weight")) {
      w.fill_(f);
    } else if (name == "shared.weight" || name == "lm_head.weight") {
      normal(w, f * 1.0);
    } else if (ends("relative_attention_bias.weight") || ends(".k.weight") || ends(".v.weight") || ends("wi.weight") ||
               ends("wi_0.weight") || ends("wi_1.weight")) {
      normal(w, f * std::pow(d, -0.5));
    } else if (ends(".q.weight")) {
      normal(w, f * std::pow(d * static_cast<double>(config_.d_kv), -0.5));
    } else if (ends(".o.weight")) {
      normal(w, f * std::pow(static_cast<double>(config_.inner_dim()), -0.5));
    } else if (ends("wo.weight")) {
      normal(w, f * std::pow(static_cast<double>(config_.d_ff), -0.5));
    } else {
      throw Error("T5 initialisation: no rule for parameter '" + name + "'");
    }
  }
}

void T5ModelImpl::resize_vocab(int64_t vocab_size) {
  check(vocab_size > std::max(config_.pad_token_id, std::max(config_.eos_token_id, config_.decoder_start_token_id)),
        "resize_vocab: " + std::to_string(vocab_size) + " rows would drop the pad/eos/start tokens");
  torch::NoGradGuard guard;
  auto grow = [&](const torch::Tensor& old) {
    const int64_t keep = std::min(old.size(0), vocab_size);
    auto fresh = old.mean(0, true).expand({vocab_size, old.size(1)}).clone();
    fresh.narrow(0, 0, keep).copy_(old.narrow(0, 0, keep));
    return fresh;
  };
  auto new_shared = grow(shared->weight);
  shared->weight.set_data(new_shared);
  shared->options.num_embeddings(vocab_size);
  if (lm_head) {
    lm_head->weight.set_data(grow(lm_head->weight));
    lm_head->options.out_features(vocab_size);
  }
  config_.vocab_size = vocab_size;
}

}  // namespace hoi::lm
