// `hoigpt data synth`: the synthetic HOI data engine (issue 3): grasp libraries (cached), a plan
// of objects and scripts with unseen test combinations, sequences built on all cores, and the
// dataset folder written byte-identically for the same seed and arguments.
#include <CLI/CLI.hpp>

#include <atomic>
#include <filesystem>
#include <iostream>
#include <map>
#include <mutex>
#include <set>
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

// A profile's defaults; explicit options override them.
struct Profile {
  int train, test, min_frames, max_frames, min_actions, max_actions;
  double pause_min_s, pause_max_s;
  int max_repeats;
};
// default: the evaluation protocol's 24-196 frames (HOIGPT, T2M); long: whole multi-action
// interactions like ARCTIC's and GRAB's (up to 40 s), as a data set of its own.
const std::map<std::string, Profile>& profiles() {
  static const std::map<std::string, Profile> p = {
      {"default", {5600, 500, 24, 196, 1, 4, 0.1, 0.5, 1}},
      {"long", {1000, 200, 60, 800, 1, 8, 0.2, 0.8, 4}},
  };
  return p;
}

struct SynthArgs {
  std::string out;
  std::string profile = "default";
  int train = -1;  // -1: the profile's
  int test = -1;
  uint64_t seed = 0;
  int min_frames = -1;
  int max_frames = -1;
  int max_actions = -1;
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

int run_synth(SynthArgs a, int threads) {
  namespace fs = std::filesystem;
  auto prof = profiles().find(a.profile);
  check(prof != profiles().end(), "data synth: unknown --profile '" + a.profile + "'; use default or long");
  const Profile& pr = prof->second;
  if (a.train < 0) a.train = pr.train;
  if (a.test < 0) a.test = pr.test;
  if (a.min_frames < 0) a.min_frames = pr.min_frames;
  if (a.max_frames < 0) a.max_frames = pr.max_frames;
  if (a.max_actions < 0) a.max_actions = pr.max_actions;
  const int min_actions = std::min(pr.min_actions, a.max_actions);
  check(!a.out.empty(), "data synth: give the output folder with --out DIR");
  check(a.train >= 0 && a.test >= 0 && a.train + a.test > 0, "data synth: --train and --test must be >= 0, not both 0");
  check(a.max_actions >= 1 && a.max_actions <= 12, "data synth: --max-actions must be 1..12");
  check(a.min_frames >= 2 && a.max_frames >= a.min_frames, "data synth: need 2 <= --min-frames <= --max-frames");
  if (fs::exists(fs::path(a.out) / "manifest.jsonl") && !a.force)
    throw Error("data synth: '" + a.out +
                "' already holds a dataset; choose another --out or pass --force to overwrite");

  objects::ObjectLibrary lib;
  std::vector<std::string> names = split_list(a.objects);
  if (names.empty()) names = lib.names();
  std::vector<std::shared_ptr<const objects::Object>> objs;
  for (const auto& n : names) objs.push_back(lib.get(n));  // throws for unknown names, listing them
  auto left = hand::load_chosen_hand(hand::Side::kLeft);
  auto right = hand::load_chosen_hand(hand::Side::kRight);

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
  popt.min_steps = min_actions;
  popt.favour_long = a.profile == "long";
  popt.max_steps = a.max_actions;
  auto plan = synth::plan_dataset(traits, popt);

  synth::BuildOptions bopt;
  bopt.min_frames = a.min_frames;
  bopt.max_frames = a.max_frames;
  bopt.n_captions = a.captions;
  bopt.pause_min_s = pr.pause_min_s;
  bopt.pause_max_s = pr.pause_max_s;
  bopt.max_repeats = pr.max_repeats;

  fs::remove_all(fs::path(a.out) / "seq");
  data::DatasetWriter writer(a.out);
  for (const auto& o : objs) {
    writer.add_object(o->name(),
                      {{"points", o->points()}, {"normals", o->normals()}, {"point_parts", o->point_parts()}},
                      {{"object", o->name()},
                       {"category", objects::to_string(o->category())},
                       {"articulation_min", std::to_string(o->articulation_range()[0])},
                       {"articulation_max", std::to_string(o->articulation_range()[1])}});
  }

  // Test sequences first: a script cut to fit the frame limit plays fewer actions, so the test
  // combinations are the played ones, and a training sequence that plays one of them draws
  // another script.
  Progress progress("data synth", static_cast<int64_t>(plan.size()), "sequences");
  std::atomic<int64_t> frames{0};
  std::mutex mutex;
  std::set<std::string> test_played;
  const size_t n_test = static_cast<size_t>(a.test);
  auto write = [&](synth::BuiltSequence& built, size_t i) {
    frames += built.sequence.n_frames();
    writer.add(std::move(built.info), built.sequence, static_cast<int64_t>(i));
    progress.advance(1);
  };
  parallel_for_each(n_test, default_workers(threads), [&](size_t i) {
    const auto& p = plan[i];
    auto built = builders.at(p.object.name)->build(p, bopt);
    {
      std::lock_guard<std::mutex> lock(mutex);
      test_played.insert(synth::combination_key(p.object, built.played));
    }
    write(built, i);
  });
  std::atomic<int64_t> redrawn{0};
  parallel_for_each(plan.size() - n_test, default_workers(threads), [&](size_t k) {
    const size_t i = n_test + k;
    synth::PlannedSequence p = plan[i];
    auto built = builders.at(p.object.name)->build(p, bopt);
    for (int attempt = 1; test_played.count(synth::combination_key(p.object, built.played)); ++attempt) {
      check(attempt <= 100,
            "data synth: every script drawn for " + p.id + " plays a test combination; use fewer test sequences");
      synth::redraw_script(p, attempt, popt);
      built = builders.at(p.object.name)->build(p, bopt);
      if (attempt == 1) ++redrawn;
    }
    write(built, i);
  });
  progress.finish();
  writer.finish();
  std::cout << a.out << ": " << plan.size() << " sequences (" << a.train << " train, " << a.test << " test), "
            << frames.load() << " frames, " << objs.size() << " objects, in "
            << Progress::format_duration(progress.elapsed_s()) << " (profile " << a.profile << "; " << redrawn.load()
            << " training scripts redrawn to keep test combinations unseen)\n";
  return 0;
}

}  // namespace

