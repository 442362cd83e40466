// Measures the object signed distance as the code search queries it: a few hundred hand points
// for each of 64 frames, through the differentiable tensor path (Object::sdf) and the plain-loop
// path (Object::sdf_values), for a lathe (mug), an articulated object of slabs (laptop) and a
// scanned mesh on a grid (stanford bunny).
#include <benchmark/benchmark.h>
#include <torch/torch.h>

#include <string>

#include "hoi/geometry/rotation.h"
#include "hoi/objects/library.h"

namespace ho = hoi::objects;

namespace {

const char* const kObjects[] = {"mug", "laptop", "stanfordbunny"};

struct Query {
  std::shared_ptr<const ho::Object> object;
  torch::Tensor points, angle, R, t;
};

// 64 poses, 256 points each within a few centimetres of the surface.
Query make_query(int which) {
  static const ho::ObjectLibrary library;
  torch::manual_seed(3);
  Query q;
  q.object = library.get(kObjects[which]);
  const int64_t B = 64, N = 256;
  q.R = hoi::geometry::axis_angle_to_matrix(torch::randn({B, 3}));
  q.t = torch::randn({B, 3}) * 0.1;
  q.angle = torch::full({B}, q.object->articulated() ? 0.5f : 0.f);
  auto pp = q.object->posed_points(q.angle, q.R, q.t);
  q.points = pp.points.narrow(1, 0, N) + torch::randn({B, N, 3}) * 0.02;
  return q;
}

void BM_ObjectSdfTensor(benchmark::State& state) {
  auto q = make_query(static_cast<int>(state.range(0)));
  torch::NoGradGuard no_grad;
  for (auto _ : state) benchmark::DoNotOptimize(q.object->sdf(q.points, q.angle, q.R, q.t));
  state.SetItemsProcessed(state.iterations() * q.points.size(0) * q.points.size(1));
  state.SetLabel(kObjects[state.range(0)]);
}
BENCHMARK(BM_ObjectSdfTensor)->DenseRange(0, 2)->Unit(benchmark::kMillisecond);

void BM_ObjectSdfValues(benchmark::State& state) {
  auto q = make_query(static_cast<int>(state.range(0)));
  for (auto _ : state) benchmark::DoNotOptimize(q.object->sdf_values(q.points, q.angle, q.R, q.t));
  state.SetItemsProcessed(state.iterations() * q.points.size(0) * q.points.size(1));
  state.SetLabel(kObjects[state.range(0)]);
}
BENCHMARK(BM_ObjectSdfValues)->DenseRange(0, 2)->Unit(benchmark::kMillisecond);

}  // namespace
