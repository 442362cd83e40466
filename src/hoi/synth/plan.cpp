// Dataset planning: per-sequence objects, scripts, splits and seeds.
#include "hoi/synth/plan.h"

#include <cstdio>
#include <random>
#include <set>

#include "hoi/core/error.h"
#include "hoi/core/splitmix.h"

namespace hoi::synth {
namespace {

std::string make_id(const std::string& split, int64_t i) {
  char buf[32];
  std::snprintf(buf, sizeof(buf), "_%06lld", static_cast<long long>(i));
  return split + buf;
}

}  // namespace

uint64_t sequence_seed(uint64_t seed, const std::string& split, int64_t index) {
  uint64_t h = splitmix64(seed);
  for (char c : split) h = splitmix64(h ^ static_cast<unsigned char>(c));
  return splitmix64(h ^ static_cast<uint64_t>(index));
}

std::string combination_key(const ObjectTraits& object, const Script& script) {
  return object.name + "|" + script.key();
}

void redraw_script(PlannedSequence& p, int attempt, const PlanOptions& options) {
  check(attempt >= 1, "redraw_script: attempts count from 1");
  std::mt19937_64 rng(splitmix64(p.seed ^ splitmix64(static_cast<uint64_t>(attempt))));
  p.script = sample_script(p.object, rng, options.min_steps, options.max_steps, options.favour_long);
}

std::vector<PlannedSequence> plan_dataset(const std::vector<ObjectTraits>& objects, const PlanOptions& o) {
  if (objects.empty()) throw Error("plan_dataset: no objects to plan sequences for");
  if (o.n_train < 0 || o.n_test < 0) throw Error("plan_dataset: --train and --test must be >= 0");
  std::vector<PlannedSequence> out;
  out.reserve(static_cast<size_t>(o.n_train) + static_cast<size_t>(o.n_test));
  std::set<std::string> test_combos;
  for (int i = 0; i < o.n_test; ++i) {
    PlannedSequence p{make_id("test", i), "test", objects[i % objects.size()], {}, sequence_seed(o.seed, "test", i)};
    std::mt19937_64 rng(p.seed);
    p.script = sample_script(p.object, rng, o.min_steps, o.max_steps, o.favour_long);
    test_combos.insert(combination_key(p.object, p.script));
    out.push_back(std::move(p));
  }
  for (int i = 0; i < o.n_train; ++i) {
    PlannedSequence p{make_id("train", i), "train", objects[i % objects.size()], {}, sequence_seed(o.seed, "train", i)};
    std::mt19937_64 rng(p.seed);
    int tries = 0;
    do {
      if (++tries > 1000)
        throw Error("plan_dataset: every script drawn for the " + p.object.display +
                    " is used by a test sequence; use fewer test sequences or more actions per sequence");
      p.script = sample_script(p.object, rng, o.min_steps, o.max_steps, o.favour_long);
    } while (test_combos.count(combination_key(p.object, p.script)));
    out.push_back(std::move(p));
  }
  return out;
}

}  // namespace hoi::synth
