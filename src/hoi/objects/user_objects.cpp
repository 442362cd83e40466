// Importing objects from mesh files and the file that keeps them: the meshes are read through
// geometry/mesh_file.h, framed as the built-in objects are, checked, and stored beside the
// points a dataset's objects/ folder holds, so that the library can rebuild them.
#include "hoi/objects/user_objects.h"

#include <ATen/ATen.h>

#include <algorithm>
#include <cctype>
#include <cmath>
#include <cstdio>
#include <filesystem>

#include "hoi/core/error.h"
#include "hoi/geometry/mesh_file.h"
#include "hoi/io/safetensors.h"
#include "hoi/objects/catalog.h"

namespace hoi::objects {

using geometry::Mat3f;
using geometry::TriMesh;
using geometry::Vec3f;

namespace {

constexpr const char* kFormat = "hoigpt-object-1";
constexpr float kLongest = 1.5f;    // metres: longer objects suggest a file in millimetres
constexpr float kShortest = 0.01f;  // metres: shorter ones suggest a scale applied twice

std::string fmt(float v) {
  char b[32];
  std::snprintf(b, sizeof b, "%.9g", v);
  return b;
}

// "x", "-y", ... as a unit vector; `option` names the flag in the error.
Vec3f parse_axis(const std::string& s, const std::string& option) {
  const bool neg = !s.empty() && s[0] == '-';
  const std::string a = neg ? s.substr(1) : s;
  Vec3f v{0, 0, 0};
  if (a == "x")
    v.x = 1;
  else if (a == "y")
    v.y = 1;
  else if (a == "z")
    v.z = 1;
  else
    throw Error(option + " '" + s + "': give x, y, z, -x, -y or -z");
  return neg ? -v : v;
}

// The rotation that turns the unit axis `a` onto +z by the shortest turn (half a turn about x for -z).
Mat3f onto_z(const Vec3f& a) {
  const Vec3f z{0, 0, 1};
  const float c = geometry::dot(a, z);
  if (c > 0.999f) return Mat3f{};
  if (c < -0.999f) return geometry::rotation_about(Vec3f{1, 0, 0}, 3.14159265f);
  return geometry::rotation_about(geometry::cross(a, z), std::acos(c));
}

// Volume enclosed by the faces, positive when they are wound outward (about the box centre, so that
// an open mesh still gives a sensible sign).
double signed_volume(const TriMesh& m) {
  const Vec3f c = geometry::bounds(m.vertices).center();
  double v = 0;
  for (const auto& f : m.faces) {
    const Vec3f a = m.vertices[f[0]] - c, b = m.vertices[f[1]] - c, d = m.vertices[f[2]] - c;
    v += geometry::dot(a, geometry::cross(b, d)) / 6.0;
  }
  return v;
}

std::string meta_or(const io::SafetensorsFile& f, const std::string& key, const std::string& fallback = "") {
  auto it = f.metadata.find(key);
  return it == f.metadata.end() ? fallback : it->second;
}

}  // namespace

bool valid_object_name(const std::string& name) {
  if (name.empty() || name.size() > 64 || name[0] == '-') return false;
  return std::all_of(name.begin(), name.end(),
                     [](char c) { return std::isalnum(static_cast<unsigned char>(c)) || c == '_' || c == '-'; });
}

ImportResult import_object(const ImportOptions& o) {
  check(valid_object_name(o.name), "objects import: --name '" + o.name +
                                       "' must be 1-64 letters, digits, '_' or '-' (not starting with '-')");
  const auto& builtin = catalog_names();
  check(std::find(builtin.begin(), builtin.end(), o.name) == builtin.end(),
        "objects import: '" + o.name + "' is a built-in object; give the import another --name");
  const bool rigid = !o.mesh.empty();
  const bool parts = !o.top.empty() || !o.bottom.empty();
  check(rigid || parts, "objects import: give --mesh FILE (a rigid object) or --bottom FILE --top FILE (an "
                        "articulated one)");
  check(!(rigid && parts), "objects import: give either --mesh FILE (a rigid object) or --bottom FILE --top FILE "
                           "(an articulated one), not both");
  check(rigid || (!o.top.empty() && !o.bottom.empty()),
        "objects import: an articulated object needs both --bottom FILE and --top FILE");
  check(std::isfinite(o.scale) && o.scale > 0,
        "objects import: --scale " + fmt(o.scale) + " must be a finite number > 0 (0.001 for millimetres)");
  if (!rigid)
    check(std::isfinite(o.range[0]) && std::isfinite(o.range[1]) && o.range[0] < o.range[1],
          "objects import: --range " + fmt(o.range[0]) + "," + fmt(o.range[1]) +
              " must be two finite angles in radians with min < max");
  check(std::isfinite(o.pivot.x) && std::isfinite(o.pivot.y) && std::isfinite(o.pivot.z),
        "objects import: --pivot must be three finite numbers");

  const Mat3f up = onto_z(parse_axis(o.up, "--up"));
  // Articulated: canonical = hinge (A) (p - pivot), world at rest = up (p - pivot), so
  // rest_rotation = up A^T. Rigid: canonical = up p less its box centre, rest_rotation = identity.
  const Mat3f hinge = rigid ? Mat3f{} : onto_z(parse_axis(o.axis, "--axis"));
  const Mat3f to_canonical = rigid ? up : hinge;

  ImportResult r;
  ObjectDefinition d;
  d.name = o.name;
  d.category = rigid ? Category::rigid : Category::articulated;
  const std::vector<std::pair<std::string, std::string>> sources =
      rigid ? std::vector<std::pair<std::string, std::string>>{{"bottom", o.mesh}}
            : std::vector<std::pair<std::string, std::string>>{{"bottom", o.bottom}, {"top", o.top}};
  for (const auto& [part, file] : sources) {
    const geometry::MeshFile mf = geometry::read_mesh_file(file, {o.scale});
    TriMesh m = geometry::transformed(mf.mesh, to_canonical, to_canonical * (o.pivot * (rigid ? 0.f : -o.scale)));
    ImportedPart info{part, file, static_cast<int64_t>(m.vertices.size()), static_cast<int64_t>(m.faces.size()),
                      mf.degenerate_faces, 0, false};
    if (signed_volume(m) < 0) {
      for (auto& f : m.faces) std::swap(f[1], f[2]);
      info.flipped = true;
      r.warnings.push_back("'" + file + "': its faces are wound inward (clockwise seen from outside); they were " +
                           "turned so that normals point out");
    }
    info.boundary_edges = static_cast<int64_t>(geometry::boundary_edges(m).size());
    if (info.boundary_edges > 0)
      r.warnings.push_back("'" + file + "' is not watertight: " + std::to_string(info.boundary_edges) +
                           " edges border a hole. Its inside is taken from generalised winding numbers (>= 1/2 "
                           "inside), which tolerate small holes; check `hoigpt objects show " +
                           o.name + "`, and close large holes in a mesh editor");
    if (mf.degenerate_faces > 0)
      r.warnings.push_back("'" + file + "': " + std::to_string(mf.degenerate_faces) +
                           " faces without area were dropped");
    d.parts.push_back({part, std::move(m), {}});
    r.parts.push_back(info);
  }
  r.file_rotation = to_canonical;
  r.file_offset = to_canonical * (o.pivot * (rigid ? 0.f : -o.scale));
  if (rigid) {
    const Vec3f centre = geometry::bounds(d.parts[0].mesh.vertices).center();
    for (auto& v : d.parts[0].mesh.vertices) v = v - centre;
    r.file_offset = r.file_offset - centre;
  } else {
    d.articulation_range = o.range;
    d.rest_rotation = up * hinge.transposed();
  }
  std::string files;
  for (const auto& [part, file] : sources)
    files += (files.empty() ? "" : ", ") + std::filesystem::path(file).filename().string();
  d.description = o.description.empty() ? "imported from " + files : o.description;

  std::vector<Vec3f> all;
  for (const auto& p : d.parts) all.insert(all.end(), p.mesh.vertices.begin(), p.mesh.vertices.end());
  const Vec3f size = geometry::bounds(all).size();
  const float longest = std::max({size.x, size.y, size.z});
  if (longest > kLongest)
    r.warnings.push_back("the object is " + fmt(longest) + " m long; if the files are in millimetres or "
                         "centimetres, give --units mm|cm (or --scale)");
  if (longest < kShortest)
    r.warnings.push_back("the object is only " + fmt(longest) + " m long; check --units / --scale (the files' "
                         "coordinates are multiplied by " + fmt(o.scale) + ")");

  auto grids = build_grids(o.grid_resolution, o.grid_padding)(d);
  for (size_t k = 0; k < grids.size(); ++k)
    if (*std::min_element(grids[k].values.begin(), grids[k].values.end()) >= 0)
      r.warnings.push_back("'" + sources[k].second + "' encloses no volume: its signed distance is positive "
                           "everywhere, so nothing is ever inside it; give a closed surface, not a sheet");
  auto object = std::make_shared<const Object>(d, [grids](const ObjectDefinition&) { return grids; });
  object->prepare_sdf();
  r.object = std::move(object);

  std::string watertight;
  for (const auto& p : r.parts)
    watertight += (watertight.empty() ? "" : ", ") + p.name + "=" +
                  (p.boundary_edges ? "no (" + std::to_string(p.boundary_edges) + " boundary edges)" : "yes");
  std::string source;
  for (const auto& [part, file] : sources) source += (source.empty() ? "" : ", ") + part + "=" + file;
  r.metadata = {{"source", source},
                {"scale", fmt(o.scale)},
                {"up", o.up},
                {"watertight", watertight},
                {"sdf", "grid, sign from generalised winding numbers"}};
  if (!o.display.empty()) r.metadata["display"] = o.display;
  if (!rigid) {
    r.metadata["axis"] = o.axis;
    r.metadata["pivot"] = fmt(o.pivot.x) + "," + fmt(o.pivot.y) + "," + fmt(o.pivot.z);
  }
  return r;
}

void save_user_object(const std::string& path, const Object& object, const std::map<std::string, std::string>& extra) {
  std::map<std::string, torch::Tensor> t{
      {"points", object.points()}, {"normals", object.normals()}, {"point_parts", object.point_parts()}};
  for (const auto& p : object.parts()) {
    const auto nv = static_cast<int64_t>(p.mesh.vertices.size()), nf = static_cast<int64_t>(p.mesh.faces.size());
    t[p.name + ".vertices"] =
        at::from_blob(const_cast<Vec3f*>(p.mesh.vertices.data()), {nv, 3}, at::kFloat).clone();  // [V,3]
    t[p.name + ".faces"] = at::from_blob(const_cast<std::array<int32_t, 3>*>(p.mesh.faces.data()), {nf, 3}, at::kInt)
                               .clone();  // [F,3]
  }
  auto R = at::empty({3, 3}, at::kFloat);  // [3,3] canonical -> world at rest
  auto Ra = R.accessor<float, 2>();
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j) Ra[i][j] = object.rest_rotation().m[i][j];
  t["rest_rotation"] = R;
  std::map<std::string, std::string> meta = extra;
  meta["format"] = kFormat;
  meta["object"] = object.name();
  meta["category"] = to_string(object.category());
  meta["articulation_min"] = fmt(object.articulation_range()[0]);
  meta["articulation_max"] = fmt(object.articulation_range()[1]);
  meta["description"] = object.description();
  meta["origin"] = "user";
  const auto parent = std::filesystem::path(path).parent_path();
  std::error_code ec;
  if (!parent.empty()) std::filesystem::create_directories(parent, ec);
  check(!ec, "cannot create the objects folder '" + parent.string() + "': " + ec.message());
  io::save_safetensors(path, t, meta);
}

