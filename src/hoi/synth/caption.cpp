// The caption grammar: verb phrases per action, subjects from measured contact, clause joiners.
#include "hoi/synth/caption.h"

#include <algorithm>
#include <cctype>

#include "hoi/core/error.h"

namespace hoi::synth {
namespace {

using hand::Side;

}  // namespace

std::vector<std::string> verb_phrases(Action a, const ObjectTraits& obj) {
  switch (a) {
    case Action::approach: return {"reaches toward {o}", "moves toward {o}", "approaches {o}"};
    case Action::grasp: return {"grasps {o}", "takes hold of {o}", "grabs {o}"};
    case Action::lift: return {"picks {o} up", "lifts {o}", "raises {o} off the table"};
    case Action::put_down: return {"puts {o} down", "sets {o} back on the table", "places {o} down"};
    case Action::move: return {"moves {o}", "carries {o} to another spot", "moves {o} through the air"};
    case Action::rotate: return {"rotates {o}", "turns {o} around", "spins {o}"};
    case Action::turn_over: return {"turns {o} over", "flips {o} upside down", "turns {o} upside down"};
    case Action::shake: return {"shakes {o}", "gives {o} a shake", "shakes {o} back and forth"};
    case Action::tilt:
      if (!obj.pour.empty()) return {"tilts {o}", "tips {o}", obj.pour};
      return {"tilts {o}", "tips {o}", "tilts {o} to one side"};
    case Action::inspect: return {"inspects {o}", "looks {o} over", "examines {o}"};
    case Action::pass: return {"passes {o} to the {t}", "hands {o} over to the {t}", "gives {o} to the {t}"};
    case Action::open: return {"opens {o}", "pulls {o} open", "swings {o} open"};
    case Action::close: return {"closes {o}", "shuts {o}", "pushes {o} closed"};
    case Action::use: return {obj.use, obj.use + " for a moment", obj.use + " briefly"};
    case Action::release: return {"lets go of {o}", "releases {o}", "opens the hand and lets go of {o}"};
    case Action::retreat: return {"pulls back", "moves away", "withdraws"};
    case Action::work_lid: return {obj.lid_use, obj.lid_use, "opens and closes {o} a few times"};
    case Action::type_on: return {"types on {o}", "types something on {o}", "types a few lines on {o}"};
  }
  return {};
}

namespace {

std::string side_word(Side s) { return s == Side::kLeft ? "left hand" : "right hand"; }

std::string replace_all(std::string s, const std::string& from, const std::string& to) {
  for (size_t p = s.find(from); p != std::string::npos; p = s.find(from, p + to.size())) s.replace(p, from.size(), to);
  return s;
}

// The subject of a clause and a suffix for two-handed clauses ("… with both hands").
struct Subject {
  std::string noun;    // "the right hand", "the person", "a hand"
  std::string suffix;  // "", " with both hands"
  std::string id;      // identity for "same subject as before"
};

Subject subject_of(const CaptionStep& s, std::mt19937_64& rng) {
  if (s.hands.empty()) return {"a hand", "", "none"};
  if (s.action == Action::pass || s.hands.size() == 1)
    return {"the " + side_word(s.hands[0]), "", side_word(s.hands[0])};
  static const char* people[] = {"the person", "someone", "the person"};
  static const char* withs[] = {" with both hands", " using both hands", " with both hands"};
  return {people[rng() % 3], withs[rng() % 3], "both"};
}

std::string capitalised(std::string s) {
  if (!s.empty()) s[0] = static_cast<char>(std::toupper(static_cast<unsigned char>(s[0])));
  return s;
}

std::string one_caption(const ObjectTraits& obj, const std::vector<CaptionStep>& steps, std::mt19937_64& rng) {
  std::string out;
  std::string last_subject;
  bool mentioned = false;  // the object has been named once: later clauses say "it"
  for (size_t i = 0; i < steps.size(); ++i) {
    const auto& st = steps[i];
    const auto vps = verb_phrases(st.action, obj);
    std::string vp = vps[rng() % vps.size()];
    const bool plural = obj.name == "scissors";
    const std::string it = plural ? "them" : "it";
    vp = replace_all(vp, "{o}", mentioned ? it : "the " + obj.display);
    if (vp.find(" it") != std::string::npos && !mentioned) vp = replace_all(vp, " it", " the " + obj.display);
    if (st.action == Action::pass)
      vp = replace_all(vp, "{t}", st.hands.size() > 1 ? side_word(st.hands[1]) : "other hand");
    if (st.action != Action::retreat) mentioned = true;
    Subject subj = subject_of(st, rng);
    std::string clause;
    const bool last = steps.size() >= 3 && i + 1 == steps.size();  // long captions end "…, and finally …"
    if (i == 0) {
      clause = capitalised(subj.noun) + " " + vp + subj.suffix;
    } else if (last) {
      // A new sentence names its subject again; a clause goes on with the same one.
      static const char* joins[] = {", and finally ", ", and at the end ", ". Finally, "};
      const int j = static_cast<int>(rng() % 3);
      const bool same = subj.id == last_subject && j < 2;
      clause = joins[j] + (same ? vp : subj.noun + " " + vp + subj.suffix);
    } else if (subj.id == last_subject) {
      static const char* joins[] = {", then ", " and ", ", and then ", ", then "};
      clause = joins[rng() % 4] + vp;  // "with both hands" is said once per run of clauses
    } else {
      static const char* joins[] = {", then ", ". Then ", "; afterwards "};
      clause = joins[rng() % 3] + subj.noun + " " + vp + subj.suffix;
    }
    last_subject = subj.id;
    out += clause;
  }
  return out + ".";
}

}  // namespace

std::vector<std::string> make_captions(const ObjectTraits& object, const std::vector<CaptionStep>& steps,
                                       std::mt19937_64& rng, int n) {
  if (steps.empty()) throw Error("make_captions: a caption needs at least one action");
  for (const auto& s : steps) {
    if (s.action == Action::use && object.use.empty())
      throw Error("make_captions: the " + object.display + " has no specific use to describe");
    if (s.action == Action::work_lid && object.lid_use.empty())
      throw Error("make_captions: the " + object.display + " has no lid to work");
    if (s.action == Action::type_on && !object.keyboard)
      throw Error("make_captions: the " + object.display + " has no keyboard to type on");
    if (s.hands.size() > 2) throw Error("make_captions: a step has more than two hands");
  }
  std::vector<std::string> out;
  for (int attempt = 0; attempt < 20 * n && static_cast<int>(out.size()) < n; ++attempt) {
    std::string c = one_caption(object, steps, rng);
    if (std::find(out.begin(), out.end(), c) == out.end()) out.push_back(c);
  }
  return out;
}

std::set<Side> hands_named(const std::string& caption) {
  std::string c = caption;
  std::transform(c.begin(), c.end(), c.begin(), [](unsigned char ch) { return std::tolower(ch); });
  std::set<Side> out;
  if (c.find("left hand") != std::string::npos) out.insert(Side::kLeft);
  if (c.find("right hand") != std::string::npos) out.insert(Side::kRight);
  if (c.find("both hands") != std::string::npos) out = {Side::kLeft, Side::kRight};
  return out;
}

}  // namespace hoi::synth
