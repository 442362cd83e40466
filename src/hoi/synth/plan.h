// The plan of a synthetic dataset: which object and script each sequence gets, its split and its
// own seed, with test (object, script) combinations unseen in training. Planning is cheap and
// sequential, so the sequences themselves can be made on all cores in any order.
#pragma once
#include <cstdint>
#include <string>
#include <vector>

#include "hoi/synth/script.h"

namespace hoi::synth {

struct PlannedSequence {
  std::string id;     // "train_000042", "test_000007"
  std::string split;  // "train" | "test"
  ObjectTraits object;
  Script script;
  uint64_t seed = 0;  // the sequence's own generator seed (motion, grasp choice, captions)
};

struct PlanOptions {
  int n_train = 5600;  // the paper's split sizes
  int n_test = 500;
  uint64_t seed = 0;
  int min_steps = 1;  // actions per sequence
  int max_steps = 4;
  bool favour_long = false;  // more actions drawn more often (sample_script)
};

// Test sequences first, objects in turn (so every object appears in both splits when there are
// enough sequences), then training sequences, redrawing any script whose (object, key) a test
// sequence uses. Throws hoi::Error when `objects` is empty or no unseen script can be drawn.
std::vector<PlannedSequence> plan_dataset(const std::vector<ObjectTraits>& objects, const PlanOptions& options);

// What must not be shared between the splits: "mug|lift:R,tilt:R".
std::string combination_key(const ObjectTraits& object, const Script& script);

// Draws another script for `p` (attempt 1, 2, …), deterministically from its seed: for a training
// sequence whose played script (cut to fit the frame limit) turned out to be a test combination.
void redraw_script(PlannedSequence& p, int attempt, const PlanOptions& options);

// A seed per (global seed, split, index), well mixed (SplitMix64), independent of thread order.
uint64_t sequence_seed(uint64_t seed, const std::string& split, int64_t index);

}  // namespace hoi::synth
