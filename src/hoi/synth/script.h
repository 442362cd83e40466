// The data engine's action vocabulary and the scripts it draws from it: which actions, in which
// order and by which hands, for one object; plus the key that keeps test scripts unseen.
#pragma once
#include <cstdint>
#include <random>
#include <string>
#include <vector>

#include "hoi/hand/topology.h"

namespace hoi::synth {

enum class Action {
  approach,
  grasp,
  lift,
  put_down,
  move,
  rotate,
  turn_over,
  shake,
  tilt,
  inspect,
  pass,
  open,
  close,
  use,
  release,
  retreat,
  work_lid,
  type_on,
};
constexpr int kNumActions = 18;
const std::vector<Action>& all_actions();
const char* action_name(Action a);             // "put_down", …
Action parse_action(const std::string& name);  // throws hoi::Error listing the names

// What the script sampler needs to know of an object.
struct ObjectTraits {
  std::string name;          // library name
  std::string display;       // as a caption says it: "water bottle"
  bool articulated = false;  // has a lid/door/cover to open and close
  bool two_handed = false;   // large: lifted and moved with both hands
  std::string use;           // object-specific use clause ("drinks from it"), "" when none
  std::string pour;          // what tilting does ("pours from it"), "" when tilting is just tilting
  std::string lid_use;    // working the open lid back and forth ("tilts the screen back and forth"); articulated only
  bool keyboard = false;  // has keys on its base to type on while the lid is open (laptop)
};
// Traits of a library object from its name and size (metres, extents at rest).
ObjectTraits object_traits(const std::string& name, bool articulated, float max_extent_m);

// One action of a script and the hands that perform it (1 or 2). For `pass` the first hand gives
// and the second takes.
struct ScriptStep {
  Action action;
  std::vector<hand::Side> hands;
};

struct Script {
  std::vector<ScriptStep> steps;
  // "lift:R,tilt:R,put_down:R": with the object name, what must not be shared between splits.
  std::string key() const;
};

// Draws a valid script of min_steps..max_steps actions for the object. Scripts follow a state
// machine over (hand far / near / holding on the table / holding in the air, lid open or closed):
// e.g. `lift` needs the object on the table, `tilt` needs it held in the air, `pass` needs it held
// by one hand, `open` needs a closed articulated object, `work_lid` an open one (both hands turn
// the lid part way closed and open again, a few times), `type_on` an open object with a keyboard
// (both hands type on it, the action named "type"). Deterministic for the generator's state.
// The number of actions is uniform in [min_steps, max_steps], or with `favour_long` drawn with
// weight (n - min_steps + 1) so that long scripts are common (the long profile).
Script sample_script(const ObjectTraits& object, std::mt19937_64& rng, int min_steps = 1, int max_steps = 4,
                     bool favour_long = false);
// Throws hoi::Error naming the step when `script` breaks the state machine for the object.
void check_script(const ObjectTraits& object, const Script& script);

}  // namespace hoi::synth
