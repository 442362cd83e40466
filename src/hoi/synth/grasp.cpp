// GraspLibrary: which grasp kinds an object gets, where the candidates start, which survivors are
// kept (low energy, distinct), and the seeded on-disk cache.
#include "hoi/synth/grasp.h"

#include <ATen/Parallel.h>

#include <algorithm>
#include <array>
#include <atomic>
#include <cmath>
#include <filesystem>
#include <mutex>
#include <random>
#include <sstream>

#include "hoi/core/assets.h"
#include "hoi/core/error.h"
#include "hoi/core/parallel.h"
#include "hoi/hand/poses.h"
#include "hoi/io/safetensors.h"
#include "hoi/synth/grasp_optimize.h"

namespace hoi::synth {
namespace {

namespace F = torch::indexing;
constexpr const char* kFormat = "hoigpt-grasps-2";
constexpr float kPi = 3.14159265358979f;
constexpr float kDistinctTranslation = 0.02f;  // metres between kept grasps' wrists, or
constexpr float kDistinctRotation = 0.5f;      // radians between their orientations
constexpr float kWrapClosure = 0.6f;
constexpr float kTwoHandLift =
    0.4f;  // two_hand palms start facing ~22 deg downward           // a wrapping grasp's closure residual at most
constexpr int kScalars = 6;  // clearance, penetration, contact fraction, vertices, regions, closure

struct Fnv {
  uint64_t h = 1469598103934665603ull;
  void bytes(const void* data, size_t n) {
    auto p = static_cast<const unsigned char*>(data);
    for (size_t i = 0; i < n; ++i) h = (h ^ p[i]) * 1099511628211ull;
  }
  void str(const std::string& s) { bytes(s.data(), s.size() + 1); }
  template <class T>
  void value(T v) {
    bytes(&v, sizeof v);
  }
  void tensor(const torch::Tensor& t) {
    auto c = t.to(torch::kFloat32).cpu().contiguous();
    bytes(c.data_ptr(), c.numel() * sizeof(float));
  }
};

// Where one-hand and two-hand candidates may start: surface points of `part` (-1: any) whose
// normal does not face the support plane at rest and in front of which a hand fits: the point
// 5 cm out along the normal is at least 2.5 cm from the object (not inside a cup, a handle's
// eye or a gap) and above the table.
std::vector<int64_t> start_points(const objects::Object& object, int part) {
  const auto& R = object.rest_rotation();
  auto n = object.normals().contiguous();
  auto parts = object.point_parts().contiguous();
  auto out_pts = (object.points() + 0.05f * n).unsqueeze(0);
  auto free = object.sdf_canonical(out_pts, torch::zeros({1}))[0].contiguous();
  auto op = out_pts[0].contiguous();
  auto np = n.accessor<float, 2>();
  auto pp = parts.accessor<int64_t, 1>();
  auto fp = free.accessor<float, 1>();
  auto oa = op.accessor<float, 2>();
  std::vector<int64_t> out, loose;
  for (int64_t i = 0; i < n.size(0); ++i) {
    float up = R.m[2][0] * np[i][0] + R.m[2][1] * np[i][1] + R.m[2][2] * np[i][2];
    if (up <= -0.3f || (part >= 0 && pp[i] != part)) continue;
    loose.push_back(i);
    float z = R.m[2][0] * oa[i][0] + R.m[2][1] * oa[i][1] + R.m[2][2] * oa[i][2] + object.rest_height();
    if (fp[i] >= 0.025f && z > 0.02f) out.push_back(i);
  }
  check(!loose.empty(), "grasps of '" + object.name() + "': no surface point of part " + std::to_string(part) +
                            " faces away from the table");
  return out.size() >= 16 ? out : loose;
}

struct Sampler {
  std::mt19937_64 rng;
  float uniform() { return std::uniform_real_distribution<float>(0.f, 1.f)(rng); }
  int64_t pick(const std::vector<int64_t>& v) { return v[std::uniform_int_distribution<size_t>(0, v.size() - 1)(rng)]; }
};

const torch::Tensor& region_mask(GraspKind style) {  // [6]: thumb..pinky, palm
  static const auto power = torch::ones({detail::kNumRegions});
  static const auto precision = torch::tensor({1.f, 1.f, 1.f, 0.f, 0.f, 0.f});
  return style == GraspKind::precision ? precision : power;
}

// Fills candidate b of `h`: palm facing surface point `index`, fingers from the style's preset.
// `lift` > 0 tilts the palm's facing direction toward the table's up direction (two_hand: the
// hands come in slightly from above, which keeps them off the table beside thin objects).
void start_candidate(detail::HandProblem& h, int64_t b, const objects::Object& object, int64_t index, GraspKind style,
                     Sampler& s, float lift = 0) {
  bool precision = style == GraspKind::precision;
  float distance = (precision ? 0.04f : 0.03f) + 0.01f * s.uniform();
  auto normal = object.normals()[index];
  if (lift > 0) {
    const auto& R = object.rest_rotation();
    auto up = torch::tensor({R.m[2][0], R.m[2][1], R.m[2][2]});  // canonical direction of world z
    normal = normal + lift * up;
    normal = normal / normal.norm();
  }
  auto place = detail::place_palm(*h.model, object.points()[index], normal, distance, 2 * kPi * s.uniform());
  h.rotation[b] = place.rotation;
  h.translation[b] = place.translation;
  h.fingers[b] = hand::pose_angles(precision ? "precision" : "power") * (precision ? 0.6 : 0.3);
  h.region_mask[b] = region_mask(style);
}

detail::HandProblem problem(const hand::HandModel& model, int part, bool whole, int64_t B) {
  detail::HandProblem h;
  h.model = &model;
  h.part = part;
  h.whole_object = whole;
  h.rotation = torch::zeros({B, 3, 3});
  h.translation = torch::zeros({B, 3});
  h.fingers = torch::zeros({B, hand::kNumJoints, 3});
  h.region_mask = torch::zeros({B, detail::kNumRegions});
  return h;
}

float rotation_angle(const torch::Tensor& a, const torch::Tensor& b) {  // [3, 3] each
  float c = ((a.t().mm(b).trace().item<float>() - 1) * 0.5f);
  return std::acos(std::clamp(c, -1.f, 1.f));
}

bool distinct_from(const Grasp& g, const std::vector<Grasp>& kept) {
  for (const auto& k : kept) {
    bool differs = false;
    for (size_t i = 0; i < g.hands.size(); ++i) {
      const auto& a = g.hands[i];
      const auto& b = k.hands[i];
      if ((a.translation - b.translation).norm().item<float>() > kDistinctTranslation ||
          rotation_angle(a.rotation, b.rotation) > kDistinctRotation)
        differs = true;
    }
    if (!differs) return false;
  }
  return true;
}

int popcount(int bits) {
  int n = 0;
  for (; bits; bits &= bits - 1) ++n;
  return n;
}

// Whether a surviving grasp is what its kind should look like: power, several finger pads with
// the thumb and contacts that push against each other (not a flat hand on a face or a hand
// resting on a rim); precision, thumb against index or middle; two_hand, both palms and at least
// two finger pads per hand (the optimiser already demands opposite palms); lid, any survivor.
bool wraps(const Grasp& g) {
  switch (g.kind) {
    case GraspKind::power: {
      int r = g.hands[0].contact_regions;
      return (r & 1) && popcount(r & 0x1e) >= 2 && g.closure <= kWrapClosure;
    }
    case GraspKind::precision: {
      int r = g.hands[0].contact_regions;
      return (r & 1) && (r & 6) && g.closure <= kWrapClosure;
    }
    case GraspKind::two_hand:
      for (const auto& h : g.hands)
        if (!(h.contact_regions & 0x20) || popcount(h.contact_regions & 0x1f) < 2) return false;
      return true;
    case GraspKind::lid: return true;
  }
  return false;
}

// The survivors of one kind (and side) over the batches.
struct Pool {
  std::vector<Grasp> wrapping, other;
  void add(Grasp g) { (wraps(g) ? wrapping : other).push_back(std::move(g)); }
  // Distinct wrapping grasps by energy, up to n (enough to stop optimising new batches?).
  size_t count_wrapping(int n) const { return select(wrapping, n, {}).size(); }
  // The kept grasps: up to n distinct wrapping ones by energy, then, while fewer than `fill`,
  // distinct non-wrapping ones.
  std::vector<Grasp> keep(int n, int fill) const {
    auto kept = select(wrapping, n, {});
    if (static_cast<int>(kept.size()) < fill) kept = select(other, fill, std::move(kept));
    return kept;
  }
  static std::vector<Grasp> select(std::vector<Grasp> candidates, int n, std::vector<Grasp> kept) {
    std::stable_sort(candidates.begin(), candidates.end(),
                     [](const Grasp& a, const Grasp& b) { return a.energy < b.energy; });
    for (auto& g : candidates) {
      if (static_cast<int>(kept.size()) >= n) break;
      if (distinct_from(g, kept)) kept.push_back(std::move(g));
    }
    return kept;
  }
};

// Rest-frame (world, z up) direction of canonical vector v.
std::array<float, 3> to_world(const geometry::Mat3f& R, const float* v) {
  return {R.m[0][0] * v[0] + R.m[0][1] * v[1] + R.m[0][2] * v[2],
          R.m[1][0] * v[0] + R.m[1][1] * v[1] + R.m[1][2] * v[2],
          R.m[2][0] * v[0] + R.m[2][1] * v[1] + R.m[2][2] * v[2]};
}

// Start pairs for two_hand: the right hand on a side facing the person's right (+x at rest, the
// person standing at -y), the left hand on one whose normal opposes it; any opposing pair when
// the object has no such sides.
std::pair<int64_t, int64_t> opposing_pair(const objects::Object& object, const std::vector<int64_t>& any, Sampler& s) {
  auto n = object.normals().contiguous();
  auto np = n.accessor<float, 2>();
  const auto& R = object.rest_rotation();
  std::vector<int64_t> right, left;
  for (int64_t i : any) {
    auto w = to_world(R, &np[i][0]);
    if (std::abs(w[2]) > 0.7f) continue;
    if (w[0] > 0.5f) right.push_back(i);
    if (w[0] < -0.5f) left.push_back(i);
  }
  const auto& from = right.empty() ? any : right;
  const auto& to = left.empty() ? any : left;
  for (int attempt = 0; attempt < 8; ++attempt) {
    int64_t p = s.pick(from);
    std::vector<int64_t> opposite;
    for (int64_t q : to) {
      float d = np[p][0] * np[q][0] + np[p][1] * np[q][1] + np[p][2] * np[q][2];
      if (d < -0.7f) opposite.push_back(q);
    }
    if (!opposite.empty()) return {p, s.pick(opposite)};
  }
  return {s.pick(from), s.pick(to)};
}

// Where the top-part hand of a lid grasp starts: top-part points facing away from the table and
// far from the hinge (the canonical z axis), where a lid is lifted.
std::vector<int64_t> lid_points(const objects::Object& object) {
  auto top = start_points(object, 1);
  auto p = object.points().contiguous();
  auto pp = p.accessor<float, 2>();
  float rmax = 0;
  for (int64_t i : top) rmax = std::max(rmax, std::hypot(pp[i][0], pp[i][1]));
  std::vector<int64_t> out;
  for (int64_t i : top)
    if (std::hypot(pp[i][0], pp[i][1]) >= 0.6f * rmax) out.push_back(i);
  return out.empty() ? top : out;
}

void append_valid(Pool& to, std::vector<std::optional<Grasp>>& from, int64_t begin, int64_t end, GraspKind kind) {
  for (int64_t b = begin; b < end; ++b)
    if (from[b]) {
      from[b]->kind = kind;
      to.add(std::move(*from[b]));
    }
}

}  // namespace

const char* to_string(GraspKind kind) {
  switch (kind) {
    case GraspKind::power: return "power";
    case GraspKind::precision: return "precision";
    case GraspKind::two_hand: return "two_hand";
    case GraspKind::lid: return "lid";
  }
  return "?";
}

const std::vector<GraspKind>& grasp_kinds() {
  static const std::vector<GraspKind> kinds = {GraspKind::power, GraspKind::precision, GraspKind::two_hand,
                                               GraspKind::lid};
  return kinds;
}

bool grasp_kind_applies(const objects::Object& object, GraspKind kind, const GraspOptions& options) {
  switch (kind) {
    case GraspKind::power:
    case GraspKind::precision: return true;
    case GraspKind::two_hand: {
      auto s = object.rest_size();
      std::array<float, 3> e = {s.x, s.y, s.z};
      std::sort(e.begin(), e.end());
      return e[1] >= options.two_hand_min_size_m || (object.articulated() && e[2] > options.two_hand_min_length_m);
    }
    case GraspKind::lid: return object.articulated();
  }
  return false;
}

std::shared_ptr<const GraspLibrary> GraspLibrary::build(const objects::Object& object, const hand::HandModel& left,
                                                        const hand::HandModel& right, const GraspOptions& options) {
  check(left.side() == hand::Side::kLeft && right.side() == hand::Side::kRight,
        "GraspLibrary::build: pass the left hand model first, then the right one");
  check(options.candidates > 0 && options.steps >= 0 && options.grasps_per_kind > 0 && options.max_batches > 0 &&
            options.min_grasps_per_kind >= 0,
        "GraspOptions: candidates, grasps_per_kind and max_batches must be positive, steps and "
        "min_grasps_per_kind non-negative");
  auto lib = std::make_shared<GraspLibrary>();
  lib->object_ = object.name();
  lib->digest_ = digest(object, left, right, options);
  Fnv seed;
  seed.value(options.seed);
  seed.str(object.name());
  Sampler s{std::mt19937_64(seed.h)};
  const int64_t C = options.candidates;
  const int keep = options.grasps_per_kind;
  const int fill_one = std::min(keep, options.min_grasps_per_kind);
  const int fill_two = std::min(keep, std::max(1, options.min_grasps_per_kind / 2));
  auto any = start_points(object, -1);

  // One-hand kinds, per hand: batches of power and precision candidates, a kind dropping out
  // once it has enough distinct wrapping grasps.
  for (const hand::HandModel* model : {&left, &right}) {
    Pool power, precision;
    for (int batch = 0; batch < options.max_batches; ++batch) {
      std::vector<GraspKind> styles;
      if (batch == 0 || static_cast<int>(power.count_wrapping(fill_one)) < fill_one) styles.push_back(GraspKind::power);
      if (batch == 0 || static_cast<int>(precision.count_wrapping(fill_one)) < fill_one)
        styles.push_back(GraspKind::precision);
      if (styles.empty()) break;
      const int64_t n = C * static_cast<int64_t>(styles.size());
      auto h = problem(*model, 0, true, n);
      for (int64_t b = 0; b < n; ++b) start_candidate(h, b, object, s.pick(any), styles[b / C], s);
      auto found = detail::optimize_grasps(object, GraspKind::power, {h}, options);
      for (size_t k = 0; k < styles.size(); ++k)
        append_valid(styles[k] == GraspKind::power ? power : precision, found, k * C, (k + 1) * C, styles[k]);
    }
    for (auto& g : power.keep(keep, fill_one)) lib->grasps_[int(GraspKind::power)].push_back(std::move(g));
    for (auto& g : precision.keep(keep, fill_one)) lib->grasps_[int(GraspKind::precision)].push_back(std::move(g));
  }

  if (grasp_kind_applies(object, GraspKind::two_hand, options)) {
    Pool pool;
    for (int batch = 0; batch < options.max_batches; ++batch) {
      if (batch > 0 && static_cast<int>(pool.count_wrapping(fill_two)) >= fill_two) break;
      auto l = problem(left, 0, true, C), r = problem(right, 0, true, C);
      for (int64_t b = 0; b < C; ++b) {
        auto [pi, qi] = opposing_pair(object, any, s);
        start_candidate(r, b, object, pi, GraspKind::power, s, kTwoHandLift);
        start_candidate(l, b, object, qi, GraspKind::power, s, kTwoHandLift);
      }
      auto found = detail::optimize_grasps(object, GraspKind::two_hand, {l, r}, options);
      append_valid(pool, found, 0, C, GraspKind::two_hand);
    }
    lib->grasps_[int(GraspKind::two_hand)] = pool.keep(keep, fill_two);
  }

  if (grasp_kind_applies(object, GraspKind::lid, options)) {
    auto bottom = start_points(object, 0), top = lid_points(object);
    Pool pool;
    for (int batch = 0; batch < options.max_batches; ++batch) {
      if (batch > 0 && static_cast<int>(pool.count_wrapping(fill_two)) >= fill_two) break;
      auto l = problem(left, 0, false, C), r = problem(right, 1, false, C);
      for (int64_t b = 0; b < C; ++b) {
        // The bottom hand grips its part, the top hand pinches the lid's edge.
        start_candidate(l, b, object, s.pick(bottom), GraspKind::power, s);
        start_candidate(r, b, object, s.pick(top), GraspKind::precision, s);
      }
      auto found = detail::optimize_grasps(object, GraspKind::lid, {l, r}, options);
      append_valid(pool, found, 0, C, GraspKind::lid);
    }
    lib->grasps_[int(GraspKind::lid)] = pool.keep(keep, fill_two);
  }
  return lib;
}

const std::vector<Grasp>& GraspLibrary::grasps(GraspKind kind) const { return grasps_[static_cast<int>(kind)]; }

std::vector<const Grasp*> GraspLibrary::grasps(GraspKind kind, hand::Side side) const {
  std::vector<const Grasp*> out;
  for (const auto& g : grasps(kind))
    if (g.hands.size() == 1 && g.hands[0].side == side) out.push_back(&g);
  return out;
}

size_t GraspLibrary::size() const {
  size_t n = 0;
  for (const auto& v : grasps_) n += v.size();
  return n;
}

std::string GraspLibrary::digest(const objects::Object& object, const hand::HandModel& left,
                                 const hand::HandModel& right, const GraspOptions& options) {
  Fnv f;
  f.str(kFormat);
  f.str(object.name());
  f.tensor(object.points());
  f.value(options.seed);
  f.value(options.grasps_per_kind);
  f.value(options.candidates);
  f.value(options.steps);
  f.value(options.max_penetration_m);
  f.value(options.contact_threshold_m);
  f.value(options.min_contact_regions);
  f.value(options.two_hand_min_size_m);
  f.value(options.two_hand_min_length_m);
  f.value(options.min_grasps_per_kind);
  f.value(options.max_batches);
  for (const hand::HandModel* m : {&left, &right}) {
    f.str(m->kind());
    f.str(hand::side_name(m->side()));
    f.tensor(m->template_vertices());
  }
  std::ostringstream s;
  s << std::hex << f.h;
  return s.str();
}

std::string GraspLibrary::cache_path(const std::string& object, const GraspOptions& options) {
  std::string dir = options.cache_dir.empty() ? assets_dir() + "/cache" : options.cache_dir;
  return dir + "/" + object + "_grasps_v2.safetensors";
}

void GraspLibrary::save(const std::string& path) const {
  std::map<std::string, torch::Tensor> t;
  std::map<std::string, std::string> meta = {{"format", kFormat}, {"object", object_}, {"digest", digest_}};
  for (GraspKind kind : grasp_kinds()) {
    const auto& list = grasps(kind);
    std::string k = to_string(kind);
    meta["count." + k] = std::to_string(list.size());
    if (list.empty()) continue;
    std::vector<torch::Tensor> angles, rot, trans, open, approach, scalars, ints, energy;
    for (const auto& g : list) {
      for (const auto& h : g.hands) {
        angles.push_back(h.angles);
        rot.push_back(h.rotation);
        trans.push_back(h.translation);
        open.push_back(h.open_angles);
        approach.push_back(h.approach);
        scalars.push_back(torch::tensor({h.clearance_m, h.max_penetration_m, h.contact_fraction,
                                         float(h.contact_vertices), float(h.contact_regions), g.closure}));
        ints.push_back(torch::tensor({int64_t(h.side == hand::Side::kRight), int64_t(h.part)}));
      }
      energy.push_back(torch::tensor(g.energy));
    }
    int64_t G = list.size(), H = list[0].hands.size();
    auto put = [&](const std::string& name, std::vector<torch::Tensor>& v) {
      auto s = torch::stack(v);
      std::vector<int64_t> shape = {G, H};
      for (int64_t i = 1; i < s.dim(); ++i) shape.push_back(s.size(i));
      t[k + "." + name] = s.reshape(shape).contiguous();
    };
    put("angles", angles);
    put("rotation", rot);
    put("translation", trans);
    put("open_angles", open);
    put("approach", approach);
    put("scalars", scalars);
    put("side_part", ints);
    t[k + ".energy"] = torch::stack(energy);
  }
  io::save_safetensors(path, t, meta);
}

std::shared_ptr<const GraspLibrary> GraspLibrary::load(const std::string& path, const objects::Object& object,
                                                       const hand::HandModel& left, const hand::HandModel& right,
                                                       const GraspOptions& options) {
  auto file = io::load_safetensors(path);
  auto meta = [&](const std::string& key) {
    auto it = file.metadata.find(key);
    check(it != file.metadata.end(), path + ": metadata '" + key + "' is missing; delete the file to rebuild it");
    return it->second;
  };
  check(meta("format") == kFormat,
        path + ": format '" + meta("format") + "', expected '" + kFormat + "'; delete the file to rebuild it");
  if (meta("object") != object.name() || meta("digest") != digest(object, left, right, options)) return nullptr;
  auto lib = std::make_shared<GraspLibrary>();
  lib->object_ = object.name();
  lib->digest_ = meta("digest");
  for (GraspKind kind : grasp_kinds()) {
    std::string k = to_string(kind);
    int64_t G = std::stoll(meta("count." + k));
    if (G == 0) continue;
    int64_t H = (kind == GraspKind::two_hand || kind == GraspKind::lid) ? 2 : 1;
    auto get = [&](const std::string& name, std::vector<int64_t> tail, torch::ScalarType type) {
      const auto& x = file.at(k + "." + name, path);
      std::vector<int64_t> shape = {G, H};
      shape.insert(shape.end(), tail.begin(), tail.end());
      check(x.sizes().vec() == shape && x.scalar_type() == type,
            path + ": tensor '" + k + "." + name + "' has shape " + std::to_string(x.dim()) + "-d " +
                std::string(c10::toString(x.scalar_type())) + ", not the expected one; delete the file to rebuild it");
      if (x.is_floating_point())
        check(torch::isfinite(x).all().item<bool>(),
              path + ": tensor '" + k + "." + name + "' is not finite; delete the file");
      return x;
    };
    auto angles = get("angles", {16, 3}, torch::kFloat32);
    auto rot = get("rotation", {3, 3}, torch::kFloat32);
    auto trans = get("translation", {3}, torch::kFloat32);
    auto open = get("open_angles", {16, 3}, torch::kFloat32);
    auto approach = get("approach", {3}, torch::kFloat32);
    auto scalars = get("scalars", {kScalars}, torch::kFloat32);
    auto ints = get("side_part", {2}, torch::kInt64);
    const auto& energy = file.at(k + ".energy", path);
    check(energy.sizes().vec() == std::vector<int64_t>{G} && energy.scalar_type() == torch::kFloat32,
          path + ": tensor '" + k + ".energy' must be F32 [" + std::to_string(G) + "]; delete the file to rebuild it");
    for (int64_t g = 0; g < G; ++g) {
      Grasp grasp{kind, {}, energy[g].item<float>()};
      for (int64_t h = 0; h < H; ++h) {
        HandGrasp hg;
        hg.side = ints[g][h][0].item<int64_t>() ? hand::Side::kRight : hand::Side::kLeft;
        hg.part = static_cast<int>(ints[g][h][1].item<int64_t>());
        hg.angles = angles[g][h].clone();
        hg.rotation = rot[g][h].clone();
        hg.translation = trans[g][h].clone();
        hg.open_angles = open[g][h].clone();
        hg.approach = approach[g][h].clone();
        hg.clearance_m = scalars[g][h][0].item<float>();
        hg.max_penetration_m = scalars[g][h][1].item<float>();
        hg.contact_fraction = scalars[g][h][2].item<float>();
        hg.contact_vertices = static_cast<int>(scalars[g][h][3].item<float>());
        hg.contact_regions = static_cast<int>(scalars[g][h][4].item<float>());
        grasp.closure = scalars[g][h][5].item<float>();
        grasp.hands.push_back(std::move(hg));
      }
      lib->grasps_[int(kind)].push_back(std::move(grasp));
    }
  }
  return lib;
}

std::shared_ptr<const GraspLibrary> GraspLibrary::get(const objects::Object& object, const hand::HandModel& left,
                                                      const hand::HandModel& right, const GraspOptions& options) {
  static std::mutex mutex;
  static std::map<std::string, std::shared_ptr<const GraspLibrary>> memo;
  std::string path = cache_path(object.name(), options);
  std::string key = digest(object, left, right, options) + "|" + (options.use_cache ? path : "");
  {
    std::lock_guard<std::mutex> lock(mutex);
    auto it = memo.find(key);
    if (it != memo.end()) return it->second;
  }
  std::shared_ptr<const GraspLibrary> lib;
  if (options.use_cache && std::filesystem::exists(path)) {
    try {
      lib = load(path, object, left, right, options);
    } catch (const Error&) {
      lib = nullptr;  // corrupt or truncated: rebuilt and rewritten below
    }
  }
  if (!lib) {
    lib = build(object, left, right, options);
    if (options.use_cache) {
      try {
        std::filesystem::create_directories(std::filesystem::path(path).parent_path());
        lib->save(path);
      } catch (const std::exception&) {
        // An unwritable cache folder only costs a rebuild next time.
      }
    }
  }
  std::lock_guard<std::mutex> lock(mutex);
  return memo.emplace(key, lib).first->second;
}

std::vector<std::shared_ptr<const GraspLibrary>> GraspLibrary::get_all(
    const std::vector<std::shared_ptr<const objects::Object>>& objects, const hand::HandModel& left,
    const hand::HandModel& right, const GraspOptions& options) {
  std::vector<std::shared_ptr<const GraspLibrary>> out(objects.size());
  // One object per worker at a time, the last (articulated, largest) first so the costly ones do
  // not finish alone; each worker runs LibTorch single-threaded.
  const size_t n = objects.size();
  parallel_for_each(n, default_workers(options.workers), [&](size_t k) {
    const size_t i = n - 1 - k;
    out[i] = get(*objects[i], left, right, options);
  });
  return out;
}

}  // namespace hoi::synth
