// Locates the asset folder that `make setup` fills from the npm registry (hand model, meshes).
#pragma once
#include <string>

namespace hoi {

// The asset folder: set_assets_dir() if called, else $HOIGPT_ASSETS, else the build's default
// (~/.cache/hoigpt/assets).
std::string assets_dir();
void set_assets_dir(const std::string& dir);

// Path of a file inside the asset folder; throws hoi::Error naming the file and `make setup`
// as the fix when it does not exist.
std::string asset_path(const std::string& relative);

}  // namespace hoi
