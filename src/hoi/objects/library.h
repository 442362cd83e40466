// The object library: the catalogue's objects and imported ones by name, built on first use, with
// the signed-distance grids of mesh parts cached on disk so that only the first run pays for them.
#pragma once
#include <nlohmann/json_fwd.hpp>

#include <map>
#include <memory>
#include <mutex>
#include <set>
#include <string>
#include <vector>

#include "hoi/objects/object.h"

namespace hoi::objects {

struct LibraryOptions {
  std::string cache_dir;        // grid cache folder; "" = <assets_dir()>/cache
  int grid_resolution = 64;     // grid samples along a scanned part's longest side
  float grid_padding = 0.015f;  // metres of grid beyond a scanned part's bounds
  bool use_cache = true;        // false: build grids in memory, never read or write files
  std::vector<std::string> user_dirs;  // folders of imported objects (<name>.safetensors, `objects import`)
};

// Where `hoigpt objects import` writes by default and `objects list` / `show` also look:
// <assets_dir()>/user-objects.
std::string default_user_objects_dir();

// The options of a library that also holds the objects imported into a dataset folder
// (DATASET/objects/, where `objects import --out DATASET/objects` puts them); a dataset without
// that folder gets the built-in objects alone.
LibraryOptions dataset_library_options(const std::string& dataset_dir, LibraryOptions base = {});
// Every object name such a library holds: what Dataset::open needs to accept the dataset's lines.
std::set<std::string> dataset_object_names(const std::string& dataset_dir);

class ObjectLibrary {
 public:
  // Reads the imported objects of options.user_dirs (their meshes; objects are built on first
  // use). A dataset's records of built-in objects (points only) are skipped. Throws hoi::Error
  // naming the file for a missing folder, a damaged file, a record without meshes of an object
  // the library lacks, or a name that a built-in object or another folder already has.
  explicit ObjectLibrary(LibraryOptions options = {});

  // Every object name: built-in rigid ones, then articulated ones, then imported ones by name.
  const std::vector<std::string>& names() const;
  bool contains(const std::string& name) const;
  // The object `name`, built on first use (meshes and surface points, milliseconds); grids of
  // scanned meshes load or build on its first signed-distance query. Throws hoi::Error listing
  // the known names for an unknown one. Thread-safe.
  std::shared_ptr<const Object> get(const std::string& name) const;
  // Builds every object and every grid now (what `make setup` or a benchmark wants first).
  void prepare_all() const;

  const LibraryOptions& options() const { return options_; }
  // Where the grids of `name` are cached: <cache_dir>/<name>_sdf_<resolution>.safetensors.
  std::string cache_path(const std::string& name) const;
  // The file an imported object was read from; "" for a built-in one (or an unknown name).
  std::string user_file(const std::string& name) const;
  // How captions name an imported object (its file's "display", e.g. "box" for arctic_box); ""
  // for a built-in one or an imported one without it.
  std::string user_display(const std::string& name) const;

 private:
  LibraryOptions options_;
  std::vector<std::string> names_;
  std::map<std::string, std::pair<std::string, ObjectDefinition>> user_;  // name -> (file, definition)
  std::map<std::string, std::string> user_display_;                        // name -> display name
  mutable std::mutex mutex_;
  mutable std::map<std::string, std::shared_ptr<const Object>> objects_;
};

// One object as JSON, for `hoigpt objects list --json` and `show`: name, category, description,
// parts (name, vertices, faces), size_m (rest extents x, y, z), canonical bounds, rest height,
// articulation range, points, sdf ("analytic" | "grid").
nlohmann::json describe(const Object& object);

}  // namespace hoi::objects
