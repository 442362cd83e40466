// JSON-lines files (manifests, corpus lines, generated captions): each non-blank line parsed,
// with where it is for messages.
#pragma once
#include <nlohmann/json.hpp>

#include <string>
#include <vector>

namespace hoi::data {

struct JsonLine {
  std::string where;  // "PATH:LINE"
  nlohmann::json value;
};

// The values of `path`'s non-blank lines. Throws hoi::Error naming the file when it cannot be
// read, or the file and line of a line that is not valid JSON, with `fix` appended to the latter
// (e.g. "; rebuild the corpus").
std::vector<JsonLine> read_json_lines(const std::string& path, const std::string& fix = "");

}  // namespace hoi::data
