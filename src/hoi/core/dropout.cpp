#include "hoi/core/dropout.h"

#include <ATen/Parallel.h>
#include <torch/torch.h>

#include <cmath>
#include <limits>

#include "hoi/core/error.h"
#include "hoi/core/splitmix.h"

namespace hoi {

torch::Tensor dropout(const torch::Tensor& x, double p, bool training) {
  check(p >= 0 && p <= 1, "dropout: the rate must lie in [0, 1], not " + std::to_string(p));
  if (!training || p == 0) return x;
  if (p == 1) return x * 0;
  if (!x.device().is_cpu() || x.scalar_type() != torch::kFloat) return torch::dropout(x, p, true);
  const auto seed = static_cast<uint64_t>(
      torch::randint(std::numeric_limits<int64_t>::max(), {1}, torch::TensorOptions(torch::kLong)).item<int64_t>());
  const auto threshold = static_cast<uint32_t>(std::lround(p * 65536.0));  // drop when a 16-bit lane < threshold
  const float scale = static_cast<float>(1.0 / (1.0 - p));
  auto mask = torch::empty(x.sizes(), torch::TensorOptions(torch::kFloat));
  float* m = mask.data_ptr<float>();
  const int64_t n = mask.numel();
  // Four 16-bit lanes per hash; blocks of 4096 hashes per task.
  at::parallel_for(0, (n + 3) / 4, 4096, [&](int64_t begin, int64_t end) {
    for (int64_t i = begin; i < end; ++i) {
      uint64_t h = splitmix64_mix(seed + static_cast<uint64_t>(i) * 0x9e3779b97f4a7c15ULL);
      const int64_t first = 4 * i, last = std::min<int64_t>(first + 4, n);
      for (int64_t k = first; k < last; ++k, h >>= 16) m[k] = (h & 0xffff) < threshold ? 0.0f : scale;
    }
  });
  return x * mask;
}

}  // namespace hoi
