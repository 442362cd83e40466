// A whole JSON file: what every config, vocabulary and model-folder reader parses.
#pragma once
#include <nlohmann/json.hpp>

#include <string>

namespace hoi {

// The JSON document in `path`; throws hoi::Error naming the file (unreadable, or "not valid JSON"
// with the parser's reason and the fix).
nlohmann::json read_json_file(const std::string& path);

}  // namespace hoi
