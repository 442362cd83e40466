#include "hoi/tokenizer/quantizer.h"

#include <torch/torch.h>

#include "hoi/core/error.h"

namespace hoi::tokenizer {

EmaQuantizerImpl::EmaQuantizerImpl(int64_t codes, int64_t dim, double decay, double dead_ratio)
    : codes_(codes), dim_(dim), decay_(decay), dead_ratio_(dead_ratio) {
  check(codes > 1 && dim > 0, "EmaQuantizer: needs at least 2 codes of positive width");
  codebook_ = register_buffer("codebook", torch::zeros({codes, dim}));
  code_sum_ = register_buffer("code_sum", torch::zeros({codes, dim}));
  code_count_ = register_buffer("code_count", torch::zeros({codes}));
  initialised_ = register_buffer("initialised", torch::zeros({1}, torch::kBool));
}

namespace {
// `n` rows of z, shuffled, repeated (with a little noise) when z has fewer rows than n.
torch::Tensor random_rows(const torch::Tensor& z, int64_t n) {
  torch::Tensor src = z;
  if (z.size(0) < n) {
    const int64_t reps = (n + z.size(0) - 1) / z.size(0);
    const double std = 0.01 / std::sqrt(static_cast<double>(z.size(1)));
    src = z.repeat({reps, 1});
    src = src + torch::randn_like(src) * std;
  }
  return src.index_select(0, torch::randperm(src.size(0), torch::TensorOptions().device(z.device())).narrow(0, 0, n));
}
}  // namespace

torch::Tensor EmaQuantizerImpl::nearest(const torch::Tensor& z) const {
  check(z.dim() == 2 && z.size(1) == dim_,
        "EmaQuantizer: expects latents [N, " + std::to_string(dim_) + "], got " + c10::str(z.sizes()));
  torch::NoGradGuard ng;
  auto zf = z.to(codebook_.dtype());
  // ||z||^2 - 2 z.c + ||c||^2; the ||z||^2 term does not change the argmin.
  auto d = codebook_.pow(2).sum(1).unsqueeze(0) - 2 * torch::mm(zf, codebook_.t());
  return d.argmin(1);
}

torch::Tensor EmaQuantizerImpl::lookup(const torch::Tensor& ids) const {
  if (ids.numel() > 0) {
    const int64_t lo = ids.min().item<int64_t>(), hi = ids.max().item<int64_t>();
    check(lo >= 0 && hi < codes_, "EmaQuantizer: code id " + std::to_string(lo < 0 ? lo : hi) +
                                      " is outside the codebook of " + std::to_string(codes_) + " codes");
  }
  return torch::embedding(codebook_, ids.to(torch::kLong));
}

torch::Tensor EmaQuantizerImpl::all_rows(const torch::Tensor& z, int64_t streams) const {
  if (!distributed()) return z;
  check(streams >= 1 && z.size(0) % streams == 0,
        "EmaQuantizer: " + std::to_string(z.size(0)) + " rows do not split into " + std::to_string(streams) +
            " streams");
  std::vector<torch::Tensor> blocks;
  for (auto& block : z.chunk(streams, 0))
    for (auto& part : comm_->all_gather(block.contiguous())) blocks.push_back(part);
  return torch::cat(blocks);
}

void EmaQuantizerImpl::update(const torch::Tensor& z, const torch::Tensor& codes, int64_t streams) {
  torch::NoGradGuard ng;
  auto zf = z.detach().to(codebook_.dtype());
  auto onehot = torch::zeros({codes_, zf.size(0)}, zf.options());
  onehot.scatter_(0, codes.view({1, -1}), 1.0);
  auto sum = torch::mm(onehot, zf);  // [K, D]
  auto count = onehot.sum(1);        // [K]
  double rows = static_cast<double>(zf.size(0));
  if (distributed()) {
    std::vector<torch::Tensor> t{sum, count};
    comm_->all_reduce_sum(t);
    rows = dist::sum(*comm_, rows);
  }
  code_sum_.mul_(decay_).add_(sum, 1 - decay_);
  code_count_.mul_(decay_).add_(count, 1 - decay_);
  const double threshold = dead_ratio_ * rows / static_cast<double>(codes_);
  auto usage = (code_count_ >= threshold).to(zf.dtype()).unsqueeze(1);
  auto updated = code_sum_ / code_count_.clamp_min(1e-5).unsqueeze(1);
  const bool any_dead = (usage == 0).any().item<bool>();  // the same on every rank (summed counts)
  auto fresh = random_rows(all_rows(zf, streams), codes_);
  codebook_.copy_(usage * updated + (1 - usage) * fresh);
  if (distributed() && any_dead) {
    std::vector<torch::Tensor> t{codebook_};
    comm_->broadcast(t, 0);
  }
}

QuantizerOutput EmaQuantizerImpl::forward(const torch::Tensor& z, int64_t streams) {
  check(z.dim() == 2 && z.size(1) == dim_,
        "EmaQuantizer: expects latents [N, " + std::to_string(dim_) + "], got " + c10::str(z.sizes()));
  if (is_training() && !initialised()) {
    torch::NoGradGuard ng;
    codebook_.copy_(random_rows(all_rows(z.detach().to(codebook_.dtype()), streams), codes_));
    if (distributed()) {
      std::vector<torch::Tensor> t{codebook_};
      comm_->broadcast(t, 0);
    }
    code_sum_.copy_(codebook_);
    code_count_.fill_(1.0);
    initialised_.fill_(true);
  }
  QuantizerOutput out;
  out.codes = nearest(z);
  if (is_training()) update(z, out.codes, streams);
  auto q = torch::embedding(codebook_, out.codes).to(z.dtype());
  out.commit = (z - q.detach()).pow(2).mean();
  out.quantized = z + (q - z).detach();
  {
    torch::NoGradGuard ng;
    auto hist = torch::bincount(out.codes, {}, codes_).to(torch::kFloat64);
    auto p = hist / hist.sum().clamp_min(1);
    out.perplexity = torch::exp(-(p * (p + 1e-10).log()).sum());
  }
  return out;
}

}  // namespace hoi::tokenizer
