// The sequence builder: scripts played as minimum-jerk phases of reaching, closing the fingers,
// carrying the object and letting go (builder_reach.cpp, builder_play.cpp) on plain
// double-precision poses; here the object's shared data, and the frames turned into the HOI
// sequence with its measured contact and manifest line.
#include "hoi/synth/builder.h"

#include <torch/torch.h>

#include <map>
#include <tuple>

#include "hoi/core/error.h"
#include "hoi/hand/poses.h"
#include "hoi/synth/builder_run.h"
#include "hoi/synth/caption.h"

namespace hoi::synth {
namespace {

using namespace build;

Vec3d vec_of(const torch::Tensor& t) {
  auto c = t.to(torch::kFloat64).contiguous();
  const double* p = c.data_ptr<double>();
  return {p[0], p[1], p[2]};
}
Mat3d mat_of(const torch::Tensor& t) {
  auto c = t.to(torch::kFloat64).contiguous();
  const double* p = c.data_ptr<double>();
  Mat3d r;
  for (int i = 0; i < 9; ++i) r.m[i / 3][i % 3] = p[i];
  return r;
}
Angles angles_of(const torch::Tensor& t) {
  auto c = t.to(torch::kFloat64).contiguous();
  const double* p = c.data_ptr<double>();
  Angles a{};
  for (int i = 0; i < kNumAngles; ++i) a[i] = p[i];
  return a;
}

// Frames -> the 208-wide HOI sequence, and the world-frame components it was made of.
struct Components {
  torch::Tensor rot[2], trans[2];  // [T,16,3,3], [T,3] per side
  torch::Tensor angle, R, t;       // object [T], [T,3,3], [T,3]
};
data::HoiSequence to_sequence(const std::vector<Frame>& frames, const Data& d, double fps, Components& c) {
  const int64_t T = static_cast<int64_t>(frames.size());
  torch::Tensor rot[2], trans[2];
  for (int s = 0; s < 2; ++s) {
    auto angles = torch::empty({T, 16, 3}, torch::kFloat64);
    auto global = torch::empty({T, 3, 3}, torch::kFloat64);
    trans[s] = torch::empty({T, 3}, torch::kFloat64);
    double* pa = angles.data_ptr<double>();
    double* pg = global.data_ptr<double>();
    double* pt = trans[s].data_ptr<double>();
    for (int64_t t = 0; t < T; ++t) {
      const HandState& h = frames[t].hand[s];
      std::copy(h.angles.begin(), h.angles.end(), pa + t * kNumAngles);
      for (int i = 0; i < 9; ++i) pg[t * 9 + i] = h.pose.R.m[i / 3][i % 3];
      pt[3 * t] = h.pose.t.x, pt[3 * t + 1] = h.pose.t.y, pt[3 * t + 2] = h.pose.t.z;
    }
    auto r = d.models[s]->anatomy().to_rotations(angles);  // [T,16,3,3]
    r.select(1, 0).copy_(global);
    rot[s] = r.to(torch::kFloat32);
    trans[s] = trans[s].to(torch::kFloat32);
  }
  auto angle = torch::empty({T}, torch::kFloat64);
  auto R = torch::empty({T, 3, 3}, torch::kFloat64);
  auto t3 = torch::empty({T, 3}, torch::kFloat64);
  double* pang = angle.data_ptr<double>();
  for (int64_t t = 0; t < T; ++t) {
    const ObjState& o = frames[t].obj;
    pang[t] = o.angle;
    double* pr = R.data_ptr<double>() + t * 9;
    for (int i = 0; i < 9; ++i) pr[i] = o.pose.R.m[i / 3][i % 3];
    double* pt = t3.data_ptr<double>() + t * 3;
    pt[0] = o.pose.t.x, pt[1] = o.pose.t.y, pt[2] = o.pose.t.z;
  }
  for (int s = 0; s < 2; ++s) c.rot[s] = rot[s], c.trans[s] = trans[s];
  c.angle = angle.to(torch::kFloat32);
  c.R = R.to(torch::kFloat32);
  c.t = t3.to(torch::kFloat32);
  return data::HoiSequence::from_components(rot[0], trans[0], rot[1], trans[1], c.angle, c.R, c.t, d.object->name(),
                                            fps);
}

// Penetration, distance and contact of both hands in every frame. A hand holding the object keeps
// its pose in the frame of the part it holds, so its measures depend only on the grasp and the
// articulation: they are measured once per (grasp, angle) there, and every free frame is skinned
// and measured in the world.
measure::FrameMeasures measure(const std::vector<Frame>& frames, const Components& c, const Data& d,
                               const measure::ContactOptions& options) {
  torch::NoGradGuard no_grad;
  const int64_t T = static_cast<int64_t>(frames.size());
  measure::FrameMeasures m;
  for (int s = 0; s < 2; ++s) {
    auto pen = torch::zeros({T}), dist = torch::zeros({T});
    auto contact = torch::zeros({T}, torch::kBool);
    std::vector<int64_t> free_frames;
    std::map<std::tuple<int, int, float>, std::vector<int64_t>> held;
    for (int64_t t = 0; t < T; ++t) {
      const Frame& f = frames[t];
      if (f.held[s])
        held[{f.grasp[s][0], f.grasp[s][1], static_cast<float>(f.obj.angle)}].push_back(t);
      else
        free_frames.push_back(t);
    }
    if (!free_frames.empty()) {
      auto idx = torch::tensor(free_frames, torch::kInt64);
      auto rot = c.rot[s].index_select(0, idx), trans = c.trans[s].index_select(0, idx);
      std::vector<torch::Tensor> verts;
      constexpr int64_t kChunk = 256;
      for (int64_t a = 0; a < idx.size(0); a += kChunk) {
        const int64_t n = std::min(kChunk, idx.size(0) - a);
        verts.push_back(d.models[s]->forward(rot.narrow(0, a, n), trans.narrow(0, a, n)).vertices);
      }
      auto r = measure::measure_vertices(torch::cat(verts, 0), c.angle.index_select(0, idx), c.R.index_select(0, idx),
                                         c.t.index_select(0, idx), *d.object, options);
      pen.index_copy_(0, idx, r.penetration_m);
      dist.index_copy_(0, idx, r.distance_m);
      contact.index_copy_(0, idx, r.contact);
    }
    for (const auto& [key, ts] : held) {
      const auto& g = d.entries[std::get<0>(key)].hands[std::get<1>(key)];
      const float angle = std::get<2>(key);
      auto v = g.vertices;  // part frame = canonical for the bottom part
      if (g.part == 1) v = torch::matmul(v, objects::articulation_rotation(torch::full({1}, angle))[0].t());
      auto r = measure::measure_vertices(v.unsqueeze(0), torch::full({1}, angle), torch::eye(3).unsqueeze(0),
                                         torch::zeros({1, 3}), *d.object, options);
      auto idx = torch::tensor(ts, torch::kInt64);
      pen.index_fill_(0, idx, r.penetration_m.item<float>());
      dist.index_fill_(0, idx, r.distance_m.item<float>());
      contact.index_fill_(0, idx, r.contact.item<bool>());
    }
    m.penetration_m[s] = pen;
    m.distance_m[s] = dist;
    m.contact[s] = contact;
  }
  return m;
}

// Every 8th vertex of the hand with finger angles [16,3] and no global rotation or translation:
// the hand's own frame, for the rigid path checks.
std::vector<Vec3d> hand_frame_samples(const hand::HandModel& model, const torch::Tensor& angles) {
  auto rot = hand_joint_rotations(model.anatomy(), angles.to(torch::kFloat32).unsqueeze(0), torch::eye(3).unsqueeze(0));
  auto verts = model.forward(rot).vertices[0];
  auto sub = verts.index({torch::indexing::Slice(0, torch::indexing::None, 8)}).to(torch::kFloat64).contiguous();
  const double* p = sub.data_ptr<double>();
  std::vector<Vec3d> out;
  for (int64_t i = 0; i < sub.size(0); ++i) out.push_back({p[3 * i], p[3 * i + 1], p[3 * i + 2]});
  return out;
}

}  // namespace

SequenceBuilder::SequenceBuilder(std::shared_ptr<const objects::Object> object,
                                 std::shared_ptr<const GraspLibrary> grasps, const hand::HandModel& left,
                                 const hand::HandModel& right)
    : d_(std::make_unique<Data>()) {
  check(object != nullptr && grasps != nullptr, "SequenceBuilder: needs an object and its grasp library");
  check(grasps->object_name() == object->name(),
        "SequenceBuilder: grasps of '" + grasps->object_name() + "' given for object '" + object->name() + "'");
  check(left.side() == Side::kLeft && right.side() == Side::kRight,
        "SequenceBuilder: pass the left hand model, then the right");
  torch::NoGradGuard no_grad;
  Data& d = *d_;
  d.object = object;
  d.models[0] = &left;
  d.models[1] = &right;
  d.rest_rotation = geometry::mat_cast<double>(object->rest_rotation());
  d.rest_height = object->rest_height();
  d.range = object->articulation_range();
  const auto& b = object->canonical_bounds();
  d.center = {b.center().x, b.center().y, b.center().z};
  auto pts = object->points().to(torch::kFloat64);
  auto c = torch::tensor({d.center.x, d.center.y, d.center.z}, torch::kFloat64);
  d.radius = (pts - c).norm(2, 1).max().item<double>();
  const auto size = object->rest_size();
  d.radius_xy = 0.5 * std::max(size.x, size.y);

  // Grasps in plain numbers, with a vertex sample for collision tests.
  for (GraspKind kind : grasp_kinds()) {
    for (const Grasp& g : grasps->grasps(kind)) {
      Data::Entry e;
      e.kind = kind;
      for (const HandGrasp& h : g.hands) {
        check(h.angles.defined() && h.rotation.defined() && h.translation.defined() && h.open_angles.defined() &&
                  h.approach.defined(),
              "SequenceBuilder: a " + std::string(to_string(kind)) + " grasp of '" + object->name() +
                  "' lacks a field (angles, rotation, translation, open_angles, approach); rebuild its cache");
        Data::GraspHand x;
        x.side = h.side;
        x.part = h.part;
        x.pose = {mat_of(h.rotation), vec_of(h.translation)};
        x.approach = unit(vec_of(h.approach));
        x.clearance = h.clearance_m;
        x.angles = angles_of(h.angles);
        x.open = angles_of(h.open_angles);
        const auto& model = *d.models[idx(h.side)];
        auto rot = hand_joint_rotations(model.anatomy(), h.angles.to(torch::kFloat32).unsqueeze(0),
                                        h.rotation.to(torch::kFloat32).unsqueeze(0));
        auto verts = model.forward(rot, h.translation.to(torch::kFloat32).view({1, 3})).vertices[0];  // [V,3]
        x.vertices = verts.contiguous();
        x.open_samples = hand_frame_samples(model, h.open_angles);
        auto sub = verts.index({torch::indexing::Slice(0, torch::indexing::None, 8)}).to(torch::kFloat64).contiguous();
        const double* p = sub.data_ptr<double>();
        for (int64_t i = 0; i < sub.size(0); ++i) x.samples.push_back({p[3 * i], p[3 * i + 1], p[3 * i + 2]});
        e.hands.push_back(std::move(x));
      }
      d.entries.push_back(std::move(e));
    }
  }
  check(!d.entries_of(GraspKind::power, 0).empty() && !d.entries_of(GraspKind::power, 1).empty(),
        "SequenceBuilder: the grasp library of '" + object->name() +
            "' has no power grasp for one of the hands; "
            "rebuild it (delete its cache file) or use other grasp options");

  d.traits = object_traits(object->name(), object->articulated(), std::max({size.x, size.y, size.z}));
  if (d.entries_of(GraspKind::two_hand).empty()) d.traits.two_handed = false;
  if (d.entries_of(GraspKind::lid).empty()) d.traits.articulated = false, d.traits.keyboard = false;
  if (d.traits.keyboard) {
    const auto b = geometry::bounds(object->parts()[0].mesh.vertices);
    d.keys_x[0] = b.lo.x, d.keys_x[1] = b.hi.x, d.keys_y = b.hi.y;
    d.keys_z[0] = b.lo.z, d.keys_z[1] = b.hi.z;
  }

  // Hands at rest: palm down on the table, fingers pointing away from the person (+y).
  d.home_rotation[idx(Side::kRight)] = geometry::from_columns(Vec3d{0, -1, 0}, Vec3d{0, 0, 1}, Vec3d{-1, 0, 0});
  d.home_rotation[idx(Side::kLeft)] = geometry::from_columns(Vec3d{0, 1, 0}, Vec3d{0, 0, 1}, Vec3d{1, 0, 0});
  auto relaxed = hand::pose_angles("power") * 0.3;
  d.relaxed = angles_of(relaxed);
  for (int s = 0; s < 2; ++s) {
    const auto& model = *d.models[s];
    auto R = torch::empty({1, 3, 3});
    for (int i = 0; i < 9; ++i) R.view({9})[i] = d.home_rotation[s].m[i / 3][i % 3];
    auto rot = hand_joint_rotations(model.anatomy(), relaxed.to(torch::kFloat32).unsqueeze(0), R);
    auto verts = model.forward(rot).vertices[0];
    d.home_height[s] = -verts.select(1, 2).min().item<double>() + 0.015;
    d.relaxed_samples[s] = hand_frame_samples(model, relaxed);
  }
}

SequenceBuilder::~SequenceBuilder() = default;

const ObjectTraits& SequenceBuilder::traits() const { return d_->traits; }

BuiltSequence SequenceBuilder::build(const PlannedSequence& plan, const BuildOptions& options) const {
  const Data& d = *d_;
  check(plan.object.name == d.object->name(),
        "sequence " + plan.id + " is of '" + plan.object.name + "', not of this builder's '" + d.object->name() + "'");
  check(options.min_frames >= 2 && options.max_frames >= options.min_frames && options.fps > 0,
        "build options: need 2 <= min_frames <= max_frames and fps > 0");
  check_script(d.traits, plan.script);
  torch::NoGradGuard no_grad;

  // Play the script at natural speed and keep the actions that fit in max_frames; only when not
  // even the first one fits, play it faster until it does.
  check(options.pause_min_s >= 0 && options.pause_max_s >= options.pause_min_s,
        "build options: need 0 <= pause_min_s <= pause_max_s");
  check(options.max_repeats >= 1, "build options: max_repeats must be >= 1");
  double scale = 1.0;
  std::unique_ptr<Run> run;
  size_t kept = 0;
  for (int attempt = 0; attempt < 6; ++attempt) {
    run = std::make_unique<Run>(d, plan, options, scale);
    run->play();
    const auto n = static_cast<int64_t>(run->frames().size());
    if (n <= options.max_frames) {
      kept = plan.script.steps.size();
      break;
    }
    kept = run->cut_to(options.max_frames);
    if (kept > 0) break;
    scale *= 0.97 * (options.max_frames - 1) / static_cast<double>(run->spans().front().second - 1);
  }
  check(static_cast<int64_t>(run->frames().size()) <= options.max_frames,
        "sequence " + plan.id + ": script '" + plan.script.key() + "' does not fit in " +
            std::to_string(options.max_frames) + " frames; raise --max-frames");
  run->pad_to(options.min_frames);

  BuiltSequence out;
  out.played.steps.assign(plan.script.steps.begin(), plan.script.steps.begin() + static_cast<std::ptrdiff_t>(kept));
  Components comps;
  out.sequence = to_sequence(run->frames(), d, options.fps, comps);
  out.measures = measure(run->frames(), comps, d, options.contact);
  const bool* contact[2] = {nullptr, nullptr};
  torch::Tensor cflags[2];
  for (int s = 0; s < 2; ++s) {
    cflags[s] = out.measures.contact[s].to(torch::kBool).contiguous();
    contact[s] = cflags[s].data_ptr<bool>();
  }

  // Manifest line: actions with the hands measured in contact during each.
  data::SequenceInfo& info = out.info;
  info.id = plan.id;
  info.split = plan.split;
  info.object = d.object->name();
  info.fps = options.fps;
  std::vector<CaptionStep> caption_steps;
  const auto& spans = run->spans();
  for (size_t i = 0; i < spans.size(); ++i) {
    const ScriptStep& step = out.played.steps[i];
    CaptionStep cs{step.action, {}};
    data::ActionSpan span;
    span.name = action_name(step.action);
    span.start = spans[i].first;
    span.end = spans[i].second;
    std::vector<Side> order = step.hands;
    for (Side s : {Side::kLeft, Side::kRight})
      if (std::find(order.begin(), order.end(), s) == order.end()) order.push_back(s);
    for (Side s : order) {
      bool touched = false;
      for (int64_t t = span.start; t < span.end && !touched; ++t) touched = contact[idx(s)][t];
      if (touched) {
        cs.hands.push_back(s);
        span.hands.push_back(side_str(s));
      }
    }
    caption_steps.push_back(cs);
    info.actions.push_back(span);
  }
  const int64_t T = out.sequence.n_frames();
  for (int64_t t = 0; t < T; ++t) {
    info.contact_left = info.contact_left || contact[0][t];
    info.contact_right = info.contact_right || contact[1][t];
  }
  // A step without contact (reaching, withdrawing) names the hand that moves when that hand
  // touches the object elsewhere in the clip, so captions never name a hand that never touches.
  for (size_t i = 0; i < caption_steps.size(); ++i) {
    auto& cs = caption_steps[i];
    if (!cs.hands.empty()) continue;
    for (Side s : out.played.steps[i].hands)
      if (s == Side::kLeft ? info.contact_left : info.contact_right) cs.hands.push_back(s);
  }
  std::mt19937_64 caption_rng(plan.seed ^ 0x9e3779b97f4a7c15ull);
  info.captions = make_captions(d.traits, caption_steps, caption_rng, options.n_captions);

  // Held spans: runs of frames with the same set of holding hands.
  const auto& frames = run->frames();
  for (int s = 0; s < 2; ++s) {
    out.idle[s].resize(static_cast<size_t>(T));
    for (int64_t t = 0; t < T; ++t)
      out.idle[s][static_cast<size_t>(t)] = frames[static_cast<size_t>(t)].idle[s] ? 1 : 0;
  }
  for (int64_t t = 0; t < T;) {
    if (!frames[t].held[0] && !frames[t].held[1]) {
      ++t;
      continue;
    }
    int64_t e = t;
    while (e < T && frames[e].held[0] == frames[t].held[0] && frames[e].held[1] == frames[t].held[1]) ++e;
    HeldSpan h{t, e, {}};
    for (Side s : {Side::kLeft, Side::kRight})
      if (frames[t].held[idx(s)]) h.hands.push_back(s);
    out.held.push_back(h);
    t = e;
  }
  nlohmann::json held = nlohmann::json::array();
  for (const auto& h : out.held) {
    nlohmann::json hands = nlohmann::json::array();
    for (Side s : h.hands) hands.push_back(side_str(s));
    held.push_back({{"start", h.start}, {"end", h.end}, {"hands", hands}});
  }
  info.extra["held"] = held;
  info.extra["script"] = out.played.key();
  info.extra["seed"] = plan.seed;
  return out;
}

}  // namespace hoi::synth
