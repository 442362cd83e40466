// Captions for synthetic sequences: several paraphrases from a grammar over actions, the object and
// the hands, one clause per action in order; the hands named are the hands measured in contact.
#pragma once
#include <random>
#include <set>
#include <string>
#include <vector>

#include "hoi/hand/topology.h"
#include "hoi/synth/script.h"

namespace hoi::synth {

// One captioned action. `hands` are the hands measured in contact with the object during the
// step (for `pass`: giver first, then taker); empty when no hand touched it (an approach), and
// the clause then names no side.
struct CaptionStep {
  Action action;
  std::vector<hand::Side> hands;
};

// `n` distinct paraphrases (fewer only if the grammar cannot make more), e.g.
// "The right hand picks up the mug and tilts it, then puts it down."
std::vector<std::string> make_captions(const ObjectTraits& object, const std::vector<CaptionStep>& steps,
                                       std::mt19937_64& rng, int n = 3);

// The hands a caption names ("left hand", "right hand", "both hands", …): what checks compare with
// the measured contact flags.
std::set<hand::Side> hands_named(const std::string& caption);

}  // namespace hoi::synth
