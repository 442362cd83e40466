#include "hoi/io/module_tensors.h"

#include <torch/torch.h>

#include <set>

#include "hoi/core/error.h"

namespace hoi::io {

std::map<std::string, torch::Tensor> module_tensors(const torch::nn::Module& module) {
  std::map<std::string, torch::Tensor> out;
  for (const auto& p : module.named_parameters(true)) out[p.key()] = p.value().detach().cpu().contiguous();
  for (const auto& b : module.named_buffers(true)) {
    auto t = b.value().detach().cpu();
    if (t.scalar_type() == torch::kBool) t = t.to(torch::kUInt8);
    out[b.key()] = t.contiguous();
  }
  return out;
}

void load_module_tensors(torch::nn::Module& module, const std::map<std::string, torch::Tensor>& tensors,
                         const std::string& source, const std::string& missing_hint) {
  torch::NoGradGuard ng;
  std::set<std::string> used;
  auto copy = [&](const std::string& name, torch::Tensor& dst) {
    auto it = tensors.find(name);
    if (it == tensors.end()) throw Error(source + ": tensor '" + name + "' is missing (" + missing_hint + ")");
    if (it->second.sizes() != dst.sizes())
      throw Error(source + ": tensor '" + name + "' has shape " + c10::str(it->second.sizes()) + ", the config needs " +
                  c10::str(dst.sizes()));
    if (!torch::isfinite(it->second.to(torch::kFloat64)).all().item<bool>())
      throw Error(source + ": tensor '" + name +
                  "' holds NaN or Inf values (a diverged run? retrain with a lower --lr)");
    dst.copy_(it->second.to(dst.scalar_type()));
    used.insert(name);
  };
  for (auto& p : module.named_parameters(true)) copy(p.key(), p.value());
  for (auto& b : module.named_buffers(true)) copy(b.key(), b.value());
  for (const auto& [name, t] : tensors)
    if (!used.count(name)) throw Error(source + ": unexpected tensor '" + name + "' (not part of this model)");
}

}  // namespace hoi::io
