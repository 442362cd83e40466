// The five HOIGPT tasks and the instruction templates their prompts are drawn from: a JSON file of
// template lists (the one in this folder is compiled in), validated on load, with a fixed fifth of
// every list held out so that evaluation can use instructions the model never saw.
#pragma once
#include <cstddef>
#include <cstdint>
#include <map>
#include <string>
#include <vector>

namespace hoi::tasks {

enum class Task { kTextToHoi, kHoiToText, kPredict, kInterpolate, kHandGen };
const std::vector<Task>& all_tasks();
std::string task_name(Task t);                 // "t2hoi", "hoi2t", "predict", "interpolate", "handgen"
Task task_from_name(const std::string& name);  // throws hoi::Error listing the five names

// What a template's placeholders are filled with.
struct PromptFields {
  std::string caption;  // {caption}: the sentence
  std::string motion;   // {motion}: an HOI token stream in its text form "<hoi> … </hoi>"
  std::string object;   // {object}: the object's display name ("water bottle")
  double seconds = 0;   // {seconds}: printed with at most one decimal ("4", "4.5")
  int64_t frames = 0;   // {frames}: at 20 fps
};

// Template lists by name: "t2hoi" ({caption}), "t2hoi_length" ({caption} and exactly one of
// {seconds} / {frames}), "hoi2t", "predict", "interpolate", "handgen" ({motion}, optionally
// {object}).
class PromptTemplates {
 public:
  // The list names, in file order.
  static const std::vector<std::string>& list_names();
  // Parses and validates `json_text` (`source` names it in errors): an object with exactly the six
  // lists, each at least kMinTemplates distinct non-empty strings using only the placeholders its
  // list allows and every one it requires.
  static PromptTemplates parse(const std::string& json_text, const std::string& source);
  static PromptTemplates load(const std::string& path);
  // The templates.json of this folder, embedded at build time.
  static const PromptTemplates& builtin();
  // parse(to_json()) gives the same templates.
  std::string to_json() const;

  // Every template of `list`, in file order; throws hoi::Error listing the names for an unknown one.
  const std::vector<std::string>& all(const std::string& list) const;
  // A fixed fifth held out: template index i is held out when i % 5 == 4.
  std::vector<std::string> seen(const std::string& list) const;
  std::vector<std::string> held_out(const std::string& list) const;
  static bool is_held_out(size_t index) { return index % 5 == 4; }

  // `templ` with every placeholder replaced (field text is inserted as is, never re-read as a
  // template). A placeholder the fields leave empty (or <= 0 for seconds / frames) and an unknown
  // placeholder are errors naming it.
  static std::string fill(const std::string& templ, const PromptFields& fields);

  static constexpr size_t kMinTemplates = 5;  // per list; the builtin file has at least 24

 private:
  std::map<std::string, std::vector<std::string>> lists_;
};

}  // namespace hoi::tasks
