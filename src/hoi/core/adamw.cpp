#include "hoi/core/adamw.h"

#include <torch/torch.h>

#include <cmath>

#include "hoi/core/error.h"

namespace hoi {

AdamW::AdamW(const torch::nn::Module& model, AdamWOptions options) : o_(options) {
  for (const auto& p : model.named_parameters(true)) {
    names_.push_back(p.key());
    params_.push_back(p.value());
    m_.push_back(torch::zeros_like(p.value()));
    v_.push_back(torch::zeros_like(p.value()));
  }
}

void AdamW::step(double lr, double weight_decay) {
  torch::NoGradGuard ng;
  ++t_;
  const double c1 = 1 - std::pow(o_.beta1, static_cast<double>(t_)),
               c2 = 1 - std::pow(o_.beta2, static_cast<double>(t_));
  for (size_t i = 0; i < params_.size(); ++i) {
    auto& p = params_[i];
    if (!p.grad().defined()) continue;
    const auto& g = p.grad();
    m_[i].mul_(o_.beta1).add_(g, 1 - o_.beta1);
    v_[i].mul_(o_.beta2).addcmul_(g, g, 1 - o_.beta2);
    if (weight_decay > 0 && (!o_.decay_matrices_only || p.dim() > 1)) p.mul_(1 - lr * weight_decay);
    p.addcdiv_(m_[i], (v_[i] / c2).sqrt_().add_(o_.eps), -lr / c1);
  }
}

std::map<std::string, torch::Tensor> AdamW::state() const {
  std::map<std::string, torch::Tensor> s;
  for (size_t i = 0; i < names_.size(); ++i) {
    s["m." + names_[i]] = m_[i].detach().cpu().contiguous();
    s["v." + names_[i]] = v_[i].detach().cpu().contiguous();
  }
  s["t"] = torch::full({1}, t_, torch::kInt64);
  return s;
}

void AdamW::load_state(const std::map<std::string, torch::Tensor>& state, const std::string& source) {
  torch::NoGradGuard ng;
  auto get = [&](const std::string& k, const torch::Tensor& like) {
    auto it = state.find(k);
    check(it != state.end(), source + ": optimizer state '" + k + "' is missing; the run cannot be resumed");
    check(it->second.sizes() == like.sizes(), source + ": optimizer state '" + k + "' has the wrong shape");
    return it->second.to(like.scalar_type());
  };
  for (size_t i = 0; i < names_.size(); ++i) {
    m_[i].copy_(get("m." + names_[i], m_[i]));
    v_[i].copy_(get("v." + names_[i], v_[i]));
  }
  auto it = state.find("t");
  check(it != state.end() && it->second.numel() == 1, source + ": optimizer step 't' is missing");
  t_ = it->second.item<int64_t>();
}

double warmup_cosine_lr(double peak, int64_t warmup, int64_t steps, double min_ratio, int64_t step) {
  if (step < warmup) return peak * static_cast<double>(step + 1) / static_cast<double>(warmup);
  const double p = std::min(1.0, static_cast<double>(step - warmup) / std::max<double>(1, steps - warmup));
  return peak * (min_ratio + (1 - min_ratio) * 0.5 * (1 + std::cos(M_PI * p)));
}

}  // namespace hoi
