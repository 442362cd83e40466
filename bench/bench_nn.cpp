// Speed of the small layers every LM training step runs many times: dropout, LibTorch's
// against the hashed-mask one (hoi/core/dropout.h), forward and backward, at the sizes of the
// shipped model's attention weights and residual branches.
#include <benchmark/benchmark.h>
#include <torch/torch.h>

#include "hoi/core/dropout.h"

namespace {

// Elements: the attention weights of a batch of 8 at 4 heads and 200 tokens (1.28 M), and a
// residual branch of 8 x 200 x 256 (0.41 M).
template <bool kOurs>
void BM_Dropout(benchmark::State& state) {
  const auto x = torch::randn({state.range(0)}).requires_grad_(true);
  for (auto _ : state) {
    auto y = kOurs ? hoi::dropout(x, 0.1, true) : torch::dropout(x, 0.1, true);
    y.sum().backward();
    benchmark::DoNotOptimize(x.grad().data_ptr());
  }
  state.SetItemsProcessed(state.iterations() * state.range(0));
}
BENCHMARK(BM_Dropout<false>)->Name("BM_DropoutLibTorch")->Arg(409600)->Arg(1280000)->Unit(benchmark::kMillisecond);
BENCHMARK(BM_Dropout<true>)->Name("BM_DropoutHashed")->Arg(409600)->Arg(1280000)->Unit(benchmark::kMillisecond);

}  // namespace
