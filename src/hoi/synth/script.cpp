// Action vocabulary, object traits and the script state machine.
#include "hoi/synth/script.h"

#include <algorithm>
#include <map>

#include "hoi/core/error.h"

namespace hoi::synth {
namespace {

using hand::Side;

const std::vector<std::pair<Action, const char*>>& action_table() {
  static const std::vector<std::pair<Action, const char*>> t = {
      {Action::approach, "approach"},   {Action::grasp, "grasp"},       {Action::lift, "lift"},
      {Action::put_down, "put_down"},   {Action::move, "move"},         {Action::rotate, "rotate"},
      {Action::turn_over, "turn_over"}, {Action::shake, "shake"},       {Action::tilt, "tilt"},
      {Action::inspect, "inspect"},     {Action::pass, "pass"},         {Action::open, "open"},
      {Action::close, "close"},         {Action::use, "use"},           {Action::release, "release"},
      {Action::retreat, "retreat"},     {Action::work_lid, "work_lid"}, {Action::type_on, "type"},
  };
  return t;
}

// Where the script stands after each step.
struct State {
  enum Hold { far, near, on_table, in_air } hold = far;
  std::vector<Side> holders;  // hands holding the object (on_table / in_air)
  Side near_hand = Side::kRight;
  bool lid_open = false;
};

Side other(Side s) { return s == Side::kLeft ? Side::kRight : Side::kLeft; }

// A large articulated object (box, laptop, notebook) is closed before both hands take it: its
// two-hand grasps hold the closed shape.
bool closed_to_carry(const ObjectTraits& obj, const State& st) {
  return obj.two_handed && obj.articulated && st.lid_open;
}

// The lid actions possible with both hands free: open or close, and working an open lid.
void add_lid_steps(const ObjectTraits& obj, const State& st, std::vector<ScriptStep>& out) {
  if (!obj.articulated) return;
  out.push_back({st.lid_open ? Action::close : Action::open, {Side::kLeft, Side::kRight}});
  if (st.lid_open) out.push_back({Action::work_lid, {Side::kLeft, Side::kRight}});
  if (st.lid_open && obj.keyboard) out.push_back({Action::type_on, {Side::kLeft, Side::kRight}});
}

// The actions possible from `st` for `obj`, with the hands that would do them.
std::vector<ScriptStep> options(const ObjectTraits& obj, const State& st, std::mt19937_64& rng) {
  std::vector<ScriptStep> out;
  const Side pick = (rng() % 3 == 0) ? Side::kLeft : Side::kRight;  // right-handed two times in three
  auto hands_for_lift = [&](Side s) {
    return obj.two_handed ? std::vector<Side>{Side::kLeft, Side::kRight} : std::vector<Side>{s};
  };
  switch (st.hold) {
    case State::far:
      out.push_back({Action::approach, {pick}});
      if (!closed_to_carry(obj, st)) {
        out.push_back({Action::grasp, hands_for_lift(pick)});
        out.push_back({Action::lift, hands_for_lift(pick)});
      }
      add_lid_steps(obj, st, out);
      break;
    case State::near:
      if (!closed_to_carry(obj, st)) {
        out.push_back({Action::grasp, hands_for_lift(st.near_hand)});
        out.push_back({Action::lift, hands_for_lift(st.near_hand)});
      }
      out.push_back({Action::retreat, {st.near_hand}});
      add_lid_steps(obj, st, out);
      break;
    case State::on_table:
      out.push_back({Action::lift, st.holders});
      out.push_back({Action::release, st.holders});
      if (!obj.two_handed) out.push_back({Action::rotate, st.holders});
      break;
    case State::in_air:
      for (Action a : {Action::move, Action::rotate, Action::turn_over, Action::shake, Action::tilt, Action::inspect})
        out.push_back({a, st.holders});
      if (!obj.use.empty()) out.push_back({Action::use, st.holders});
      if (st.holders.size() == 1 && !obj.two_handed)
        out.push_back({Action::pass, {st.holders[0], other(st.holders[0])}});
      out.push_back({Action::put_down, st.holders});
      break;
  }
  return out;
}

// Applies `step` to `st`; returns false when the step is not allowed there.
bool apply(const ObjectTraits& obj, State& st, const ScriptStep& step) {
  auto same = [](std::vector<Side> a, std::vector<Side> b) {
    std::sort(a.begin(), a.end());
    std::sort(b.begin(), b.end());
    return a == b;
  };
  switch (step.action) {
    case Action::approach:
      if (st.hold != State::far || step.hands.size() != 1) return false;
      st.hold = State::near;
      st.near_hand = step.hands[0];
      return true;
    case Action::grasp:
    case Action::lift:
      if (st.hold == State::far || st.hold == State::near) {
        if (obj.two_handed != (step.hands.size() == 2) || closed_to_carry(obj, st)) return false;
        if (st.hold == State::near && !obj.two_handed && step.hands[0] != st.near_hand) return false;
      } else if (!(step.action == Action::lift && st.hold == State::on_table && same(step.hands, st.holders))) {
        return false;
      }
      st.holders = step.hands;
      st.hold = step.action == Action::grasp ? State::on_table : State::in_air;
      return true;
    case Action::put_down:
      if (st.hold != State::in_air || !same(step.hands, st.holders)) return false;
      st.hold = State::on_table;
      return true;
    case Action::release:
      if (st.hold != State::on_table || !same(step.hands, st.holders)) return false;
      st.hold = State::near;
      st.near_hand = step.hands.back();
      return true;
    case Action::retreat:
      if (st.hold != State::near || step.hands.size() != 1 || step.hands[0] != st.near_hand) return false;
      st.hold = State::far;
      return true;
    case Action::rotate:
      if (!((st.hold == State::in_air) || (st.hold == State::on_table && !obj.two_handed))) return false;
      return same(step.hands, st.holders);
    case Action::move:
    case Action::turn_over:
    case Action::shake:
    case Action::tilt:
    case Action::inspect: return st.hold == State::in_air && same(step.hands, st.holders);
    case Action::use: return st.hold == State::in_air && !obj.use.empty() && same(step.hands, st.holders);
    case Action::pass:
      if (st.hold != State::in_air || st.holders.size() != 1 || obj.two_handed || step.hands.size() != 2 ||
          step.hands[0] != st.holders[0] || step.hands[1] != other(step.hands[0]))
        return false;
      st.holders = {step.hands[1]};
      return true;
    case Action::open:
    case Action::close:
      if (!obj.articulated || (st.hold != State::far && st.hold != State::near) || step.hands.size() != 2) return false;
      if (st.lid_open != (step.action == Action::close)) return false;
      st.lid_open = step.action == Action::open;
      st.hold = State::far;  // both hands let go of base and lid when done
      return true;
    case Action::work_lid:
      if (!obj.articulated || !st.lid_open || (st.hold != State::far && st.hold != State::near) ||
          step.hands.size() != 2)
        return false;
      st.hold = State::far;
      return true;
    case Action::type_on:
      if (!obj.keyboard || !st.lid_open || (st.hold != State::far && st.hold != State::near) || step.hands.size() != 2)
        return false;
      st.hold = State::far;
      return true;
  }
  return false;
}

}  // namespace

const std::vector<Action>& all_actions() {
  static const std::vector<Action> v = [] {
    std::vector<Action> a;
    for (const auto& [act, name] : action_table()) a.push_back(act);
    return a;
  }();
  return v;
}

const char* action_name(Action a) {
  for (const auto& [act, name] : action_table())
    if (act == a) return name;
  return "unknown";
}

Action parse_action(const std::string& name) {
  std::string known;
  for (const auto& [act, n] : action_table()) {
    if (name == n) return act;
    known += (known.empty() ? "" : ", ") + std::string(n);
  }
  throw Error("unknown action '" + name + "'; known actions: " + known);
}

ObjectTraits object_traits(const std::string& name, bool articulated, float max_extent_m) {
  static const std::map<std::string, std::string> display = {
      {"waterbottle", "water bottle"}, {"wineglass", "wine glass"}, {"fryingpan", "frying pan"},
      {"lightbulb", "light bulb"},     {"stanfordbunny", "bunny"},  {"waffleiron", "waffle iron"},
  };
  static const std::map<std::string, std::string> uses = {
      {"mug", "drinks from it"},
      {"cup", "drinks from it"},
      {"wineglass", "drinks from it"},
      {"waterbottle", "drinks from it"},
      {"hammer", "hammers with it"},
      {"knife", "cuts with it"},
      {"toothbrush", "brushes with it"},
      {"flashlight", "shines it around"},
      {"fryingpan", "flips food in it"},
      {"apple", "takes a bite of it"},
      {"banana", "peels it"},
      {"ketchup", "squeezes it"},
      {"scissors", "cuts with them"},
      {"phone", "holds it to the ear"},
      {"lightbulb", "screws it in"},
  };
  static const std::map<std::string, std::string> pours = {
      {"mug", "pours from it"},       {"cup", "pours from it"},    {"waterbottle", "pours from it"},
      {"wineglass", "pours from it"}, {"teapot", "pours from it"}, {"bowl", "pours from it"},
      {"ketchup", "pours from it"},
  };
  ObjectTraits t;
  t.name = name;
  auto d = display.find(name);
  t.display = d == display.end() ? name : d->second;
  t.articulated = articulated;
  t.two_handed = max_extent_m > 0.24f && (articulated || name == "fryingpan");
  auto u = uses.find(name);
  if (u != uses.end()) t.use = u->second;
  auto p = pours.find(name);
  if (p != pours.end()) t.pour = p->second;
  static const std::map<std::string, std::string> lid_uses = {
      {"laptop", "tilts the screen back and forth"},
      {"box", "opens and closes the lid a few times"},
      {"notebook", "flips the cover back and forth"},
      {"microwave", "swings the door back and forth"},
      {"scissors", "snips with them"},
      {"phone", "flips it open and shut a few times"},
  };
  if (articulated) {
    auto l = lid_uses.find(name);
    t.lid_use = l == lid_uses.end() ? "moves the lid back and forth" : l->second;
    t.keyboard = name == "laptop";
  }
  return t;
}

std::string Script::key() const {
  std::string k;
  for (const auto& s : steps) {
    if (!k.empty()) k += ",";
    k += action_name(s.action);
    k += ":";
    for (Side h : s.hands) k += h == Side::kLeft ? "L" : "R";
  }
  return k;
}

Script sample_script(const ObjectTraits& object, std::mt19937_64& rng, int min_steps, int max_steps, bool favour_long) {
  if (min_steps < 1 || max_steps < min_steps)
    throw Error("sample_script: need 1 <= min_steps <= max_steps, got " + std::to_string(min_steps) + ".." +
                std::to_string(max_steps));
  const uint64_t span = static_cast<uint64_t>(max_steps - min_steps + 1);
  int n = min_steps + static_cast<int>(rng() % span);
  if (favour_long) {  // weight k + 1 for n = min_steps + k: the k-th of span (span + 1) / 2 tickets
    uint64_t ticket = rng() % (span * (span + 1) / 2), k = 0;
    while (ticket >= k + 1) ticket -= ++k;
    n = min_steps + static_cast<int>(k);
  }
  Script script;
  State st;
  Action last = Action::retreat;
  for (int i = 0; i < n; ++i) {
    auto opts = options(object, st, rng);
    // Avoid doing the same manipulation twice in a row; a caption would read oddly.
    std::vector<ScriptStep> fresh;
    for (const auto& o : opts)
      if (i == 0 || o.action != last) fresh.push_back(o);
    const auto& pool = fresh.empty() ? opts : fresh;
    ScriptStep step = pool[rng() % pool.size()];
    if (!apply(object, st, step))
      throw Error("sample_script: internal state machine error at " + std::string(action_name(step.action)));
    last = step.action;
    script.steps.push_back(step);
  }
  return script;
}

void check_script(const ObjectTraits& object, const Script& script) {
  State st;
  for (size_t i = 0; i < script.steps.size(); ++i) {
    const auto& s = script.steps[i];
    if (s.hands.empty() || s.hands.size() > 2)
      throw Error("script step " + std::to_string(i) + " (" + action_name(s.action) + ") needs 1 or 2 hands");
    if (!apply(object, st, s))
      throw Error("script step " + std::to_string(i) + " (" + action_name(s.action) + ") is not possible for the " +
                  object.display + " at that point of '" + script.key() + "'");
  }
}

}  // namespace hoi::synth
