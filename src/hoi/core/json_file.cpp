#include "hoi/core/json_file.h"

#include "hoi/core/error.h"
#include "hoi/core/files.h"

namespace hoi {

nlohmann::json read_json_file(const std::string& path, const std::string& fix) {
  try {
    return nlohmann::json::parse(read_file(path));
  } catch (const nlohmann::json::exception& e) {
    throw Error(path + ": not valid JSON (" + e.what() + "); " + fix);
  }
}

}  // namespace hoi
