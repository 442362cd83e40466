// Object definitions, with sizes a person would recognise: GRAB-like rigid objects stand z-up,
// centred on their bounding box; ARCTIC-like articulated ones have their hinge on the z axis
// with ARCTIC's extents (docs/objects.md describes each layout).
#include "hoi/objects/catalog.h"

#include <algorithm>
#include <cmath>
#include <utility>

#include "hoi/core/assets.h"
#include "hoi/core/error.h"
#include "hoi/objects/mesh_json.h"

namespace hoi::objects {
namespace {

using geometry::Mat3f;
using geometry::TriMesh;
using geometry::Vec3f;
using Outline = std::vector<std::array<float, 2>>;
using Solids = std::vector<Solid>;

constexpr float kPi = 3.14159265358979323846f;

Mat3f rot(const Vec3f& axis, float degrees) { return geometry::rotation_about(axis, degrees * kPi / 180); }
// Articulated objects that lie flat (laptop, box, notebook, ...) have their thickness along
// canonical y and their front (the edge a lid lifts from) at canonical -x. At rest canonical y
// becomes world z and the front faces world -y, towards a person (and the default camera):
// canonical (x, y, z) -> world (z, x, y).
const Mat3f kLidUp = rot({0, 0, 1}, 90) * rot({1, 0, 0}, 90);

ObjectDefinition rigid(std::string name, std::string description, Solids solids) {
  std::vector<Vec3f> vertices;
  for (const auto& s : solids) {
    const TriMesh m = solid_mesh(s);
    vertices.insert(vertices.end(), m.vertices.begin(), m.vertices.end());
  }
  const Vec3f centre = geometry::bounds(vertices).center();
  for (auto& s : solids) s = s.moved(-centre);
  ObjectDefinition d;
  d.name = std::move(name);
  d.description = std::move(description);
  d.parts.push_back(make_part("bottom", std::move(solids)));
  return d;
}

ObjectDefinition articulated(std::string name, std::string description, Solids bottom, Solids top,
                             std::array<float, 2> range, const Mat3f& rest_rotation) {
  ObjectDefinition d;
  d.name = std::move(name);
  d.category = Category::articulated;
  d.description = std::move(description);
  d.parts.push_back(make_part("bottom", std::move(bottom)));
  d.parts.push_back(make_part("top", std::move(top)));
  d.articulation_range = range;
  d.rest_rotation = rest_rotation;
  return d;
}

// Points (r cos a, zc + r sin a) for a from `from` to `to` degrees, both included.
Outline arc(float zc, float r, float from, float to, int steps) {
  Outline out;
  for (int i = 0; i <= steps; ++i) {
    const float a = (from + (to - from) * static_cast<float>(i) / static_cast<float>(steps)) * kPi / 180;
    out.push_back({r * std::cos(a), zc + r * std::sin(a)});
  }
  return out;
}

Outline join(std::initializer_list<Outline> pieces) {
  Outline out;
  for (const auto& p : pieces) out.insert(out.end(), p.begin(), p.end());
  return out;
}

// A smooth tube through `points`, tapering linearly between the given radii.
Solids tube_chain(const std::vector<Vec3f>& points, const std::vector<float>& radii) {
  Solids out;
  for (size_t i = 0; i + 1 < points.size(); ++i)
    out.push_back(Solid::tube(points[i], points[i + 1], radii[i], radii[i + 1]));
  return out;
}

Solids append(Solids a, const Solids& b) {
  a.insert(a.end(), b.begin(), b.end());
  return a;
}

// A box given by its min and max corners.
Solid box_between(const Vec3f& lo, const Vec3f& hi) { return Solid::box(hi - lo).moved((lo + hi) * 0.5f); }

// The shapes below are point tables, laid out by hand.
// clang-format off

// ---- rigid objects (GRAB-like), z up ---------------------------------------------------------

ObjectDefinition mug() {
  const float R = 0.041f, H = 0.096f, wall = 0.005f, floor = 0.008f;
  Solids s{Solid::lathe({{0, 0}, {R - 0.004f, 0}, {R, 0.004f}, {R, H}, {R - wall, H}, {R - wall, floor}, {0, floor}})};
  std::vector<Vec3f> handle;  // a D-shaped arc from the upper to the lower body
  for (int i = 0; i <= 10; ++i) {
    const float a = kPi / 2 - kPi * static_cast<float>(i) / 10;
    handle.push_back({R + 0.032f * std::cos(a), 0, 0.05f + 0.029f * std::sin(a)});
  }
  s = append(s, tube_chain(handle, std::vector<float>(handle.size(), 0.0045f)));
  return rigid("mug", "a coffee mug with a D-shaped handle", s);
}

ObjectDefinition cup() {
  return rigid("cup", "a tapered drinking cup without a handle",
               {Solid::lathe({{0, 0}, {0.027f, 0}, {0.040f, 0.095f}, {0.037f, 0.095f}, {0.0245f, 0.004f}, {0, 0.004f}})});
}

ObjectDefinition bowl() {
  const float c = 0.0812f, outer = 0.080f, inner = 0.076f;  // shell of a sphere centred at z = c
  Outline o = join({{{0, 0}, {0.027f, 0}}, arc(c, outer, -70, -10, 12), arc(c, inner, -10, -85, 15), {{0, c - inner}}});
  return rigid("bowl", "a round bowl: a thin spherical shell on a low foot", {Solid::lathe(o)});
}

ObjectDefinition wineglass() {
  Outline o = join({{{0, 0}, {0.036f, 0}, {0.037f, 0.0015f}, {0.036f, 0.003f}, {0.012f, 0.006f},
                     {0.0045f, 0.014f}, {0.0042f, 0.08f}, {0.006f, 0.088f}},
                    arc(0.135f, 0.042f, -75, 0, 5),
                    {{0.0405f, 0.16f}, {0.037f, 0.188f}, {0.035f, 0.188f}, {0.0385f, 0.16f}},
                    arc(0.135f, 0.040f, 0, -75, 5),
                    {{0, 0.094f}}});
  // The bowl's outer and inner arcs share the centre z = 0.135 and lie 2 mm apart.
  return rigid("wineglass", "a stemmed wine glass with a thin bowl", {Solid::lathe(o)});
}

ObjectDefinition waterbottle() {
  return rigid("waterbottle", "a 0.7 litre water bottle with a screw cap",
               {Solid::lathe({{0, 0}, {0.032f, 0}, {0.036f, 0.004f}, {0.036f, 0.165f}, {0.033f, 0.178f},
                              {0.024f, 0.19f}, {0.0145f, 0.197f}, {0.0145f, 0.203f}, {0.0165f, 0.203f},
                              {0.0165f, 0.226f}, {0.015f, 0.229f}, {0, 0.229f}})});
}

ObjectDefinition apple() {
  Outline o;
  const int steps = 36;
  for (int i = 0; i <= steps; ++i) {
    const float deg = -90 + 180.f * static_cast<float>(i) / steps, a = deg * kPi / 180;
    const float r = 0.040f * (1 + 0.06f * std::sin(a));  // wider towards the top
    const float top = (90 - deg) / 18, bottom = (deg + 90) / 18;
    const float z = r * std::sin(a) - 0.009f * std::exp(-top * top) + 0.006f * std::exp(-bottom * bottom);
    o.push_back({i == 0 || i == steps ? 0.f : r * std::cos(a), z});
  }
  const float dimple = o.back()[1];
  return rigid("apple", "an apple with dimples at the stem and the base",
               {Solid::lathe(o), Solid::tube({0, 0, dimple - 0.002f}, {0.003f, 0, dimple + 0.014f}, 0.0018f, 0.0013f)});
}

ObjectDefinition banana() {
  std::vector<Vec3f> spine;
  std::vector<float> radii;
  const int n = 9;
  for (int i = 0; i < n; ++i) {
    const float t = static_cast<float>(i) / (n - 1), a = (50 + 80 * t) * kPi / 180;
    spine.push_back({0.13f * std::cos(a), 0.13f * std::sin(a), 0});
    radii.push_back(0.0045f + 0.0125f * std::pow(std::max(0.f, std::sin(kPi * t)), 0.6f));
  }
  const Vec3f tangent = geometry::normalized(spine[0] - spine[1]);
  Solids s = tube_chain(spine, radii);
  s.push_back(Solid::tube(spine[0], spine[0] + tangent * 0.02f, 0.0045f, 0.004f));  // the stalk
  return rigid("banana", "a curved, tapering banana with its stalk", s);
}

ObjectDefinition cube() { return rigid("cube", "a 6 cm cube", {Solid::box({0.06f, 0.06f, 0.06f})}); }

ObjectDefinition sphere() { return rigid("sphere", "a 7 cm ball", {Solid::sphere(0.035f)}); }

ObjectDefinition cylinder() {
  return rigid("cylinder", "a solid cylinder, 6 cm across and 11 cm tall", {Solid::cylinder(0.03f, 0.11f)});
}

ObjectDefinition torus() {
  return rigid("torus", "a ring torus lying flat, 12 cm across", {Solid::torus(0.045f, 0.015f)});
}

ObjectDefinition hammer() {
  Solids s{Solid::tube({-0.15f, 0, 0}, {0.13f, 0, 0}, 0.014f, 0.011f),
           box_between({0.121f, -0.035f, -0.013f}, {0.149f, 0.045f, 0.013f}),
           Solid::cylinder(0.0145f, 0.02f).placed(rot({1, 0, 0}, 90), {0.135f, 0.055f, 0}),
           Solid::slab({{0.121f, -0.035f}, {0.130f, -0.075f}, {0.140f, -0.075f}, {0.149f, -0.035f}}, 0.02f)};
  return rigid("hammer", "a claw hammer lying on its side", s);
}

ObjectDefinition knife() {
  Solids s{Solid::tube({-0.11f, 0, 0}, {-0.006f, 0, 0}, 0.0095f, 0.0085f),
           Solid::slab({{-0.008f, -0.016f}, {0.09f, -0.014f}, {0.13f, -0.002f}, {0.145f, 0.007f}, {-0.008f, 0.008f}},
                       0.002f),
           box_between({-0.012f, -0.011f, -0.005f}, {-0.004f, 0.011f, 0.005f})};
  return rigid("knife", "a kitchen knife lying flat: round handle, thin pointed blade", s);
}

ObjectDefinition flashlight() {
  Solids s{Solid::lathe({{0, 0}, {0.0125f, 0}, {0.0135f, 0.002f}, {0.0135f, 0.125f}, {0.0195f, 0.15f},
                         {0.0205f, 0.152f}, {0.0205f, 0.188f}, {0.0175f, 0.188f}, {0.0175f, 0.185f}, {0, 0.185f}}),
           box_between({0.011f, -0.005f, 0.09f}, {0.0165f, 0.005f, 0.105f})};
  return rigid("flashlight", "a torch standing on its tail, wide head up, with a switch", s);
}

ObjectDefinition toothbrush() {
  Solids s = tube_chain({{-0.095f, 0, 0}, {0.03f, 0, 0}, {0.066f, 0, 0.001f}}, {0.0065f, 0.0055f, 0.0035f});
  s.push_back(box_between({0.064f, -0.006f, -0.0015f}, {0.092f, 0.006f, 0.0035f}));  // head
  s.push_back(box_between({0.066f, -0.005f, 0.0035f}, {0.090f, 0.005f, 0.0145f}));   // bristles
  return rigid("toothbrush", "a toothbrush lying on its back, bristles up", s);
}

ObjectDefinition fryingpan() {
  Solids s{Solid::lathe({{0, 0}, {0.083f, 0}, {0.087f, 0.003f}, {0.101f, 0.040f}, {0.0973f, 0.040f},
                         {0.0835f, 0.0055f}, {0, 0.0055f}})};
  s = append(s, tube_chain({{0.1005f, 0, 0.031f}, {0.125f, 0, 0.036f}, {0.25f, 0, 0.058f}}, {0.0055f, 0.008f, 0.0105f}));
  return rigid("fryingpan", "a 20 cm frying pan with a long handle", s);
}

ObjectDefinition lightbulb() {
  Outline o{{0, 0}, {0.006f, 0}, {0.0085f, 0.003f}};
  for (int i = 0; i < 7; ++i) {  // the screw thread's ridges
    const float z = 0.004f + 0.0035f * static_cast<float>(i);
    o.push_back({0.0125f, z});
    o.push_back({0.0135f, z + 0.00175f});
  }
  o.push_back({0.0135f, 0.028f});
  o = join({o, arc(0.075f, 0.03f, -50, 85, 27), {{0, 0.105f}}});
  return rigid("lightbulb", "a pear-shaped light bulb on its screw base", {Solid::lathe(o)});
}

ObjectDefinition scanned(const std::string& name, const std::string& description, const std::string& file,
                         const Mat3f& to_z_up, float longest) {
  TriMesh m = geometry::transformed(load_json_mesh(asset_path("objects/" + file)), to_z_up, {});
  const auto box = geometry::bounds(m.vertices);
  const Vec3f ext = box.size();
  const float scale = longest / std::max({ext.x, ext.y, ext.z});
  for (auto& v : m.vertices) v = (v - box.center()) * scale;
  double volume = 0;  // positive when the faces wind outwards
  for (const auto& f : m.faces)
    volume += geometry::dot(m.vertices[f[0]], geometry::cross(m.vertices[f[1]], m.vertices[f[2]]));
  if (volume < 0)
    for (auto& f : m.faces) std::swap(f[1], f[2]);
  ObjectDefinition d;
  d.name = name;
  d.description = description;
  d.parts.push_back({"bottom", std::move(m), {}});
  return d;
}

// Both npm meshes are y-up.
ObjectDefinition stanfordbunny() {
  return scanned("stanfordbunny", "the Stanford bunny, scanned", "bunny.json", rot({1, 0, 0}, 90), 0.15f);
}

ObjectDefinition teapot() {
  return scanned("teapot", "the Utah teapot (open surface patches), spout to handle", "teapot.json",
                 rot({1, 0, 0}, 90), 0.21f);
}

// ---- articulated objects (ARCTIC-like): hinge = z axis, top part at -x, opening towards +y ----

ObjectDefinition box() {
  const float W = 0.26f, H = 0.25f, D = 0.34f, t = 0.006f, lid = 0.008f;
  Solids base{box_between({-W, -H, -D / 2}, {0, -H + t, D / 2}),
              box_between({-t, -H, -D / 2}, {0, -lid, D / 2}),
              box_between({-W, -H, -D / 2}, {-W + t, -lid, D / 2}),
              box_between({-W + t, -H, D / 2 - t}, {-t, -lid, D / 2}),
              box_between({-W + t, -H, -D / 2}, {-t, -lid, -D / 2 + t})};
  return articulated("box", "a cardboard box with a hinged lid", base,
                     {box_between({-W, -lid, -D / 2}, {0, 0, D / 2})}, {0, 1.8f}, kLidUp);
}

ObjectDefinition laptop() {
  const float W = 0.20f, D = 0.33f;
  Solids base{box_between({-W, -0.022f, -D / 2}, {0, -0.002f, D / 2}),
              box_between({-0.145f, -0.002f, -0.14f}, {-0.035f, 0, 0.14f})};  // keyboard
  return articulated("laptop", "a laptop: keyboard base and a screen lid", base,
                     {box_between({-W, 0, -D / 2}, {0, 0.010f, D / 2})}, {0, 2.0f}, kLidUp);
}

ObjectDefinition notebook() {
  const float W = 0.16f, D = 0.24f;
  Solids bottom{box_between({-W, -0.020f, -D / 2}, {0, -0.017f, D / 2}),
                box_between({-W + 0.004f, -0.017f, -D / 2 + 0.004f}, {-0.002f, 0, D / 2 - 0.004f})};
  for (int i = 0; i < 10; ++i)  // spiral binding: rings about the hinge, so any angle keeps them whole
    bottom.push_back(Solid::torus(0.009f, 0.0012f).moved({0, 0, -0.099f + 0.022f * static_cast<float>(i)}));
  Solids top{box_between({-W + 0.004f, 0, -D / 2 + 0.004f}, {-0.002f, 0.017f, D / 2 - 0.004f}),
             box_between({-W, 0.017f, -D / 2}, {0, 0.020f, D / 2})};
  return articulated("notebook", "a spiral-bound notebook: back and front cover with pages", bottom, top,
                     {0, 3.0f}, kLidUp);
}

ObjectDefinition scissors() {
  // Blades in the xy-plane: the bottom one below z = 0, the top one above; the pivot is the origin.
  auto half = [](float side) {  // side = -1: bottom (handle ring at -y, below z = 0), +1: top
    Outline blade{{-0.008f, -0.006f}, {0.07f, -0.004f}, {0.102f, 0}, {0.07f, 0.005f}, {-0.008f, 0.007f}};
    if (side > 0) {
      for (auto& p : blade) p[1] = -p[1];
      std::reverse(blade.begin(), blade.end());
    }
    const float z = 0.0035f * side;
    return Solids{Solid::slab(blade, 0.002f).moved({0, 0, 0.001f * side}),
                  Solid::torus(0.013f, 0.0035f).moved({-0.055f, 0.02f * side, z}),  // finger ring
                  Solid::tube({-0.006f, 0.003f * side, z}, {-0.0428f, 0.0156f * side, z}, 0.0035f, 0.0035f)};
  };
  Solids bottom = half(-1);
  bottom.push_back(Solid::cylinder(0.0035f, 0.008f));  // pivot screw
  return articulated("scissors", "a pair of scissors lying flat, closed", bottom, half(1), {0, 0.8f}, Mat3f{});
}

ObjectDefinition microwave() {
  const float W = 0.24f, back = -0.268f, front = -0.016f, zt = 0.07f;
  Solids body{box_between({-W, back, zt - 0.008f}, {0, front, zt}),
              box_between({-W, back, -zt}, {0, front, -zt + 0.008f}),
              box_between({-W, back, -zt}, {0, -0.25f, zt}),
              box_between({-0.008f, back, -zt}, {0, front, zt}),
              box_between({-W, back, -zt}, {-0.17f, front, zt}),  // control panel
              Solid::cylinder(0.012f, 0.006f).placed(rot({1, 0, 0}, 90), {-0.205f, front + 0.003f, 0.03f}),
              Solid::cylinder(0.012f, 0.006f).placed(rot({1, 0, 0}, 90), {-0.205f, front + 0.003f, -0.01f})};
  Solids door{box_between({-0.17f, front, -zt}, {0, 0, zt}),
              box_between({-0.165f, 0, -0.045f}, {-0.153f, 0.012f, 0.045f})};  // handle
  return articulated("microwave", "a small microwave oven with a side-hinged door", body, door, {0, 1.9f},
                     rot({0, 0, 1}, 180));  // the door (canonical +y) faces world -y
}

ObjectDefinition ketchup() {
  // A squeeze bottle along canonical x (up), its flip cap's hinge on the rim at the origin.
  const float cap = 0.021f;
  const Mat3f along_x = rot({0, 1, 0}, 90);  // lathe axis z -> canonical x
  const Vec3f axis{0, cap, 0};
  Solids bottle{Solid::lathe({{0, -0.198f}, {0.03f, -0.198f}, {0.034f, -0.195f}, {0.037f, -0.17f}, {0.038f, -0.1f},
                              {0.036f, -0.06f}, {0.029f, -0.04f}, {0.02f, -0.03f}, {0.016f, -0.027f},
                              {cap, -0.027f}, {cap, 0}, {0, 0}})
                    .placed(along_x, axis)};
  Solids lid{Solid::lathe({{0, 0}, {cap, 0}, {cap, 0.010f}, {0.018f, 0.013f}, {0.006f, 0.013f}, {0.006f, 0.016f},
                           {0, 0.016f}})
                 .placed(along_x, axis)};
  return articulated("ketchup", "a ketchup squeeze bottle with a flip-top cap", bottle, lid, {0, 2.5f},
                     rot({0, 1, 0}, -90));
}

ObjectDefinition waffleiron() {
  const Mat3f axis_y = rot({1, 0, 0}, 90);  // cylinder axis z -> canonical y
  Solids bottom{Solid::cylinder(0.085f, 0.028f).placed(axis_y, {-0.095f, -0.016f, 0}),
                Solid::cylinder(0.078f, 0.002f).placed(axis_y, {-0.095f, -0.001f, 0}),
                box_between({-0.014f, -0.03f, -0.025f}, {0, 0, 0.025f}),
                box_between({-0.2f, -0.02f, -0.02f}, {-0.17f, -0.008f, 0.02f})};
  Solids top{Solid::cylinder(0.078f, 0.002f).placed(axis_y, {-0.095f, 0.001f, 0}),
             Solid::cylinder(0.085f, 0.026f).placed(axis_y, {-0.095f, 0.015f, 0}),
             box_between({-0.014f, 0.002f, -0.025f}, {0, 0.028f, 0.025f}),
             box_between({-0.2f, 0.008f, -0.02f}, {-0.17f, 0.02f, 0.02f})};
  return articulated("waffleiron", "a round waffle iron with front handles", bottom, top, {0, 1.7f}, kLidUp);
}

ObjectDefinition phone() {
  const float L = 0.105f, w = 0.0275f;
  Solids bottom{box_between({-L, -0.015f, -w}, {0, -0.001f, w})};
  for (int row = 0; row < 4; ++row)  // keypad
    for (int col = 0; col < 3; ++col) {
      const float x = -0.085f + 0.014f * static_cast<float>(row), z = -0.016f + 0.016f * static_cast<float>(col);
      bottom.push_back(box_between({x - 0.005f, -0.001f, z - 0.006f}, {x + 0.005f, 0, z + 0.006f}));
    }
  Solids top{box_between({-L, 0, -w}, {0, 0.012f, w}),
             box_between({-0.07f, 0.012f, -0.012f}, {-0.045f, 0.013f, 0.012f})};  // outer display
  return articulated("phone", "a flip phone: keypad half and screen half", bottom, top, {0, 2.8f}, kLidUp);
}

struct Entry {
  const char* name;
  ObjectDefinition (*make)();
};

const std::vector<Entry>& entries() {
  static const std::vector<Entry> e{
      {"mug", mug},           {"cup", cup},
      {"bowl", bowl},         {"wineglass", wineglass},
      {"waterbottle", waterbottle}, {"apple", apple},
      {"banana", banana},     {"cube", cube},
      {"sphere", sphere},     {"cylinder", cylinder},
      {"torus", torus},       {"hammer", hammer},
      {"knife", knife},       {"flashlight", flashlight},
      {"toothbrush", toothbrush}, {"fryingpan", fryingpan},
      {"lightbulb", lightbulb}, {"stanfordbunny", stanfordbunny},
      {"teapot", teapot},     {"box", box},
      {"laptop", laptop},     {"notebook", notebook},
      {"scissors", scissors}, {"microwave", microwave},
      {"ketchup", ketchup},   {"waffleiron", waffleiron},
      {"phone", phone},
  };
  return e;
}
// clang-format on

}  // namespace

const std::vector<std::string>& catalog_names() {
  static const std::vector<std::string> names = [] {
    std::vector<std::string> n;
    for (const auto& e : entries()) n.emplace_back(e.name);
    return n;
  }();
  return names;
}

std::string unknown_object_message(const std::string& name) {
  std::string known;
  for (const auto& n : catalog_names()) known += (known.empty() ? "" : ", ") + n;
  return "unknown object '" + name + "'; known objects: " + known;
}

ObjectDefinition make_definition(const std::string& name) {
  for (const auto& e : entries())
    if (name == e.name) return e.make();
  throw Error(unknown_object_message(name));
}

}  // namespace hoi::objects
