// Speed of the hand model's forward kinematics + skinning, forward and backward: the inner loop
// of grasp synthesis and of the tokenizer's geometric losses.
#include <benchmark/benchmark.h>
#include <torch/torch.h>

#include "hoi/hand/hand_model.h"
#include "hoi/hand/poses.h"

namespace {

const hoi::hand::HandModel& right_hand() {
  static auto model = hoi::hand::load_hand_model("webxr", hoi::hand::Side::kRight);
  return *model;
}

torch::Tensor batch_angles(int64_t B) {
  torch::manual_seed(0);
  return hoi::hand::pose_angles("power").unsqueeze(0).repeat({B, 1, 1}) + 0.05 * torch::randn({B, 16, 3});
}

void BM_HandForward(benchmark::State& state) {
  const auto& hand = right_hand();
  auto angles = batch_angles(state.range(0));
  torch::NoGradGuard no_grad;
  for (auto _ : state) benchmark::DoNotOptimize(hand.forward_angles(angles).vertices.data_ptr());
  state.SetItemsProcessed(state.iterations() * state.range(0));
}
BENCHMARK(BM_HandForward)->Arg(1)->Arg(256)->Unit(benchmark::kMillisecond);

void BM_HandForwardBackward(benchmark::State& state) {
  const auto& hand = right_hand();
  auto angles = batch_angles(state.range(0)).requires_grad_(true);
  for (auto _ : state) {
    auto loss = hand.forward_angles(angles).vertices.square().sum();
    loss.backward();
    angles.mutable_grad().zero_();
  }
  state.SetItemsProcessed(state.iterations() * state.range(0));
}
BENCHMARK(BM_HandForwardBackward)->Arg(1)->Arg(256)->Unit(benchmark::kMillisecond);

}  // namespace
