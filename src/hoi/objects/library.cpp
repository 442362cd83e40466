// ObjectLibrary: builds catalogue objects on demand and keeps the scanned meshes' grids in a
// safetensors cache, validated against the meshes and settings that made them.
#include "hoi/objects/library.h"

#include <ATen/ATen.h>
#include <nlohmann/json.hpp>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <optional>
#include <set>

#include "hoi/core/assets.h"
#include "hoi/core/error.h"
#include "hoi/io/safetensors.h"
#include "hoi/objects/catalog.h"
#include "hoi/objects/user_objects.h"

namespace hoi::objects {
namespace {

constexpr const char* kFormat = "hoigpt-object-sdf-1";

struct Fnv {
  uint64_t h = 1469598103934665603ull;
  void add(const void* data, size_t n) {
    const auto* p = static_cast<const unsigned char*>(data);
    for (size_t i = 0; i < n; ++i) h = (h ^ p[i]) * 1099511628211ull;
  }
};

// Identifies what a cached grid was built from: the scanned parts' meshes and grid settings.
std::string grid_digest(const ObjectDefinition& d, const LibraryOptions& o) {
  Fnv f;
  f.add(&o.grid_resolution, sizeof o.grid_resolution);
  f.add(&o.grid_padding, sizeof o.grid_padding);
  for (const auto& p : d.parts) {
    if (!p.solids.empty()) continue;
    f.add(p.name.data(), p.name.size());
    f.add(p.mesh.vertices.data(), p.mesh.vertices.size() * sizeof(geometry::Vec3f));
    f.add(p.mesh.faces.data(), p.mesh.faces.size() * sizeof(p.mesh.faces[0]));
  }
  char hex[17];
  std::snprintf(hex, sizeof hex, "%016llx", static_cast<unsigned long long>(f.h));
  return hex;
}

// The cached grids when the file exists and matches `digest` in every field; nullopt otherwise
// (missing, corrupt, stale), and the caller rebuilds.
std::optional<std::vector<geometry::SdfGrid>> load_cached(const std::string& path, const ObjectDefinition& d,
                                                          const std::string& digest) {
  if (!std::filesystem::exists(path)) return std::nullopt;
  io::SafetensorsFile file;
  try {
    file = io::load_safetensors(path);
  } catch (const Error&) {
    return std::nullopt;
  }
  auto meta = [&](const char* key) {
    auto it = file.metadata.find(key);
    return it == file.metadata.end() ? std::string() : it->second;
  };
  if (meta("format") != kFormat || meta("object") != d.name || meta("digest") != digest) return std::nullopt;
  std::vector<geometry::SdfGrid> grids;
  for (const auto& p : d.parts) {
    if (!p.solids.empty()) continue;
    const std::string v = p.name + ".values", o = p.name + ".origin", s = p.name + ".spacing";
    if (!file.has(v) || !file.has(o) || !file.has(s)) return std::nullopt;
    const auto& values = file.tensors.at(v);
    const auto& origin = file.tensors.at(o);
    const auto& spacing = file.tensors.at(s);
    if (values.scalar_type() != at::kFloat || values.dim() != 3 || values.size(0) < 2 || values.size(1) < 2 ||
        values.size(2) < 2 || !at::isfinite(values).all().item<bool>())
      return std::nullopt;
    if (origin.scalar_type() != at::kFloat || origin.numel() != 3 || !at::isfinite(origin).all().item<bool>())
      return std::nullopt;
    if (spacing.scalar_type() != at::kFloat || spacing.numel() != 1) return std::nullopt;
    geometry::SdfGrid g;
    g.spacing = spacing.item<float>();
    if (!std::isfinite(g.spacing) || g.spacing <= 0) return std::nullopt;
    const auto oc = origin.contiguous();
    g.origin = {oc.data_ptr<float>()[0], oc.data_ptr<float>()[1], oc.data_ptr<float>()[2]};
    g.nz = static_cast<int>(values.size(0));
    g.ny = static_cast<int>(values.size(1));
    g.nx = static_cast<int>(values.size(2));
    const auto vc = values.contiguous();
    g.values.assign(vc.data_ptr<float>(), vc.data_ptr<float>() + vc.numel());
    grids.push_back(std::move(g));
  }
  return grids;
}

// Writes the grids atomically; a cache that cannot be written (read-only folder) only costs a
// rebuild next time, so failures are not errors.
void save_cached(const std::string& path, const ObjectDefinition& d, const std::string& digest,
                 const std::vector<geometry::SdfGrid>& grids) {
  std::map<std::string, torch::Tensor> tensors;
  size_t next = 0;
  for (const auto& p : d.parts) {
    if (!p.solids.empty()) continue;
    const auto& g = grids[next++];
    tensors[p.name + ".values"] = g.tensor();                                        // [nz, ny, nx]
    tensors[p.name + ".origin"] = at::tensor({g.origin.x, g.origin.y, g.origin.z});  // [3]
    tensors[p.name + ".spacing"] = at::tensor({g.spacing});                          // [1]
  }
  try {
    std::filesystem::create_directories(std::filesystem::path(path).parent_path());
    io::save_safetensors(path, tensors, {{"format", kFormat}, {"object", d.name}, {"digest", digest}});
  } catch (const Error&) {
  } catch (const std::filesystem::filesystem_error&) {}
}

GridSource cached_grids(const LibraryOptions& options, const std::string& path) {
  return [options, path](const ObjectDefinition& d) {
    const std::string digest = grid_digest(d, options);
    if (options.use_cache)
      if (auto cached = load_cached(path, d, digest)) return *cached;
    auto grids = build_grids(options.grid_resolution, options.grid_padding)(d);
    if (options.use_cache) save_cached(path, d, digest, grids);
    return grids;
  };
}

nlohmann::json vec(const geometry::Vec3f& v) { return {v.x, v.y, v.z}; }

}  // namespace

ObjectLibrary::ObjectLibrary(LibraryOptions options) : options_(std::move(options)) {
  check(options_.grid_resolution >= 8 && options_.grid_resolution <= 512,
        "hoi::objects::LibraryOptions: grid_resolution = " + std::to_string(options_.grid_resolution) +
            "; pass 8..512 samples along the longest side (64 is the default)");
  check(std::isfinite(options_.grid_padding) && options_.grid_padding >= 0,
        "hoi::objects::LibraryOptions: grid_padding = " + std::to_string(options_.grid_padding) +
            " must be a finite length >= 0 in metres");
  if (options_.cache_dir.empty()) options_.cache_dir = (std::filesystem::path(assets_dir()) / "cache").string();
  names_ = catalog_names();
  const std::set<std::string> builtin(names_.begin(), names_.end());
  for (const auto& dir : options_.user_dirs) {
    std::error_code ec;
    check(std::filesystem::is_directory(dir, ec),
          "objects folder '" + dir + "' does not exist; import an object into it with `hoigpt objects import --out " +
              dir + "` or leave it out");
    std::vector<std::filesystem::path> files;
    for (const auto& e : std::filesystem::directory_iterator(dir))
      if (e.is_regular_file() && e.path().extension() == ".safetensors") files.push_back(e.path());
    std::sort(files.begin(), files.end());
    for (const auto& path : files) {
      const std::string name = path.stem().string();
      auto file = read_object_file(path.string());
      if (!file) {  // a dataset's record of an object: fine when the library has that object
        if (!builtin.count(name)) load_user_object(path.string());  // throws, naming the fix
        continue;
      }
      check(!builtin.count(name), "'" + path.string() + "' is an imported object called '" + name +
                                      "', which is a built-in object's name; import it again with another --name");
      if (auto seen = user_.find(name); seen != user_.end())
        throw Error("objects '" + seen->second.first + "' and '" + path.string() +
                    "' have the same name; rename one (import it again with another --name)");
      if (auto d = file->metadata.find("display"); d != file->metadata.end()) user_display_[name] = d->second;
      user_.emplace(name, std::make_pair(path.string(), std::move(file->definition)));
    }
  }
  for (const auto& [name, entry] : user_) names_.push_back(name);
}

std::string default_user_objects_dir() { return (std::filesystem::path(assets_dir()) / "user-objects").string(); }

LibraryOptions dataset_library_options(const std::string& dataset_dir, LibraryOptions base) {
  if (dataset_dir.empty()) return base;
  const auto dir = std::filesystem::path(dataset_dir) / "objects";
  std::error_code ec;
  if (std::filesystem::is_directory(dir, ec)) base.user_dirs.push_back(dir.string());
  return base;
}

std::set<std::string> dataset_object_names(const std::string& dataset_dir) {
  ObjectLibrary library(dataset_library_options(dataset_dir));
  return {library.names().begin(), library.names().end()};
}

const std::vector<std::string>& ObjectLibrary::names() const { return names_; }

std::string ObjectLibrary::user_file(const std::string& name) const {
  auto it = user_.find(name);
  return it == user_.end() ? "" : it->second.first;
}

std::string ObjectLibrary::user_display(const std::string& name) const {
  auto it = user_display_.find(name);
  return it == user_display_.end() ? "" : it->second;
}

bool ObjectLibrary::contains(const std::string& name) const {
  const auto& n = names();
  return std::find(n.begin(), n.end(), name) != n.end();
}

std::string ObjectLibrary::cache_path(const std::string& name) const {
  return (std::filesystem::path(options_.cache_dir) /
          (name + "_sdf_" + std::to_string(options_.grid_resolution) + ".safetensors"))
      .string();
}

std::shared_ptr<const Object> ObjectLibrary::get(const std::string& name) const {
  std::lock_guard<std::mutex> lock(mutex_);
  auto it = objects_.find(name);
  if (it != objects_.end()) return it->second;
  auto user = user_.find(name);
  if (user == user_.end() && !contains(name)) {
    std::string known;
    for (const auto& n : names_) known += (known.empty() ? "" : ", ") + n;
    throw Error("unknown object '" + name + "'; known objects: " + known);
  }
  auto object = std::make_shared<const Object>(user != user_.end() ? user->second.second : make_definition(name),
                                               cached_grids(options_, cache_path(name)));
  objects_.emplace(name, object);
  return object;
}

void ObjectLibrary::prepare_all() const {
  for (const auto& n : names()) get(n)->prepare_sdf();
}

nlohmann::json describe(const Object& o) {
  nlohmann::json parts = nlohmann::json::array();
  for (const auto& p : o.parts())
    parts.push_back({{"name", p.name}, {"vertices", p.mesh.vertices.size()}, {"faces", p.mesh.faces.size()}});
  const auto& b = o.canonical_bounds();
  const auto [lo, hi] = o.articulation_range();
  return {{"name", o.name()},
          {"category", to_string(o.category())},
          {"description", o.description()},
          {"parts", parts},
          {"size_m", vec(o.rest_size())},
          {"canonical_bounds_m", {{"lo", vec(b.lo)}, {"hi", vec(b.hi)}}},
          {"rest_height_m", o.rest_height()},
          {"articulation_range_rad", {lo, hi}},
          {"points", Object::kNumPoints},
          {"sdf", o.analytic() ? "analytic" : "grid"}};
}

}  // namespace hoi::objects
