#include "hoi/core/assets.h"

#include <cstdlib>
#include <filesystem>

#include "hoi/core/error.h"

namespace hoi {
namespace {
std::string& override_dir() {
  static std::string dir;
  return dir;
}
}  // namespace

std::string assets_dir() {
  if (!override_dir().empty()) return override_dir();
  if (const char* env = std::getenv("HOIGPT_ASSETS"); env && *env) return env;
  return HOIGPT_DEFAULT_ASSETS;
}

void set_assets_dir(const std::string& dir) { override_dir() = dir; }

std::string asset_path(const std::string& relative) {
  std::filesystem::path p = std::filesystem::path(assets_dir()) / relative;
  if (!std::filesystem::exists(p)) {
    throw Error("asset '" + p.string() +
                "' not found: run `make setup` (or point HOIGPT_ASSETS / "
                "--assets at a folder that has it)");
  }
  return p.string();
}

}  // namespace hoi
