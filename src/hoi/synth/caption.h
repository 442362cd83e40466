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
// "The right hand picks up the mug and tilts it, and finally puts it down." (three or more
// clauses end with "and finally", "and at the end" or "Finally,").
std::vector<std::string> make_captions(const ObjectTraits& object, const std::vector<CaptionStep>& steps,
                                       std::mt19937_64& rng, int n = 3);

// The verb phrases a clause of `action` is drawn from, third person singular; "{o}" stands for the
// object ("the mug" the first time, then "it"), "{t}" for the hand that takes it in a pass.
std::vector<std::string> verb_phrases(Action action, const ObjectTraits& object);

// The hands a caption names ("left hand", "right hand", "both hands", …): what checks compare with
// the measured contact flags.
std::set<hand::Side> hands_named(const std::string& caption);

}  // namespace hoi::synth
