// `hoigpt data synth`: the synthetic HOI data engine (issue 3): grasp libraries (cached), a plan
// of objects and scripts with unseen test combinations, sequences built on all cores, and the
// dataset folder written byte-identically for the same seed and arguments.
#include <CLI/CLI.hpp>

#include <atomic>
#include <filesystem>
#include <iostream>
#include <map>
#include <sstream>

#include "apps/cli.h"
#include "hoi/core/error.h"
#include "hoi/core/parallel.h"
#include "hoi/core/progress.h"
#include "hoi/data/dataset.h"
#include "hoi/hand/hand_model.h"
#include "hoi/objects/library.h"
#include "hoi/synth/builder.h"
#include "hoi/synth/grasp.h"
#include "hoi/synth/plan.h"

namespace hoi::cli {
namespace {

struct SynthArgs {
  std::string out;
  int train = 5600;
  int test = 500;
  uint64_t seed = 0;
  int min_frames = 24;
  int max_frames = 196;
  int max_actions = 4;
  int captions = 3;
  std::vector<std::string> objects;  // empty: the whole library
  std::string grasp_cache;           // "" = default cache folder
  bool force = false;
};

std::vector<std::string> split_list(const std::vector<std::string>& items) {
  std::vector<std::string> out;
  for (const auto& s : items) {
    std::stringstream ss(s);
    for (std::string x; std::getline(ss, x, ',');)
      if (!x.empty()) out.push_back(x);
  }
  return out;
}

int run_synth(const SynthArgs& a, int threads) {
  namespace fs = std::filesystem;
  check(!a.out.empty(), "data synth: give the output folder with --out DIR");
  check(a.train >= 0 && a.test >= 0 && a.train + a.test > 0, "data synth: --train and --test must be >= 0, not both 0");
  check(a.max_actions >= 1 && a.max_actions <= 12, "data synth: --max-actions must be 1..12");
  check(a.min_frames >= 2 && a.max_frames >= a.min_frames, "data synth: need 2 <= --min-frames <= --max-frames");
  if (fs::exists(fs::path(a.out) / "manifest.jsonl") && !a.force)
    throw Error("data synth: '" + a.out + "' already holds a dataset; choose another --out or pass --force to overwrite");

  objects::ObjectLibrary lib;
  std::vector<std::string> names = split_list(a.objects);
  if (names.empty()) names = lib.names();
  std::vector<std::shared_ptr<const objects::Object>> objs;
  for (const auto& n : names) objs.push_back(lib.get(n));  // throws for unknown names, listing them
  auto left = hand::load_hand_model("webxr", hand::Side::kLeft);
  auto right = hand::load_hand_model("webxr", hand::Side::kRight);

  std::cerr << "data synth: grasp libraries of " << objs.size() << " objects (cached after the first run)\n";
  synth::GraspOptions gopt;
  gopt.cache_dir = a.grasp_cache;
  gopt.workers = threads;
  auto t0 = std::chrono::steady_clock::now();
  auto grasps = synth::GraspLibrary::get_all(objs, *left, *right, gopt);
  std::cerr << "data synth: grasps ready in "
            << Progress::format_duration(std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count())
            << "\n";

  std::map<std::string, std::unique_ptr<synth::SequenceBuilder>> builders;
  std::vector<synth::ObjectTraits> traits;
  for (size_t i = 0; i < objs.size(); ++i) {
    auto b = std::make_unique<synth::SequenceBuilder>(objs[i], grasps[i], *left, *right);
    traits.push_back(b->traits());
    builders[objs[i]->name()] = std::move(b);
  }
  synth::PlanOptions popt;
  popt.n_train = a.train;
  popt.n_test = a.test;
  popt.seed = a.seed;
  popt.max_steps = a.max_actions;
  auto plan = synth::plan_dataset(traits, popt);

  synth::BuildOptions bopt;
  bopt.min_frames = a.min_frames;
  bopt.max_frames = a.max_frames;
  bopt.n_captions = a.captions;

  fs::remove_all(fs::path(a.out) / "seq");
  data::DatasetWriter writer(a.out);
  for (const auto& o : objs) {
    writer.add_object(o->name(), {{"points", o->points()}, {"normals", o->normals()}, {"point_parts", o->point_parts()}},
                      {{"object", o->name()},
                       {"category", objects::to_string(o->category())},
                       {"articulation_min", std::to_string(o->articulation_range()[0])},
                       {"articulation_max", std::to_string(o->articulation_range()[1])}});
  }

  Progress progress("data synth", static_cast<int64_t>(plan.size()), "sequences");
  std::atomic<int64_t> frames{0};
  parallel_for_each(plan.size(), default_workers(threads), [&](size_t i) {
    const auto& p = plan[i];
    auto built = builders.at(p.object.name)->build(p, bopt);
    frames += built.sequence.n_frames();
    writer.add(std::move(built.info), built.sequence, static_cast<int64_t>(i));
    progress.advance(1);
  });
  progress.finish();
  writer.finish();
  std::cout << a.out << ": " << plan.size() << " sequences (" << a.train << " train, " << a.test << " test), "
            << frames.load() << " frames, " << objs.size() << " objects, in "
            << Progress::format_duration(progress.elapsed_s()) << "\n";
  return 0;
}

}  // namespace

void register_data_synth(CLI::App& data, GlobalOptions& g) {
  auto a = std::make_shared<SynthArgs>();
  auto* s = data.add_subcommand("synth", "synthesise a dataset of hand-object interaction sequences (all cores)");
  s->add_option("--out", a->out, "output dataset folder")->required();
  s->add_option("--train", a->train, "training sequences")->capture_default_str();
  s->add_option("--test", a->test, "test sequences (their object+script combinations never appear in training)")
      ->capture_default_str();
  s->add_option("--seed", a->seed, "seed: the same seed and arguments give byte-identical files")->capture_default_str();
  s->add_option("--min-frames", a->min_frames, "shortest sequence (frames at 20 fps)")->capture_default_str();
  s->add_option("--max-frames", a->max_frames, "longest sequence; longer scripts play faster (e.g. 600 for long work)")
      ->capture_default_str();
  s->add_option("--max-actions", a->max_actions, "actions per sequence at most (1..12)")->capture_default_str();
  s->add_option("--captions", a->captions, "paraphrases per sequence")->capture_default_str();
  s->add_option("--objects", a->objects, "comma-separated object names (default: the whole library)");
  s->add_option("--grasp-cache", a->grasp_cache, "folder of cached grasp libraries (default: <assets>/cache)");
  s->add_flag("--force", a->force, "overwrite an existing dataset in --out");
  s->callback([a, &g] { g.action = [a, &g] { return run_synth(*a, g.threads); }; });
}

}  // namespace hoi::cli
