// `hoigpt objects …`: the object library (list), pictures of its objects (show) and objects
// imported from mesh files (import).
#include <CLI/CLI.hpp>
#include <nlohmann/json.hpp>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <iomanip>
#include <iostream>
#include <map>
#include <sstream>
#include <vector>

#include "apps/cli.h"
#include "hoi/core/error.h"
#include "hoi/objects/library.h"
#include "hoi/objects/user_objects.h"
#include "hoi/render/panel_grid.h"
#include "hoi/render/png.h"

namespace hoi::cli {
namespace {

struct ObjectsArgs {
  bool json = false;
  std::string name = "all";
  std::string png;
  double angle = NAN;  // NaN: halfway through the articulation range
  int columns = 6;
  std::vector<std::string> objects_dirs;  // folders of imported objects, beside the default one
};

// The library with the imported objects of --objects-dir and of the default folder (when it exists).
objects::ObjectLibrary library(const ObjectsArgs& a) {
  objects::LibraryOptions options;
  options.user_dirs = a.objects_dirs;
  const std::string fallback = objects::default_user_objects_dir();
  std::error_code ec;
  if (std::filesystem::is_directory(fallback, ec) &&
      std::find(options.user_dirs.begin(), options.user_dirs.end(), fallback) == options.user_dirs.end())
    options.user_dirs.push_back(fallback);
  return objects::ObjectLibrary(options);
}

int run_list(const ObjectsArgs& a) {
  const auto lib = library(a);
  nlohmann::json all = nlohmann::json::array();
  for (const auto& n : lib.names()) {
    all.push_back(objects::describe(*lib.get(n)));
    if (!lib.user_file(n).empty()) all.back()["file"] = lib.user_file(n);
  }
  if (a.json) {
    std::cout << all.dump(2) << "\n";
    return 0;
  }
  size_t articulated = 0;
  std::cout << std::left << std::setw(18) << "name" << std::setw(13) << "kind" << std::setw(22) << "size (m) w x d x h"
            << "description\n";
  for (const auto& n : lib.names()) {
    auto o = lib.get(n);
    auto s = o->rest_size();
    articulated += o->articulated();
    std::ostringstream size;
    size << std::fixed << std::setprecision(3) << s.x << " x " << s.y << " x " << s.z;
    std::cout << std::setw(18) << n << std::setw(13) << objects::to_string(o->category()) << std::setw(22) << size.str()
              << o->description() << (lib.user_file(n).empty() ? "" : " [" + lib.user_file(n) + "]") << "\n";
  }
  std::cout << lib.names().size() << " objects, " << articulated << " articulated\n";
  return 0;
}

render::Scene object_scene(const objects::Object& o, double angle_arg) {
  float angle = 0.0f;
  if (o.articulated()) {
    auto r = o.articulation_range();
    angle = std::isnan(angle_arg) ? 0.5f * (r[0] + r[1]) : static_cast<float>(angle_arg);
    if (angle < r[0] - 1e-6f || angle > r[1] + 1e-6f)
      throw Error("--angle " + std::to_string(angle) + " is outside " + o.name() + "'s articulation range [" +
                  std::to_string(r[0]) + ", " + std::to_string(r[1]) + "]");
  }
  auto meshes = o.posed_meshes(angle, o.rest_rotation(), {0.0f, 0.0f, o.rest_height()});
  render::Scene scene;
  for (size_t i = 0; i < meshes.size(); ++i)
    scene.meshes.push_back(
        {meshes[i], o.parts()[i].name == "top" ? render::colors::object_top : render::colors::object});
  return scene;
}

int run_show(const ObjectsArgs& a) {
  if (a.png.empty()) throw Error("objects show: give --png FILE");
  const auto lib = library(a);
  std::vector<std::string> names = a.name == "all" ? lib.names() : std::vector<std::string>{a.name};
  std::vector<render::Panel> panels;
  for (const auto& n : names) {
    auto o = lib.get(n);  // throws, listing the known names, for an unknown one
    auto s = o->rest_size();
    std::ostringstream label;
    label << n << " " << std::lround(100 * std::max({s.x, s.y, s.z})) << "cm";
    panels.push_back({object_scene(*o, a.angle), label.str()});
  }
  render::PanelGridOptions opt;
  opt.framing = render::Framing::per_panel;
  opt.tile.columns = std::min<int>(a.columns, static_cast<int>(panels.size()));
  opt.tile.title = names.size() > 1 ? "hoigpt object library" : "";
  opt.render.width = 240;
  opt.render.height = 240;
  render::write_png(a.png, render::render_panels(panels, opt));
  std::cout << "wrote " << a.png << " (" << names.size() << " object" << (names.size() > 1 ? "s" : "") << ")\n";
  return 0;
}

struct ImportArgs {
  objects::ImportOptions options;
  std::string units = "m";
  std::vector<float> pivot{0, 0, 0};
  std::vector<float> range{0, 1.5707964f};
  std::string out;  // "" = default_user_objects_dir()
  bool force = false;
};

int run_import(ImportArgs a) {
  check(!a.options.mesh.empty() || !a.options.bottom.empty(),
        "objects import: give --mesh FILE (rigid), or --bottom FILE and --top FILE (articulated)");
  const std::map<std::string, float> units{{"m", 1.f}, {"cm", 0.01f}, {"mm", 0.001f}};
  check(units.count(a.units), "objects import: --units '" + a.units + "': give m, cm or mm");
  a.options.scale *= units.at(a.units);
  a.options.pivot = {a.pivot[0], a.pivot[1], a.pivot[2]};
  a.options.range = {a.range[0], a.range[1]};
  const std::string dir = a.out.empty() ? objects::default_user_objects_dir() : a.out;
  const std::string path = (std::filesystem::path(dir) / (a.options.name + ".safetensors")).string();
  check(a.force || !std::filesystem::exists(path),
        "objects import: '" + path + "' exists; give --force to replace it or another --name");
  const auto r = objects::import_object(a.options);
  for (const auto& w : r.warnings) std::cerr << "hoigpt: warning: " << w << "\n";
  objects::save_user_object(path, *r.object, r.metadata);
  objects::LibraryOptions check_options;  // the folder must still load: no name clashes in it
  check_options.user_dirs = {dir};
  objects::ObjectLibrary(check_options).get(a.options.name);
  const auto& o = *r.object;
  const auto s = o.rest_size();
  std::cout << std::fixed << std::setprecision(3) << "imported " << o.name() << " (" << objects::to_string(o.category())
            << ", " << s.x << " x " << s.y << " x " << s.z << " m)";
  for (const auto& p : r.parts)
    std::cout << "; " << p.name << ": " << p.faces << " triangles, "
              << (p.boundary_edges ? std::to_string(p.boundary_edges) + " boundary edges" : "watertight");
  std::cout << "\nwrote " << path << "\n";
  if (a.out.empty()) std::cout << "`hoigpt objects list` now shows it\n";
  else std::cout << "see it with `hoigpt objects list --objects-dir " << dir << "`\n";
  return 0;
}

Register reg([](CLI::App& app, GlobalOptions& g) {
  auto* objs = app.add_subcommand("objects", "the object library: rigid and articulated objects");
  objs->require_subcommand(1);
  auto a = std::make_shared<ObjectsArgs>();
  auto* list = objs->add_subcommand("list", "names, kinds and sizes of the library's objects");
  list->add_flag("--json", a->json, "print JSON (parts, sizes, articulation range, points)");
  const std::string dirs_help = "a folder of imported objects (repeatable); " +
                                std::string("<assets>/user-objects is read too when it exists");
  list->add_option("--objects-dir", a->objects_dirs, dirs_help)->allow_extra_args(false);
  list->callback([a, &g] { g.action = [a] { return run_list(*a); }; });

  auto* show = objs->add_subcommand("show", "render one object, or the whole gallery with NAME = all");
  show->add_option("name", a->name, "object name, or all")->capture_default_str();
  show->add_option("--png", a->png, "picture to write")->required();
  show->add_option("--angle", a->angle, "articulation angle in radians (default: mid-range)");
  show->add_option("--columns", a->columns, "gallery columns")->capture_default_str();
  show->add_option("--objects-dir", a->objects_dirs, dirs_help)->allow_extra_args(false);
  show->callback([a, &g] { g.action = [a] { return run_show(*a); }; });

  auto im = std::make_shared<ImportArgs>();
  auto& opt = im->options;
  auto* imp = objs->add_subcommand("import", "make a library object from mesh files (.obj, .ply): rigid from "
                                             "--mesh, articulated from --bottom and --top");
  imp->add_option("--name", opt.name, "object name (letters, digits, _ and -; not a built-in name)")->required();
  auto* mesh = imp->add_option("--mesh", opt.mesh, "a rigid object's mesh file");
  auto* bottom = imp->add_option("--bottom", opt.bottom, "an articulated object's base part (mesh file)");
  auto* top = imp->add_option("--top", opt.top, "an articulated object's moving part (mesh file)");
  mesh->excludes(bottom)->excludes(top);
  bottom->needs(top);
  top->needs(bottom);
  imp->add_option("--units", im->units, "the files' length unit: m, cm or mm (ARCTIC's templates: mm)")
      ->capture_default_str();
  imp->add_option("--scale", opt.scale, "a further factor on the files' coordinates")->capture_default_str();
  imp->add_option("--up", opt.up, "the files' up axis: x, y, z, -x, -y or -z")->capture_default_str();
  imp->add_option("--axis", opt.axis, "hinge direction in the files' axes (x, y, z, -x, -y, -z); the top turns "
                                     "clockwise about it")
      ->capture_default_str();
  imp->add_option("--pivot", im->pivot, "a point on the hinge, in the files' units")
      ->expected(3)
      ->delimiter(',')
      ->default_str("0,0,0");
  imp->add_option("--range", im->range, "the top's articulation range, radians MIN,MAX")
      ->expected(2)
      ->delimiter(',')
      ->default_str("0,1.5708");
  imp->add_option("--description", opt.description, "one line describing it (default: imported from FILE)");
  imp->add_option("--display", opt.display, "how captions name it, e.g. \"water bottle\" (default: the name)");
  imp->add_option("--out", im->out, "folder to write NAME.safetensors to (a dataset's objects/ works too)")
      ->default_str("<assets>/user-objects");
  imp->add_flag("--force", im->force, "replace an existing NAME.safetensors");
  imp->callback([im, &g] { g.action = [im] { return run_import(*im); }; });
});

}  // namespace
}  // namespace hoi::cli
