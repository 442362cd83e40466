// Speed of the safetensors reader/writer and HOI sequence files, the I/O every training run
// and data-engine pass goes through.
#include <benchmark/benchmark.h>
#include <torch/torch.h>

#include <filesystem>

#include "hoi/data/hoi_sequence.h"
#include "hoi/geometry/rotation.h"
#include "hoi/io/safetensors.h"

namespace {

void BM_SerializeParse(benchmark::State& state) {
  const int64_t n = state.range(0);
  std::map<std::string, torch::Tensor> t = {{"w", torch::randn({n})}};
  for (auto _ : state) {
    auto bytes = hoi::io::serialize_safetensors(t);
    auto f = hoi::io::parse_safetensors(bytes, "bench");
    benchmark::DoNotOptimize(f.tensors.size());
  }
  state.SetBytesProcessed(state.iterations() * n * 4);
}
BENCHMARK(BM_SerializeParse)->Arg(1 << 10)->Arg(1 << 20)->Arg(1 << 24);

void BM_SequenceSaveLoad(benchmark::State& state) {
  const int64_t T = state.range(0);
  auto rot = [&](std::vector<int64_t> s) {
    s.push_back(3);
    return hoi::geometry::axis_angle_to_matrix(torch::randn(s) * 0.5);
  };
  auto seq =
      hoi::data::HoiSequence::from_components(rot({T, 16}), torch::randn({T, 3}), rot({T, 16}), torch::randn({T, 3}),
                                              torch::rand({T}), rot({T}), torch::randn({T, 3}), "mug");
  std::string path = (std::filesystem::temp_directory_path() / "hoigpt_bench_seq.safetensors").string();
  for (auto _ : state) {
    hoi::data::save_sequence(path, seq, "bench");
    auto back = hoi::data::load_sequence(path);
    benchmark::DoNotOptimize(back.n_frames());
  }
  state.SetItemsProcessed(state.iterations());
}
BENCHMARK(BM_SequenceSaveLoad)->Arg(196)->Arg(600)->Unit(benchmark::kMicrosecond);

}  // namespace
