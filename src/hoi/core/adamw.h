// AdamW (decoupled weight decay) with its state kept by parameter name, and the warm-up + cosine
// learning-rate schedule: what every trainer of the project (tokenizer, evaluator) steps with, so
// train_state.safetensors saves and resumes exactly.
#pragma once
#include <torch/nn/module.h>

#include <cstdint>
#include <map>
#include <string>
#include <vector>

namespace hoi {

struct AdamWOptions {
  double beta1 = 0.9;
  double beta2 = 0.999;
  double eps = 1e-8;
  bool decay_matrices_only = false;  // true: weight decay on parameters of rank > 1 only (not biases, norms)
};

class AdamW {
 public:
  explicit AdamW(const torch::nn::Module& model, AdamWOptions options = {});
  void step(double lr, double weight_decay);
  int64_t steps() const { return t_; }
  // "m.<param>", "v.<param>" (CPU, contiguous) and the step "t".
  std::map<std::string, torch::Tensor> state() const;
  // Throws hoi::Error naming `source` when a moment is missing or mis-shaped, or "t" is missing.
  void load_state(const std::map<std::string, torch::Tensor>& state, const std::string& source);

 private:
  std::vector<std::string> names_;
  std::vector<torch::Tensor> params_, m_, v_;
  AdamWOptions o_;
  int64_t t_ = 0;
};

// Linear warm-up over `warmup` steps to `peak`, then cosine decay to peak · min_ratio at `steps`.
double warmup_cosine_lr(double peak, int64_t warmup, int64_t steps, double min_ratio, int64_t step);

}  // namespace hoi
