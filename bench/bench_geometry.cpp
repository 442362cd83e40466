// Measures the geometry hot spots the object library and tokenizer losses depend on: exact
// winding numbers, SDF-grid construction (a 48^3 grid over a 3000-triangle mesh), rot6d decoding,
// and reading a mesh file (a 100 000-triangle .obj, by hoigpt's reader and by assimp).
#include <benchmark/benchmark.h>

#include <filesystem>
#include <fstream>
#include <random>
#include <vector>

#include "hoi/geometry/mesh.h"
#include "hoi/geometry/mesh_file.h"
#include "hoi/geometry/rotation.h"
#include "hoi/geometry/sdf.h"

namespace hg = hoi::geometry;

namespace {

// 60 x 25 x 2 = 3000 triangles.
hg::TriMesh bench_mesh() { return hg::make_torus(0.08f, 0.03f, 60, 25); }

std::vector<hg::Vec3f> bench_points(int n) {
  std::mt19937 rng(1);
  std::vector<hg::Vec3f> pts(n);
  for (auto& p : pts)
    for (int a = 0; a < 3; ++a) p[a] = 0.25f * (static_cast<float>(rng() >> 8) / 16777216.f - 0.5f);
  return pts;
}

void BM_WindingNumbers(benchmark::State& state) {
  const auto mesh = bench_mesh();
  const auto pts = bench_points(static_cast<int>(state.range(0)));
  for (auto _ : state) benchmark::DoNotOptimize(hg::winding_numbers(mesh, pts));
  state.SetItemsProcessed(state.iterations() * state.range(0) * static_cast<int64_t>(mesh.faces.size()));
  state.SetLabel("items = point-triangle pairs");
}
BENCHMARK(BM_WindingNumbers)->Arg(1024)->Unit(benchmark::kMillisecond);

void BM_SdfGridFromMesh(benchmark::State& state) {
  const auto mesh = bench_mesh();
  const int res = static_cast<int>(state.range(0));
  for (auto _ : state) benchmark::DoNotOptimize(hg::SdfGrid::from_mesh(mesh, res, 0.02f));
  state.SetLabel(std::to_string(mesh.faces.size()) + " triangles");
}
BENCHMARK(BM_SdfGridFromMesh)->Arg(48)->Unit(benchmark::kMillisecond);

void BM_SdfGridQuery(benchmark::State& state) {
  const auto grid = hg::SdfGrid::from_mesh(bench_mesh(), 48, 0.02f);
  const auto cached = grid.tensor();
  auto pts = torch::rand({state.range(0), 3}) * 0.25 - 0.125;  // [N, 3]
  for (auto _ : state) benchmark::DoNotOptimize(grid.query(pts, cached));
  state.SetItemsProcessed(state.iterations() * state.range(0));
}
BENCHMARK(BM_SdfGridQuery)->Arg(4096)->Unit(benchmark::kMicrosecond);

void BM_Rot6dToMatrix(benchmark::State& state) {
  torch::NoGradGuard no_grad;
  auto r6 = torch::randn({state.range(0), 6});  // [4096, 6]
  for (auto _ : state) benchmark::DoNotOptimize(hg::rot6d_to_matrix(r6));
  state.SetItemsProcessed(state.iterations() * state.range(0));
}
BENCHMARK(BM_Rot6dToMatrix)->Arg(4096)->Unit(benchmark::kMicrosecond);

// A UV sphere of 250 x 200 x 2 = 100 000 triangles as a Wavefront file, written once.
const std::string& bench_obj() {
  static const std::string path = [] {
    const auto m = hg::make_uv_sphere(0.05f, 200, 250);
    const auto p = (std::filesystem::temp_directory_path() / "hoigpt_bench_sphere.obj").string();
    std::ofstream o(p);
    for (const auto& v : m.vertices) o << "v " << v.x << " " << v.y << " " << v.z << "\n";
    for (const auto& f : m.faces) o << "f " << f[0] + 1 << " " << f[1] + 1 << " " << f[2] + 1 << "\n";
    return p;
  }();
  return path;
}

void BM_ReadObj(benchmark::State& state) {
  hg::MeshFileOptions options;
  options.through_assimp = state.range(0) != 0;
  if (options.through_assimp && !hg::assimp_available()) return state.SkipWithError("built without assimp");
  size_t faces = 0;
  for (auto _ : state) faces = hg::read_mesh_file(bench_obj(), options).mesh.faces.size();
  state.SetItemsProcessed(state.iterations() * static_cast<int64_t>(faces));
  state.SetLabel(std::string(options.through_assimp ? "assimp" : "hoigpt") + ", items = triangles");
}
BENCHMARK(BM_ReadObj)->Arg(0)->Arg(1)->Unit(benchmark::kMillisecond);

}  // namespace
