// `hoigpt objects …`: the object library (list) and pictures of its objects (show).
#include <CLI/CLI.hpp>
#include <nlohmann/json.hpp>

#include <cmath>
#include <iomanip>
#include <iostream>

#include "apps/cli.h"
#include "hoi/core/error.h"
#include "hoi/objects/library.h"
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
};

int run_list(const ObjectsArgs& a) {
  objects::ObjectLibrary lib;
  nlohmann::json all = nlohmann::json::array();
  for (const auto& n : lib.names()) all.push_back(objects::describe(*lib.get(n)));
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
              << o->description() << "\n";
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
  objects::ObjectLibrary lib;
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

Register reg([](CLI::App& app, GlobalOptions& g) {
  auto* objs = app.add_subcommand("objects", "the object library: rigid and articulated objects");
  objs->require_subcommand(1);
  auto a = std::make_shared<ObjectsArgs>();
  auto* list = objs->add_subcommand("list", "names, kinds and sizes of the library's objects");
  list->add_flag("--json", a->json, "print JSON (parts, sizes, articulation range, points)");
  list->callback([a, &g] { g.action = [a] { return run_list(*a); }; });

  auto* show = objs->add_subcommand("show", "render one object, or the whole gallery with NAME = all");
  show->add_option("name", a->name, "object name, or all")->capture_default_str();
  show->add_option("--png", a->png, "picture to write")->required();
  show->add_option("--angle", a->angle, "articulation angle in radians (default: mid-range)");
  show->add_option("--columns", a->columns, "gallery columns")->capture_default_str();
  show->callback([a, &g] { g.action = [a] { return run_show(*a); }; });
});

}  // namespace
}  // namespace hoi::cli
