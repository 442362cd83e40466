#include "hoi/lm/bench.h"

#include <torch/optim/adamw.h>
#include <torch/utils.h>
#include <nlohmann/json.hpp>

#include <chrono>
#include <iostream>
#include <string>

#include "hoi/core/error.h"
#include "hoi/core/parallel.h"
#include "hoi/core/stopwatch.h"
#include "hoi/lm/generate.h"
#include "hoi/lm/hf_checkpoint.h"
#include "hoi/lm/t5.h"

namespace hoi::lm {

namespace {

double gemm_gflops(int n, torch::Device device) {
  auto a = torch::randn({n, n}, torch::TensorOptions().device(device));
  auto b = torch::randn({n, n}, torch::TensorOptions().device(device));
  auto c = torch::matmul(a, b);  // warm-up
  int reps = 0;
  auto t0 = std::chrono::steady_clock::now();
  while (seconds_since(t0) < 1.0 || reps < 3) {
    c = torch::matmul(a, b);
    ++reps;
  }
  (void)c.sum().item<float>();  // waits for the device
  return 2.0 * n * n * static_cast<double>(n) * reps / seconds_since(t0) / 1e9;
}

double decode_tokens_per_s(T5ModelImpl& model, int batch, int input_tokens, int tokens, bool cache) {
  std::vector<std::vector<int64_t>> inputs(batch);
  for (int b = 0; b < batch; ++b)
    for (int t = 0; t < input_tokens; ++t) inputs[b].push_back(3 + (b * 7 + t * 13) % (model.config().vocab_size - 3));
  GenerationOptions o;
  o.max_new_tokens = o.min_new_tokens = tokens;  // no early eos: every run decodes `tokens` positions
  o.use_cache = cache;
  auto t0 = std::chrono::steady_clock::now();
  auto out = generate(model, inputs, o);
  const double s = seconds_since(t0);
  return static_cast<double>(batch) * static_cast<double>(out[0][0].ids.size() + (out[0][0].finished ? 1 : 0)) / s;
}

}  // namespace

std::vector<torch::Tensor> decode_step_weights(T5ModelImpl& model) {
  std::vector<torch::Tensor> out;
  torch::Tensor head;
  for (const auto& item : model.named_parameters()) {
    const std::string& name = item.key();
    const auto& w = item.value();
    if (name == "lm_head.weight" || (name == "shared.weight" && model.config().tie_word_embeddings)) head = w;
    if (w.dim() != 2 || name.rfind("decoder.", 0) != 0 || name.find("relative_attention_bias") != std::string::npos ||
        name.find("embed_tokens") != std::string::npos || name.find("EncDecAttention.k.") != std::string::npos ||
        name.find("EncDecAttention.v.") != std::string::npos)
      continue;
    out.push_back(w.detach());
  }
  check(head.defined(), "lm bench: the model has neither lm_head.weight nor a tied shared embedding");
  out.push_back(head.detach());
  return out;
}

double decode_step_products_per_s(const std::vector<torch::Tensor>& weights, int batch, double seconds) {
  check(!weights.empty() && batch > 0, "lm bench: the decoding floor needs weights and a positive batch");
  torch::NoGradGuard no_grad;
  std::vector<torch::Tensor> inputs;
  for (const auto& w : weights) inputs.push_back(torch::randn({batch, w.size(1)}, w.options()));
  auto pass = [&] {
    torch::Tensor y;
    for (size_t i = 0; i < weights.size(); ++i) y = dense(inputs[i], weights[i]);  // as the step computes them
    return y;
  };
  auto y = pass();  // warm-up
  int reps = 0;
  const auto t0 = std::chrono::steady_clock::now();
  while (seconds_since(t0) < seconds || reps < 3) {
    y = pass();
    ++reps;
  }
  (void)y.sum().item<float>();  // waits for the device
  return reps / seconds_since(t0);
}

double t5_forward_flops(const T5Config& c, int64_t batch, int64_t source, int64_t target) {
  const double d = static_cast<double>(c.d_model), inner = static_cast<double>(c.inner_dim());
  const double ff = static_cast<double>(c.d_ff) * d * (c.gated() ? 3 : 2);
  const double attn_proj = 4 * d * inner;
  const double S = static_cast<double>(source), T = static_cast<double>(target);
  // 2 FLOPs per multiply-add; attention scores and weighted sums are 2 * q * k * inner each.
  double enc = c.num_layers * (S * (attn_proj + ff) + 2 * S * S * inner);
  double dec = c.num_decoder_layers *
               (T * (attn_proj + ff) + 2 * T * T * inner +                   // self-attention
                T * 2 * d * inner + S * 2 * d * inner + 2 * T * S * inner);  // cross (q, o; k, v of the memory)
  double head = T * d * static_cast<double>(c.vocab_size);
  return 2.0 * static_cast<double>(batch) * (enc + dec + head);
}

TrainSpeed time_training_step(T5ModelImpl& model, int batch, int source, int target, int steps, double roofline,
                              torch::Device device, const std::string& name) {
  check(batch > 0 && source > 0 && target > 0 && steps > 0,
        "lm bench: the training step needs a positive batch, source and target lengths and steps");
  model.train();
  torch::optim::AdamW opt(model.parameters(), torch::optim::AdamWOptions(1e-4));
  const int64_t V = model.config().vocab_size;
  auto ids = torch::randint(3, V, {batch, source}, torch::TensorOptions().dtype(torch::kLong).device(device));
  auto mask = torch::ones_like(ids);
  auto labels = torch::randint(3, V, {batch, target}, torch::TensorOptions().dtype(torch::kLong).device(device));
  auto one_step = [&] {
    opt.zero_grad();
    auto loss = model.loss(ids, mask, labels);
    loss.backward();
    opt.step();
    return loss.item<double>();
  };
  std::cerr << "lm bench: " << name << " training step, batch " << batch << " x (" << source << " + " << target
            << ") ..." << std::flush;
  one_step();
  auto t0 = std::chrono::steady_clock::now();
  for (int s = 0; s < steps; ++s) one_step();
  const double per_step = seconds_since(t0) / steps;
  const double flops = 3.0 * t5_forward_flops(model.config(), batch, source, target);
  const double tps = static_cast<double>(batch) * (source + target) / per_step;
  const double gflops = flops / per_step / 1e9;
  std::cerr << " " << per_step << " s/step, " << tps << " tok/s, " << gflops << " GFLOP/s\n";
  model.eval();
  return {per_step, tps, gflops, roofline > 0 ? gflops / roofline : 0.0, batch, source, target};
}

LmBenchResult run_lm_bench(const LmBenchOptions& o) {
  LmBenchResult out;
  std::cerr << "lm bench: GEMM " << o.gemm_size << "^3 ..." << std::flush;
  const double roof = gemm_gflops(o.gemm_size, o.device);
  std::cerr << " " << roof << " GFLOP/s\n";
  out.gemm_gflops = roof;
  out.gemm_size = o.gemm_size;
  out.threads = compute_threads();
  std::vector<std::pair<std::string, T5Model>> models;
  if (!o.model_dir.empty()) {
    models.emplace_back(o.model_dir, load_t5(o.model_dir, o.device));
  } else {
    for (const auto& p : o.presets) {
      T5Model m(t5_preset(p));
      m->to(o.device);
      models.emplace_back(p, m);
    }
  }
  for (auto& named : models) {
    const auto& name = named.first;
    auto& model = named.second;  // a plain reference: the lambdas below capture it (C++17 cannot capture a binding)
    ModelSpeed entry;
    entry.name = name;
    for (auto& p : model->parameters()) entry.parameters += p.numel();
    const int tokens = name == "base" ? o.base_tokens : o.small_tokens;
    const auto weights = decode_step_weights(*model);
    double weight_bytes = 0;
    for (const auto& w : weights) weight_bytes += static_cast<double>(w.numel()) * w.element_size();
    for (int b : o.batches) {
      std::cerr << "lm bench: " << name << " decode batch " << b << ", " << tokens << " tokens: cached ..."
                << std::flush;
      const double cached = decode_tokens_per_s(*model, b, o.input_tokens, tokens, true);
      std::cerr << " " << cached << " tok/s, uncached ..." << std::flush;
      const double uncached = decode_tokens_per_s(*model, b, o.input_tokens, tokens, false);
      std::cerr << " " << uncached << " tok/s, the products alone ..." << std::flush;
      const double steps = decode_step_products_per_s(weights, b);
      std::cerr << " " << steps * b << " tok/s (" << steps * weight_bytes / 1e9 << " GB/s of weights)\n";
      entry.decode.push_back({b, tokens, cached, uncached, steps * b, steps * weight_bytes / 1e9});
    }
    entry.train =
        time_training_step(*model, o.train_batch, o.train_source, o.train_target, o.train_steps, roof, o.device, name);
    model->eval();
    out.models.push_back(entry);
  }
  return out;
}

nlohmann::json LmBenchResult::to_json() const {
  nlohmann::json j{{"gemm_gflops", gemm_gflops}, {"gemm_size", gemm_size}, {"threads", threads}};
  j["models"] = nlohmann::json::array();
  for (const auto& m : models) {
    nlohmann::json e{{"name", m.name}, {"parameters", m.parameters}};
    e["decode"] = nlohmann::json::array();
    for (const auto& d : m.decode)
      e["decode"].push_back({{"batch", d.batch},
                             {"tokens", d.tokens},
                             {"cached_tokens_per_s", d.cached_tokens_per_s},
                             {"uncached_tokens_per_s", d.uncached_tokens_per_s},
                             {"speedup", d.cached_tokens_per_s / d.uncached_tokens_per_s},
                             {"floor_tokens_per_s", d.floor_tokens_per_s},
                             {"floor_gb_per_s", d.floor_gb_per_s},
                             {"of_floor", d.cached_tokens_per_s / d.floor_tokens_per_s}});
    const auto& t = m.train;
    e["train"] = {{"seconds_per_step", t.seconds_per_step},
                  {"tokens_per_s", t.tokens_per_s},
                  {"gflops", t.gflops},
                  {"roofline_fraction", t.roofline_fraction},
                  {"batch", t.batch},
                  {"source", t.source},
                  {"target", t.target}};
    j["models"].push_back(e);
  }
  return j;
}

}  // namespace hoi::lm
