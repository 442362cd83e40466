#include "hoi/tasks/templates.h"

#include <nlohmann/json.hpp>

#include <algorithm>
#include <cmath>
#include <sstream>
#include <utility>

#include "hoi/core/error.h"
#include "hoi/core/files.h"

namespace hoi::tasks {

// The text of templates.json, written into the build folder by CMakeLists.txt.
const char* builtin_templates_json();

namespace {

const std::vector<std::pair<Task, const char*>>& task_table() {
  static const std::vector<std::pair<Task, const char*>> t = {
      {Task::kTextToHoi, "t2hoi"},         {Task::kHoiToText, "hoi2t"}, {Task::kPredict, "predict"},
      {Task::kInterpolate, "interpolate"}, {Task::kHandGen, "handgen"},
  };
  return t;
}

const std::vector<std::string>& placeholder_names() {
  static const std::vector<std::string> v = {"caption", "motion", "object", "seconds", "frames"};
  return v;
}

// What a list's templates may and must use.
struct ListRule {
  std::string name;
  std::vector<std::string> allowed;  // placeholders it may use
  std::string required;              // the one it must use
  bool one_length = false;           // exactly one of {seconds} / {frames}
};

const std::vector<ListRule>& list_rules() {
  static const std::vector<ListRule> r = {
      {"t2hoi", {"caption"}, "caption"},
      {"t2hoi_length", {"caption", "seconds", "frames"}, "caption", true},
      {"hoi2t", {"motion", "object"}, "motion"},
      {"predict", {"motion", "object"}, "motion"},
      {"interpolate", {"motion", "object"}, "motion"},
      {"handgen", {"motion", "object"}, "motion"},
  };
  return r;
}

std::string braced_list(const std::vector<std::string>& names) {
  std::string s;
  for (const auto& n : names) s += (s.empty() ? "{" : ", {") + n + "}";
  return s;
}

std::string comma_list(const std::vector<std::string>& names) {
  std::string s;
  for (const auto& n : names) s += (s.empty() ? "" : ", ") + n;
  return s;
}

bool known_placeholder(const std::string& name) {
  const auto& k = placeholder_names();
  return std::find(k.begin(), k.end(), name) != k.end();
}

// One placeholder occurrence: its name and where `{` and `}` are.
struct Slot {
  std::string name;
  size_t begin = 0;  // index of '{'
  size_t end = 0;    // one past '}'
};

// The placeholders of `templ` in order; a '{' without '}' or an unknown name is an error that
// starts with `where` (what the template is).
std::vector<Slot> slots_of(const std::string& templ, const std::string& where) {
  std::vector<Slot> out;
  for (size_t i = templ.find('{'); i != std::string::npos; i = templ.find('{', i)) {
    const size_t close = templ.find('}', i);
    check(close != std::string::npos,
          where + " has a '{' without a closing '}'; placeholders are " + braced_list(placeholder_names()));
    Slot s{templ.substr(i + 1, close - i - 1), i, close + 1};
    check(known_placeholder(s.name),
          where + " has unknown placeholder {" + s.name + "}; use only " + braced_list(placeholder_names()));
    out.push_back(std::move(s));
    i = close + 1;
  }
  return out;
}

// Seconds with at most one decimal: 4 -> "4", 4.5 -> "4.5", 3.25 -> "3.3" (halves away from zero).
std::string format_seconds(double seconds) {
  const long long tenths = std::llround(seconds * 10);
  std::string s = std::to_string(tenths / 10);
  if (tenths % 10 != 0) s += "." + std::to_string(tenths % 10);
  return s;
}

void validate_template(const std::string& templ, const ListRule& rule, const std::string& where) {
  bool has_required = false;
  int lengths = 0;
  for (const auto& s : slots_of(templ, where)) {
    check(std::find(rule.allowed.begin(), rule.allowed.end(), s.name) != rule.allowed.end(),
          where + " uses {" + s.name + "}, which " + rule.name +
              " templates may not use (allowed: " + braced_list(rule.allowed) + "); remove it");
    has_required |= s.name == rule.required;
    lengths += s.name == "seconds" || s.name == "frames";
  }
  check(has_required,
        where + " lacks {" + rule.required + "}; every " + rule.name + " template must place it where the data goes");
  if (rule.one_length)
    check(lengths == 1, where + " uses " + (lengths == 0 ? "neither" : "more than one") +
                            " of {seconds} and {frames}; a " + rule.name + " template uses exactly one");
}

}  // namespace

const std::vector<Task>& all_tasks() {
  static const std::vector<Task> v = [] {
    std::vector<Task> t;
    for (const auto& [task, name] : task_table()) t.push_back(task);
    return t;
  }();
  return v;
}

std::string task_name(Task t) {
  for (const auto& [task, name] : task_table())
    if (task == t) return name;
  throw Error("task_name: unknown task value " + std::to_string(static_cast<int>(t)));
}

Task task_from_name(const std::string& name) {
  std::vector<std::string> known;
  for (const auto& [task, n] : task_table()) {
    if (name == n) return task;
    known.push_back(n);
  }
  throw Error("unknown task '" + name + "'; the tasks are " + comma_list(known));
}

const std::vector<std::string>& PromptTemplates::list_names() {
  static const std::vector<std::string> v = [] {
    std::vector<std::string> n;
    for (const auto& r : list_rules()) n.push_back(r.name);
    return n;
  }();
  return v;
}

PromptTemplates PromptTemplates::parse(const std::string& json_text, const std::string& source) {
  nlohmann::json j;
  try {
    j = nlohmann::json::parse(json_text);
  } catch (const nlohmann::json::exception& e) {  // parse errors, and numbers past a double
    throw Error(source + ": not valid JSON (" + e.what() + "); fix the syntax");
  }
  check(j.is_object(), source + ": must be a JSON object whose keys are " + comma_list(list_names()));
  for (const auto& [key, value] : j.items()) {
    const auto& n = list_names();
    check(std::find(n.begin(), n.end(), key) != n.end(),
          source + ": unknown key \"" + key + "\"; the keys are " + comma_list(n) + "; remove or rename it");
  }
  PromptTemplates out;
  for (const auto& rule : list_rules()) {
    const std::string list = source + ": \"" + rule.name + "\"";
    check(j.contains(rule.name), source + ": missing list \"" + rule.name + "\"; add an array of at least " +
                                     std::to_string(kMinTemplates) + " templates");
    const auto& arr = j.at(rule.name);
    check(arr.is_array(), list + " must be an array of template strings");
    check(arr.size() >= kMinTemplates,
          list + " has " + std::to_string(arr.size()) + " templates; give at least " + std::to_string(kMinTemplates));
    auto& templates = out.lists_[rule.name];
    for (size_t i = 0; i < arr.size(); ++i) {
      const std::string where = list + "[" + std::to_string(i) + "]";
      check(arr[i].is_string(), where + " must be a string");
      const auto templ = arr[i].get<std::string>();
      check(templ.find_first_not_of(" \t\r\n") != std::string::npos,
            where + " is empty; write a template or remove the entry");
      validate_template(templ, rule, where + " \"" + templ + "\"");
      const auto dup = std::find(templates.begin(), templates.end(), templ);
      check(dup == templates.end(),
            where + " repeats [" + std::to_string(dup - templates.begin()) + "] \"" + templ + "\"; remove one of them");
      templates.push_back(templ);
    }
  }
  return out;
}

PromptTemplates PromptTemplates::load(const std::string& path) { return parse(hoi::read_file(path), path); }

const PromptTemplates& PromptTemplates::builtin() {
  static const PromptTemplates t = parse(builtin_templates_json(), "src/hoi/tasks/templates.json (built in)");
  return t;
}

std::string PromptTemplates::to_json() const {
  nlohmann::ordered_json j = nlohmann::ordered_json::object();
  for (const auto& name : list_names()) j[name] = lists_.at(name);
  return j.dump(2) + "\n";
}

const std::vector<std::string>& PromptTemplates::all(const std::string& list) const {
  auto it = lists_.find(list);
  check(it != lists_.end(), "unknown template list '" + list + "'; the lists are " + comma_list(list_names()));
  return it->second;
}

std::vector<std::string> PromptTemplates::seen(const std::string& list) const {
  const auto& a = all(list);
  std::vector<std::string> out;
  for (size_t i = 0; i < a.size(); ++i)
    if (!is_held_out(i)) out.push_back(a[i]);
  return out;
}

std::vector<std::string> PromptTemplates::held_out(const std::string& list) const {
  const auto& a = all(list);
  std::vector<std::string> out;
  for (size_t i = 0; i < a.size(); ++i)
    if (is_held_out(i)) out.push_back(a[i]);
  return out;
}

std::string PromptTemplates::fill(const std::string& templ, const PromptFields& fields) {
  const std::string where = "template \"" + templ + "\"";
  auto text = [&](const std::string& value, const char* name) {
    check(!value.empty(), where + " uses {" + std::string(name) + "} but PromptFields." + name +
                              " is empty; set it or pick a template without {" + name + "}");
    return value;
  };
  std::string out;
  size_t at = 0;
  for (const auto& s : slots_of(templ, where)) {
    out += templ.substr(at, s.begin - at);
    if (s.name == "caption") {
      out += text(fields.caption, "caption");
    } else if (s.name == "motion") {
      out += text(fields.motion, "motion");
    } else if (s.name == "object") {
      out += text(fields.object, "object");
    } else if (s.name == "seconds") {
      std::ostringstream given;
      given << fields.seconds;
      check(fields.seconds >= 0.05,
            where + " uses {seconds} but PromptFields.seconds is " + given.str() + "; set a length of at least 0.1");
      out += format_seconds(fields.seconds);
    } else {
      check(fields.frames > 0, where + " uses {frames} but PromptFields.frames is " + std::to_string(fields.frames) +
                                   "; set a positive frame count");
      out += std::to_string(fields.frames);
    }
    at = s.end;
  }
  return out + templ.substr(at);
}

}  // namespace hoi::tasks