void register_data_synth(CLI::App& data, GlobalOptions& g) {
  auto a = std::make_shared<SynthArgs>();
  auto* s = data.add_subcommand("synth", "synthesise a dataset of hand-object interaction sequences (all cores)");
  s->add_option("--out", a->out, "output dataset folder")->required();
  s->add_option("--profile", a->profile,
                "default: 24-196-frame sequences of 1-4 actions, 5600 + 500 (the evaluation protocol); long: "
                "1-8 actions (more often many), manipulations repeated up to 4 times, up to 800 frames (40 s), 1000 + "
                "200, pauses 0.2-0.8 s (docs/data-engine.md)")
      ->capture_default_str();
  s->add_option("--train", a->train, "training sequences (default: the profile's)")
      ->check(CLI::Range(-1, 10000000));
  s->add_option("--test", a->test,
                "test sequences (their object+script combinations never appear in training; default: the profile's)")
      ->check(CLI::Range(-1, 10000000));
  s->add_option("--seed", a->seed, "seed: the same seed and arguments give byte-identical files")
      ->capture_default_str();
  s->add_option("--min-frames", a->min_frames, "shortest sequence (frames at 20 fps; default: the profile's)")
      ->check(CLI::Range(-1, 10000000));
  s->add_option(
      "--max-frames", a->max_frames,
      "longest sequence; a longer script keeps the actions that fit, at natural speed (default: the profile's)")
      ->check(CLI::Range(-1, 10000000));
  s->add_option("--max-actions", a->max_actions, "actions per sequence at most (1..12; default: the profile's)")
      ->check(CLI::Range(-1, 10000000));
  s->add_option("--captions", a->captions, "paraphrases per sequence")->capture_default_str();
  s->add_option("--objects", a->objects, "comma-separated object names (default: the whole library)");
  s->add_option("--grasp-cache", a->grasp_cache, "folder of cached grasp libraries (default: <assets>/cache)");
  s->add_flag("--force", a->force, "overwrite an existing dataset in --out");
  s->callback([a, &g] { g.action = [a, &g] { return run_synth(*a, g.threads); }; });
}

}  // namespace hoi::cli
