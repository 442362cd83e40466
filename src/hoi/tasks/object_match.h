// Which library object a sentence names, so that "pick up the water bottle" runs on waterbottle
// without an --object flag: whole-word, case-insensitive matching of display and library names.
#pragma once
#include <optional>
#include <string>
#include <vector>

#include "hoi/objects/library.h"

namespace hoi::tasks {

struct ObjectName {
  std::string name;     // library name: "waterbottle"
  std::string display;  // as a caption says it: "water bottle"
};

// The library's objects, in library order, with their display names (synth::object_traits).
std::vector<ObjectName> object_names(const objects::ObjectLibrary& library);

// The library name of the object `text` names: a case-insensitive whole-word match of its display
// name or its library name, the last word also in the plural ("s" / "es"); where matches overlap
// the longest wins ("water bottle" over "bottle"). nullopt when none matches. Two different
// objects named throws hoi::Error naming both and suggesting --object NAME.
std::optional<std::string> match_object(const std::string& text, const std::vector<ObjectName>& names);

// `text` with every whole-word mention of another library object (display or library name, the
// longest match winning as in match_object) replaced by `object`'s display name, and an "a" /
// "an" before it agreeing: a caption of an interaction with `object` names that object. Throws
// hoi::Error for an `object` not in `names`.
std::string name_the_object(const std::string& text, const std::string& object, const std::vector<ObjectName>& names);

// match_object, or hoi::Error "… names no known object; name one of: apple, banana, …, or pass
// --object NAME" when it finds none.
std::string require_object(const std::string& text, const std::vector<ObjectName>& names);

}  // namespace hoi::tasks
