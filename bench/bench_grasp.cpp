// How long grasp libraries take to build (per object, and all objects over the worker threads)
// and what they hold (counts, penetration, contacts): the numbers docs/grasps.md reports.
#include <benchmark/benchmark.h>
#include <torch/torch.h>

#include "hoi/hand/hand_model.h"
#include "hoi/objects/library.h"
#include "hoi/synth/grasp.h"

namespace {

namespace hs = hoi::synth;

const hoi::hand::HandModel& hand(hoi::hand::Side side) {
  static auto left = hoi::hand::load_hand_model("webxr", hoi::hand::Side::kLeft);
  static auto right = hoi::hand::load_hand_model("webxr", hoi::hand::Side::kRight);
  return side == hoi::hand::Side::kLeft ? *left : *right;
}

const hoi::objects::ObjectLibrary& objects() {
  static const hoi::objects::ObjectLibrary lib;
  return lib;
}

// Counters of one library: grasps per kind, and over every hand of every grasp the deepest and
// mean penetration (mm) and mean vertices within 5 mm.
void report(benchmark::State& state, const hs::GraspLibrary& lib) {
  double pen_max = 0, pen_sum = 0, contact_sum = 0;
  int hands = 0;
  for (auto kind : hs::grasp_kinds()) {
    state.counters[hs::to_string(kind)] = lib.grasps(kind).size();
    for (const auto& g : lib.grasps(kind))
      for (const auto& h : g.hands) {
        pen_max = std::max<double>(pen_max, h.max_penetration_m * 1e3);
        pen_sum += h.max_penetration_m * 1e3;
        contact_sum += h.contact_vertices;
        ++hands;
      }
  }
  state.counters["pen_max_mm"] = pen_max;
  state.counters["pen_mean_mm"] = hands ? pen_sum / hands : 0;
  state.counters["contact_verts"] = hands ? contact_sum / hands : 0;
}

// One object, default options, no cache, on the calling thread.
void BM_GraspLibraryBuild(benchmark::State& state) {
  auto obj = objects().get(objects().names()[state.range(0)]);
  state.SetLabel(obj->name());
  hs::GraspOptions opts;
  opts.use_cache = false;
  std::shared_ptr<const hs::GraspLibrary> lib;
  for (auto _ : state)
    lib = hs::GraspLibrary::build(*obj, hand(hoi::hand::Side::kLeft), hand(hoi::hand::Side::kRight), opts);
  report(state, *lib);
}
BENCHMARK(BM_GraspLibraryBuild)->DenseRange(0, 26)->Iterations(1)->Unit(benchmark::kSecond);

// Every object through get_all (at::get_num_threads() workers: run with OMP_NUM_THREADS=2 on a
// 2-core machine, or it runs one object at a time), no disk cache.
void BM_GraspLibraryAll(benchmark::State& state) {
  std::vector<std::shared_ptr<const hoi::objects::Object>> all;
  for (const auto& name : objects().names()) all.push_back(objects().get(name));
  hs::GraspOptions opts;
  opts.use_cache = false;
  opts.seed = 12345;  // not the per-object benchmark's seed, so nothing is memoised yet
  size_t grasps = 0;
  std::vector<std::shared_ptr<const hs::GraspLibrary>> libs;
  for (auto _ : state) {
    libs = hs::GraspLibrary::get_all(all, hand(hoi::hand::Side::kLeft), hand(hoi::hand::Side::kRight), opts);
    for (const auto& l : libs) grasps += l->size();
  }
  state.counters["grasps"] = grasps;
  state.counters["threads"] = at::get_num_threads();
  // Coverage: the fewest power grasps of one hand over the objects, and the fewest two_hand /
  // lid grasps over the objects those kinds apply to.
  size_t min_power = 1000, min_two = 1000, min_lid = 1000;
  for (size_t i = 0; i < libs.size(); ++i) {
    for (auto side : {hoi::hand::Side::kLeft, hoi::hand::Side::kRight})
      min_power = std::min(min_power, libs[i]->grasps(hs::GraspKind::power, side).size());
    if (hs::grasp_kind_applies(*all[i], hs::GraspKind::two_hand, opts))
      min_two = std::min(min_two, libs[i]->grasps(hs::GraspKind::two_hand).size());
    if (hs::grasp_kind_applies(*all[i], hs::GraspKind::lid, opts))
      min_lid = std::min(min_lid, libs[i]->grasps(hs::GraspKind::lid).size());
  }
  state.counters["min_power_per_hand"] = min_power;
  state.counters["min_two_hand"] = min_two;
  state.counters["min_lid"] = min_lid;
}
BENCHMARK(BM_GraspLibraryAll)->Iterations(1)->Unit(benchmark::kSecond);

}  // namespace
