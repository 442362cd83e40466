// A whole JSON file: what every config, vocabulary and model-folder reader parses.
#pragma once
#include <nlohmann/json.hpp>

#include <string>

namespace hoi {

// The JSON document in `path`; throws hoi::Error naming the file (unreadable, or "not valid JSON"
// with the parser's reason and `fix`, what the user should do about it).
nlohmann::json read_json_file(const std::string& path, const std::string& fix = "fix or delete the file");

}  // namespace hoi
