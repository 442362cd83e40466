// GraspLibrary: which grasp kinds an object gets, where the candidates start, which survivors are
// kept (low energy, distinct), and the seeded on-disk cache.
#include "hoi/synth/grasp.h"

#include <ATen/Parallel.h>

#include <atomic>
#include <cmath>
#include <filesystem>
#include <mutex>
#include <random>
#include <sstream>

#include "hoi/core/assets.h"
#include "hoi/core/error.h"
#include "hoi/hand/poses.h"
#include "hoi/io/safetensors.h"
#include "hoi/synth/grasp_optimize.h"

namespace hoi::synth {
namespace {

namespace F = torch::indexing;
constexpr const char* kFormat = "hoigpt-grasps-1";
constexpr float kPi = 3.14159265358979f;
constexpr float kDistinctTranslation = 0.02f;  // metres between kept grasps' wrists, or
constexpr float kDistinctRotation = 0.5f;      // radians between their orientations

struct Fnv {
  uint64_t h = 1469598103934665603ull;
  void bytes(const void* data, size_t n) {
    auto p = static_cast<const unsigned char*>(data);
    for (size_t i = 0; i < n; ++i) h = (h ^ p[i]) * 1099511628211ull;
  }
  void str(const std::string& s) { bytes(s.data(), s.size() + 1); }
  template <class T> void value(T v) { bytes(&v, sizeof v); }
  void tensor(const torch::Tensor& t) {
    auto c = t.to(torch::kFloat32).cpu().contiguous();
    bytes(c.data_ptr(), c.numel() * sizeof(float));
  }
};

// Where one-hand and two-hand candidates may start: surface points of `part` (-1: any) whose
// normal does not face the support plane at rest.
std::vector<int64_t> start_points(const objects::Object& object, int part) {
  const auto& R = object.rest_rotation();
  auto n = object.normals().contiguous();
  auto parts = object.point_parts().contiguous();
  auto np = n.accessor<float, 2>();
  auto pp = parts.accessor<int64_t, 1>();
  std::vector<int64_t> out;
  for (int64_t i = 0; i < n.size(0); ++i) {
    float up = R.m[2][0] * np[i][0] + R.m[2][1] * np[i][1] + R.m[2][2] * np[i][2];
    if (up > -0.3f && (part < 0 || pp[i] == part)) out.push_back(i);
  }
  check(!out.empty(), "grasps of '" + object.name() + "': no surface point of part " +
                          std::to_string(part) + " faces away from the table");
  return out;
}

struct Sampler {
  std::mt19937_64 rng;
  float uniform() { return std::uniform_real_distribution<float>(0.f, 1.f)(rng); }
  int64_t pick(const std::vector<int64_t>& v) {
    return v[std::uniform_int_distribution<size_t>(0, v.size() - 1)(rng)];
  }
};

const torch::Tensor& region_mask(GraspKind style) {  // [6]: thumb..pinky, palm
  static const auto power = torch::ones({detail::kNumRegions});
  static const auto precision = torch::tensor({1.f, 1.f, 1.f, 0.f, 0.f, 0.f});
  return style == GraspKind::precision ? precision : power;
}

// Fills candidate b of `h`: palm facing surface point `index`, fingers from the style's preset.
void start_candidate(detail::HandProblem& h, int64_t b, const objects::Object& object,
                     int64_t index, GraspKind style, Sampler& s) {
  bool precision = style == GraspKind::precision;
  float distance = (precision ? 0.04f : 0.03f) + 0.01f * s.uniform();
  auto place = detail::place_palm(*h.model, object.points()[index], object.normals()[index],
                                  distance, 2 * kPi * s.uniform());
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

// The lowest-energy grasps, each distinct from those kept before it in some hand's wrist position
// or orientation.
std::vector<Grasp> select_distinct(std::vector<Grasp> candidates, int n) {
  std::stable_sort(candidates.begin(), candidates.end(),
                   [](const Grasp& a, const Grasp& b) { return a.energy < b.energy; });
  std::vector<Grasp> kept;
  for (auto& g : candidates) {
    if (static_cast<int>(kept.size()) >= n) break;
    bool distinct = true;
    for (const auto& k : kept) {
      bool differs = false;
      for (size_t i = 0; i < g.hands.size(); ++i) {
        const auto& a = g.hands[i];
        const auto& b = k.hands[i];
        if ((a.translation - b.translation).norm().item<float>() > kDistinctTranslation ||
            rotation_angle(a.rotation, b.rotation) > kDistinctRotation)
          differs = true;
      }
      if (!differs) { distinct = false; break; }
    }
    if (distinct) kept.push_back(std::move(g));
  }
  return kept;
}

void append_valid(std::vector<Grasp>& to, std::vector<std::optional<Grasp>>& from, int64_t begin,
                  int64_t end) {
  for (int64_t b = begin; b < end; ++b)
    if (from[b]) to.push_back(std::move(*from[b]));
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
  static const std::vector<GraspKind> kinds = {GraspKind::power, GraspKind::precision,
                                               GraspKind::two_hand, GraspKind::lid};
  return kinds;
}

bool grasp_kind_applies(const objects::Object& object, GraspKind kind,
                        const GraspOptions& options) {
  switch (kind) {
    case GraspKind::power:
    case GraspKind::precision: return true;
    case GraspKind::two_hand: {
      auto s = object.rest_size();
      std::array<float, 3> e = {s.x, s.y, s.z};
      std::sort(e.begin(), e.end());
      return e[1] >= options.two_hand_min_size_m;
    }
    case GraspKind::lid: return object.articulated();
  }
  return false;
}

std::shared_ptr<const GraspLibrary> GraspLibrary::build(const objects::Object& object,
                                                        const hand::HandModel& left,
                                                        const hand::HandModel& right,
                                                        const GraspOptions& options) {
  check(left.side() == hand::Side::kLeft && right.side() == hand::Side::kRight,
        "GraspLibrary::build: pass the left hand model first, then the right one");
  check(options.candidates > 0 && options.steps >= 0 && options.grasps_per_kind > 0,
        "GraspOptions: candidates and grasps_per_kind must be positive, steps non-negative");
  auto lib = std::make_shared<GraspLibrary>();
  lib->object_ = object.name();
  lib->digest_ = digest(object, left, right, options);
  Fnv seed;
  seed.value(options.seed);
  seed.str(object.name());
  Sampler s{std::mt19937_64(seed.h)};
  const int64_t C = options.candidates;
  const int keep = options.grasps_per_kind;
  auto any = start_points(object, -1);

  for (const hand::HandModel* model : {&left, &right}) {
    auto h = problem(*model, 0, true, 2 * C);
    for (int64_t b = 0; b < 2 * C; ++b)
      start_candidate(h, b, object, s.pick(any), b < C ? GraspKind::power : GraspKind::precision,
                      s);
    auto found = detail::optimize_grasps(object, GraspKind::power, {h}, options);
    std::vector<Grasp> power, precision;
    append_valid(power, found, 0, C);
    append_valid(precision, found, C, 2 * C);
    for (auto& g : precision) g.kind = GraspKind::precision;
    for (auto& g : select_distinct(std::move(power), keep))
      lib->grasps_[int(GraspKind::power)].push_back(std::move(g));
    for (auto& g : select_distinct(std::move(precision), keep))
      lib->grasps_[int(GraspKind::precision)].push_back(std::move(g));
  }

  if (grasp_kind_applies(object, GraspKind::two_hand, options)) {
    auto l = problem(left, 0, true, C), r = problem(right, 0, true, C);
    auto n = object.normals();
    for (int64_t b = 0; b < C; ++b) {
      int64_t pi = s.pick(any);
      auto opposite = (n.index_select(0, torch::tensor(any)).mv(n[pi]) < -0.5).nonzero().flatten();
      int64_t qi = any[opposite.numel() > 0
                           ? opposite[int64_t(s.uniform() * opposite.numel()) % opposite.numel()]
                                 .item<int64_t>()
                           : 0];
      start_candidate(r, b, object, pi, GraspKind::power, s);
      start_candidate(l, b, object, qi, GraspKind::power, s);
    }
    auto found = detail::optimize_grasps(object, GraspKind::two_hand, {l, r}, options);
    std::vector<Grasp> valid;
    append_valid(valid, found, 0, C);
    lib->grasps_[int(GraspKind::two_hand)] = select_distinct(std::move(valid), keep);
  }

  if (grasp_kind_applies(object, GraspKind::lid, options)) {
    auto bottom = start_points(object, 0), top = start_points(object, 1);
    auto l = problem(left, 0, false, C), r = problem(right, 1, false, C);
    for (int64_t b = 0; b < C; ++b) {
      start_candidate(l, b, object, s.pick(bottom), GraspKind::power, s);
      start_candidate(r, b, object, s.pick(top), GraspKind::precision, s);
    }
    auto found = detail::optimize_grasps(object, GraspKind::lid, {l, r}, options);
    std::vector<Grasp> valid;
    append_valid(valid, found, 0, C);
    lib->grasps_[int(GraspKind::lid)] = select_distinct(std::move(valid), keep);
  }
  return lib;
}

const std::vector<Grasp>& GraspLibrary::grasps(GraspKind kind) const {
  return grasps_[static_cast<int>(kind)];
}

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
  return dir + "/" + object + "_grasps_v1.safetensors";
}

void GraspLibrary::save(const std::string& path) const {
  std::map<std::string, torch::Tensor> t;
  std::map<std::string, std::string> meta = {{"format", kFormat}, {"object", object_},
                                             {"digest", digest_}};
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
                                         float(h.contact_vertices)}));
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