std::optional<UserObjectFile> read_object_file(const std::string& path) {
  const io::SafetensorsFile f = io::load_safetensors(path);
  const std::string format = meta_or(f, "format");
  if (format.empty()) return std::nullopt;
  const std::string fix = "; import the object again with `hoigpt objects import`";
  check(format == kFormat, "'" + path + "' has format '" + format + "', not " + kFormat + fix);
  UserObjectFile out;
  out.metadata = f.metadata;
  ObjectDefinition& d = out.definition;
  d.name = f.meta("object", path, fix);
  const std::string stem = std::filesystem::path(path).stem().string();
  check(d.name == stem, "'" + path + "' holds object '" + d.name + "'; the file must be called '" + d.name +
                            ".safetensors' (rename it back)");
  const std::string category = f.meta("category", path, fix);
  check(category == "rigid" || category == "articulated",
        "'" + path + "': category '" + category + "' must be rigid or articulated" + fix);
  d.category = category == "rigid" ? Category::rigid : Category::articulated;
  d.description = meta_or(f, "description");
  for (const char* part : {"bottom", "top"}) {
    if (std::string(part) == "top" && d.category == Category::rigid) break;
    const std::string vn = std::string(part) + ".vertices", fn = std::string(part) + ".faces";
    const auto& V = f.at(vn, path);
    const auto& F = f.at(fn, path);
    check(V.scalar_type() == at::kFloat && V.dim() == 2 && V.size(1) == 3,
          "'" + path + "': " + vn + " must be [V, 3] F32" + fix);
    check(F.scalar_type() == at::kInt && F.dim() == 2 && F.size(1) == 3,
          "'" + path + "': " + fn + " must be [F, 3] I32" + fix);
    Part p{part, {}, {}};
    const float* v = V.data_ptr<float>();
    for (int64_t i = 0; i < V.size(0); ++i) p.mesh.vertices.push_back({v[3 * i], v[3 * i + 1], v[3 * i + 2]});
    const int32_t* fi = F.data_ptr<int32_t>();
    for (int64_t i = 0; i < F.size(0); ++i) p.mesh.faces.push_back({fi[3 * i], fi[3 * i + 1], fi[3 * i + 2]});
    geometry::validate(p.mesh, "'" + path + "' part '" + p.name + "'");
    d.parts.push_back(std::move(p));
  }
  const auto& R = f.at("rest_rotation", path);
  check(R.scalar_type() == at::kFloat && R.dim() == 2 && R.size(0) == 3 && R.size(1) == 3,
        "'" + path + "': rest_rotation must be [3, 3] F32" + fix);
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j) d.rest_rotation.m[i][j] = R.data_ptr<float>()[3 * i + j];
  for (int k = 0; k < 2; ++k) {
    const std::string key = k ? "articulation_max" : "articulation_min";
    const std::string s = f.meta(key, path, fix);
    char* end = nullptr;
    d.articulation_range[k] = std::strtof(s.c_str(), &end);
    check(end && *end == 0 && !s.empty(), "'" + path + "': " + key + " '" + s + "' is not a number" + fix);
  }
  return out;
}

UserObjectFile load_user_object(const std::string& path) {
  auto f = read_object_file(path);
  check(f.has_value(), "'" + path +
                           "' holds no part meshes (a dataset's record of an object, points only), so the library "
                           "cannot rebuild it; import the object from its mesh files with `hoigpt objects import`");
  return std::move(*f);
}

}  // namespace hoi::objects
