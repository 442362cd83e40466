// Inverted dropout with a mask hashed from one seed: the same result as torch::dropout in
// distribution (each element zeroed with probability p, the rest scaled by 1 / (1 - p)), at a
// fraction of its cost on the CPU, where LibTorch draws every element's Bernoulli variable one at
// a time (docs/benchmarks.md, "Dropout").
#pragma once
#include <torch/types.h>

namespace hoi {

// `x` unchanged when !training or p == 0; zeros when p == 1. For a float CPU tensor the mask is
// hashed in parallel from one 64-bit seed drawn from torch's default generator (so
// torch::manual_seed makes it reproducible, and an exactly resumed run draws the same masks), p
// rounded to a multiple of 1/65536; other tensors go through torch::dropout. Differentiable in
// `x` (the gradient is the mask). Throws hoi::Error unless 0 <= p <= 1.
torch::Tensor dropout(const torch::Tensor& x, double p, bool training);

}  // namespace hoi