std::shared_ptr<const GraspLibrary> GraspLibrary::load(const std::string& path,
                                                       const objects::Object& object,
                                                       const hand::HandModel& left,
                                                       const hand::HandModel& right,
                                                       const GraspOptions& options) {
  auto file = io::load_safetensors(path);
  auto meta = [&](const std::string& key) {
    auto it = file.metadata.find(key);
    check(it != file.metadata.end(), path + ": metadata '" + key +
                                         "' is missing; delete the file to rebuild it");
    return it->second;
  };
  check(meta("format") == kFormat, path + ": format '" + meta("format") + "', expected '" +
                                       kFormat + "'; delete the file to rebuild it");
  if (meta("object") != object.name() ||
      meta("digest") != digest(object, left, right, options))
    return nullptr;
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
            path + ": tensor '" + k + "." + name + "' has shape " + std::to_string(x.dim()) +
                "-d " + std::string(c10::toString(x.scalar_type())) +
                ", not the expected one; delete the file to rebuild it");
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
    auto scalars = get("scalars", {4}, torch::kFloat32);
    auto ints = get("side_part", {2}, torch::kInt64);
    const auto& energy = file.at(k + ".energy", path);
    check(energy.sizes().vec() == std::vector<int64_t>{G} && energy.scalar_type() == torch::kFloat32,
          path + ": tensor '" + k + ".energy' must be F32 [" + std::to_string(G) +
              "]; delete the file to rebuild it");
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
        grasp.hands.push_back(std::move(hg));
      }
      lib->grasps_[int(kind)].push_back(std::move(grasp));
    }
  }
  return lib;
}

std::shared_ptr<const GraspLibrary> GraspLibrary::get(const objects::Object& object,
                                                      const hand::HandModel& left,
                                                      const hand::HandModel& right,
                                                      const GraspOptions& options) {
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
    const std::vector<std::shared_ptr<const objects::Object>>& objects,
    const hand::HandModel& left, const hand::HandModel& right, const GraspOptions& options) {
  std::vector<std::shared_ptr<const GraspLibrary>> out(objects.size());
  std::atomic<size_t> next{0};
  int64_t workers = std::max<int64_t>(1, std::min<int64_t>(at::get_num_threads(), objects.size()));
  // One object per worker at a time (dynamic, as objects differ in cost); LibTorch runs each
  // worker's operations single-threaded inside the parallel region.
  at::parallel_for(0, workers, 1, [&](int64_t, int64_t) {
    for (size_t i = next++; i < objects.size(); i = next++)
      out[i] = get(*objects[i], left, right, options);
  });
  return out;
}

}  // namespace hoi::synth
