// The builder's hands: phases of frames, travel to and from the object, choosing grasps,
// closing the fingers, letting go, resting and pausing; and putting the object down.
#include "hoi/synth/builder_run.h"

#include <torch/torch.h>

#include "hoi/core/error.h"
#include "hoi/measure/contact.h"

namespace hoi::synth::build {

void Run::phase(double duration_s, const ObjPath& obj, const std::array<HandPath, 2>& hands) {
  const int n = std::max(1, static_cast<int>(std::lround(duration_s * scale_ * fps_)));
  for (int k = 1; k <= n; ++k) {
    const double u = static_cast<double>(k) / n;
    Frame f = frames_.back();
    const int64_t fi = static_cast<int64_t>(frames_.size());
    if (obj) f.obj = obj(u);
    for (int s = 0; s < 2; ++s) {
      f.held[s] = hold_[s].entry >= 0;
      f.idle[s] = !hands[s] && !f.held[s] && !waiting(s);
      f.grasp[s][0] = hold_[s].entry;
      f.grasp[s][1] = hold_[s].hand;
      if (hands[s]) {
        f.hand[s] = hands[s](u);
      } else if (hold_[s].entry >= 0) {
        const auto& g = gh(hold_[s]);
        f.hand[s] = {hand_world(g, f.obj), g.angles};
      } else {
        f.hand[s] = idle(s, fi);
      }
    }
    frames_.push_back(f);
  }
  for (int s = 0; s < 2; ++s)
    if (hands[s] && hold_[s].entry < 0) set_anchor(s);
}

Run::Travel Run::travel(int s, const HandState& a, const HandState& b, const Hold& from, const Hold& to) const {
  const ObjState& o = frames_.back().obj;
  const Vec3d none{0, 0, 0}, up{0, 0, 1};
  const Vec3d lead_a = from.entry >= 0 ? approach_world(gh(from), o) : none;
  const Vec3d lead_b = to.entry >= 0 ? approach_world(gh(to), o) : none;
  const std::vector<Vec3d>& samples =
      to.entry >= 0 ? gh(to).open_samples : (from.entry >= 0 ? gh(from).open_samples : d_.relaxed_samples[s]);
  static constexpr double kLead[] = {0.05, 0.1, 0.15, 0.2, 0.25, 0.3, 0.4, 0.5};
  static constexpr double kUp[] = {0.0, 0.04, 0.1, 0.18, 0.26, 0.35, 0.45, 0.55};
  Vec3d c1, c2;
  double best = 1e9;
  for (int k = 0; k < 8; ++k) {
    Vec3d k1 = a.pose.t + lead_a * kLead[k] + up * kUp[k], k2 = b.pose.t + lead_b * kLead[k] + up * kUp[k];
    const double depth = path_depth(a, b, k1, k2, samples, o);
    if (depth < best) best = depth, c1 = k1, c2 = k2;
    if (depth <= 0) break;
  }
  double length = 0;
  for (int k = 1; k <= 16; ++k)
    length += norm(bezier(a.pose.t, c1, c2, b.pose.t, k / 16.0) - bezier(a.pose.t, c1, c2, b.pose.t, (k - 1) / 16.0));
  HandPath path = [a, b, c1, c2](double u) {
    const double s = min_jerk(u);
    HandState h = interpolate(a, b, s);
    h.pose.t = bezier(a.pose.t, c1, c2, b.pose.t, s);
    return h;
  };
  return {path, length};
}

double Run::entry_score(int e, const ObjState& o) const {
  double score = 1e9;
  for (const auto& g : d_.entries[e].hands) {
    const Pose w = hand_world(g, o);
    const int s = idx(g.side);
    const Vec3d from = frames_.empty() ? home_[s].t : frames_.back().hand[s].pose.t;
    const double facing = dot(approach_world(g, o), unit(from - w.t));
    score = std::min(score, naturalness(g.side, w) + 0.6 * facing);
  }
  return score;
}

double Run::hands_gap(const Data::GraspHand& a, const Data::GraspHand& b, const ObjState& o) const {
  Pose pa = part_pose(o, a.part), pb = part_pose(o, b.part);
  double best = 1e9;
  for (const Vec3d& va : a.samples) {
    Vec3d wa = pa.R * va + pa.t;
    for (const Vec3d& vb : b.samples) best = std::min(best, norm(wa - (pb.R * vb + pb.t)));
  }
  return best;
}

int Run::choose(std::vector<int> candidates, const ObjState& o, const std::function<bool(int)>& ok) {
  std::vector<std::pair<double, int>> scored;
  int fallback = -1;
  double fallback_cost = 1e9;
  for (int e : candidates) {
    if (ok && !ok(e)) continue;
    if (std::abs(o.angle - d_.range[0]) > 0.05) {
      const Fit fit = entry_fit(e, o.angle);
      const double cost = fit.depth + (fit.touching ? 0.0 : 1.0);
      if (cost < fallback_cost) fallback_cost = cost, fallback = e;
      if (fit.depth > 0.002 || !fit.touching) continue;
    }
    scored.push_back({-entry_score(e, o), e});
  }
  if (scored.empty()) return fallback;
  std::sort(scored.begin(), scored.end());
  return scored[pick(std::min<int>(3, static_cast<int>(scored.size())))].second;
}

double Run::path_depth(const HandState& a, const HandState& b, const Vec3d& c1, const Vec3d& c2,
                       const std::vector<Vec3d>& samples, const ObjState& o) const {
  torch::NoGradGuard no_grad;
  constexpr int kSteps = 13;
  const int64_t n = static_cast<int64_t>(samples.size());
  auto pts = torch::empty({1, kSteps * n, 3}, torch::kFloat32);
  float* p = pts.data_ptr<float>();
  double lowest = 1e9;
  const Mat3d Rt = o.pose.R.transposed();
  for (int k = 0; k < kSteps; ++k) {
    const double s = 0.05 + 0.8 * k / (kSteps - 1.0);  // the end is the pre-grasp pose, close by design
    const Mat3d R = slerp(a.pose.R, b.pose.R, s);
    const Vec3d t = bezier(a.pose.t, c1, c2, b.pose.t, s);
    for (int64_t i = 0; i < n; ++i) {
      const Vec3d w = R * samples[i] + t;
      lowest = std::min(lowest, w.z);
      const Vec3d c = Rt * (w - o.pose.t);
      float* q = p + 3 * (k * n + i);
      q[0] = static_cast<float>(c.x), q[1] = static_cast<float>(c.y), q[2] = static_cast<float>(c.z);
    }
  }
  auto sdf = d_.object->sdf_canonical(pts, torch::full({1}, static_cast<float>(o.angle)));
  return std::max(kPathClearance - sdf.min().item<double>(), -lowest);
}

Run::HandPath Run::closing(int s, const HandState& a, const HandState& b, const ObjState& o) const {
  torch::NoGradGuard no_grad;
  static constexpr Timing kTimings[] = {{1.0, 0.25}, {0.6, 0.45}, {1.0, 0.0}};
  static constexpr double kAt[] = {0.2, 0.35, 0.5, 0.65, 0.8, 0.9};
  constexpr int nt = 3, nu = 6, n = nt * nu;
  auto angles = torch::empty({n, 16, 3}, torch::kFloat64);
  auto global = torch::empty({n, 3, 3}, torch::kFloat64);
  auto trans = torch::empty({n, 3}, torch::kFloat64);
  for (int k = 0; k < nt; ++k)
    for (int j = 0; j < nu; ++j) {
      const HandState h = closing_state(a, b, kTimings[k], kAt[j]);
      const int i = k * nu + j;
      std::copy(h.angles.begin(), h.angles.end(), angles.data_ptr<double>() + i * kNumAngles);
      for (int q = 0; q < 9; ++q) global.data_ptr<double>()[i * 9 + q] = h.pose.R.m[q / 3][q % 3];
      double* t = trans.data_ptr<double>() + i * 3;
      t[0] = h.pose.t.x, t[1] = h.pose.t.y, t[2] = h.pose.t.z;
    }
  const auto& model = *d_.models[s];
  auto rot = hand_joint_rotations(model.anatomy(), angles.to(torch::kFloat32), global.to(torch::kFloat32));
  auto verts = model.forward(rot, trans.to(torch::kFloat32)).vertices;  // [n,V,3]
  verts = verts.index({torch::indexing::Slice(), torch::indexing::Slice(0, torch::indexing::None, 3)});
  auto R = torch::empty({3, 3}, torch::kFloat32), t = torch::empty({3}, torch::kFloat32);
  for (int q = 0; q < 9; ++q) R.data_ptr<float>()[q] = static_cast<float>(o.pose.R.m[q / 3][q % 3]);
  t[0] = o.pose.t.x, t[1] = o.pose.t.y, t[2] = o.pose.t.z;
  auto sdf =
      d_.object->sdf(verts, torch::full({n}, static_cast<float>(o.angle)), R.expand({n, 3, 3}), t.expand({n, 3}));
  auto depth = (-sdf.amin(1)).clamp_min(0).view({nt, nu}).amax(1);  // [nt]
  const int best = static_cast<int>(depth.argmin().item<int64_t>());
  const Timing k = kTimings[best];
  return [a, b, k](double u) { return closing_state(a, b, k, u); };
}

Run::Fit Run::hand_fit(const Data::GraspHand& g, double angle) const {
  torch::NoGradGuard no_grad;
  auto v = g.vertices;  // part frame = canonical for the bottom part
  if (g.part == 1)
    v = torch::matmul(v, objects::articulation_rotation(torch::full({1}, static_cast<float>(angle)))[0].t());
  auto m = measure::measure_vertices(v.unsqueeze(0), torch::full({1}, static_cast<float>(angle)),
                                     torch::eye(3).unsqueeze(0), torch::zeros({1, 3}), *d_.object);
  return {m.penetration_m.item<double>(), m.contact.item<bool>()};
}

Run::Fit Run::entry_fit(int e, double angle) const {
  Fit fit;
  for (const auto& g : d_.entries[e].hands) {
    const Fit h = hand_fit(g, angle);
    fit.depth = std::max(fit.depth, h.depth);
    fit.touching = fit.touching && h.touching;
  }
  return fit;
}

double Run::rest_clearance(int s, const HandState& h, const ObjState& o) const {
  torch::NoGradGuard no_grad;
  const auto& samples = d_.relaxed_samples[s];
  const int64_t n = static_cast<int64_t>(samples.size());
  auto pts = torch::empty({1, n, 3}, torch::kFloat32);
  float* p = pts.data_ptr<float>();
  const Mat3d Rt = o.pose.R.transposed();
  for (int64_t i = 0; i < n; ++i) {
    const Vec3d c = Rt * (h.pose.R * samples[i] + h.pose.t - o.pose.t);
    p[3 * i] = static_cast<float>(c.x), p[3 * i + 1] = static_cast<float>(c.y), p[3 * i + 2] = static_cast<float>(c.z);
  }
  return d_.object->sdf_canonical(pts, torch::full({1}, static_cast<float>(o.angle))).min().item<double>();
}

void Run::next_rest_move(int s) {
  Rest& r = rest_[s];
  const HandState from = r.to;
  const int64_t start = r.until;
  const ObjState& o = frames_.back().obj;
  const double sign = s == idx(Side::kRight) ? 1 : -1;
  const bool reposition = uniform(0, 1) < 0.35;
  HandState to = from;
  bool found = false;
  for (int k = 0; k < 8 && !found; ++k) {
    Vec3d t;
    if (reposition) {  // anywhere on the hand's side of the table, toward the person
      t = {sign * uniform(0.08, 0.4), uniform(-0.48, -0.16), d_.home_height[s]};
    } else {  // a re-adjustment near where it rests
      const double dir = uniform(0, 2 * kPi), dist = uniform(0.04, 0.12);
      t = from.pose.t + Vec3d{dist * std::cos(dir), dist * std::sin(dir), 0};
      t.z = d_.home_height[s];
    }
    to.pose = {rot_z(sign * uniform(0.0, 0.45)) * d_.home_rotation[s], t};
    to.angles = d_.relaxed;
    found = rest_clearance(s, to, o) > 0.03 && (!landing_ || rest_clearance(s, to, *landing_) > 0.03);
  }
  if (!found) to = from;
  const double dist = norm(to.pose.t - from.pose.t);
  const double peak = reposition ? uniform(0.6, 1.2) : uniform(0.35, 0.7);
  r.from = from;
  r.to = to;
  r.start = start;
  r.n = frames_for_s(duration_for(dist, peak, 0.5, 1.4));
  r.lift = found ? std::min(0.3 * dist, uniform(0.005, 0.03)) : 0.0;
  r.until = start + r.n + frames_for_s(uniform(0.05, 0.3));
}

// A pause between actions: a held object hovers a few millimetres (a hand never holds perfectly
// still) while idle hands rest; a hand holding the object on the table does not pause.
void Run::pause(double duration_s) {
  const ObjState a = frames_.back().obj;
  const bool holding = hold_[0].entry >= 0 || hold_[1].entry >= 0;
  const bool in_air = holding && a.pose.t.z > d_.rest_height + 1e-3;
  if (holding && !in_air) return;  // a hand holding the object on the table goes straight on
  ObjPath hover;
  if (in_air) {
    const Vec3d dir = unit({uniform(-1, 1), uniform(-1, 1), uniform(-0.5, 0.5)});
    const double amp = std::min(uniform(0.002, 0.006), 0.004 * duration_s);  // under 0.02 m/s: no motion bout
    hover = [this, a, dir, amp](double u) {
      return moved(a, Mat3d{}, dir * (amp * 0.5 * (1 - std::cos(2 * kPi * u))));
    };
  }
  phase(duration_s, hover, {});
}

std::array<Run::Hold, 2> Run::plan_grasp(const ScriptStep& step, const ObjState& o) {
  std::array<Hold, 2> out;
  auto need_two = step.hands.size() == 2;
  const bool lid = step.action == Action::open || step.action == Action::close || step.action == Action::work_lid;
  if (lid || need_two) {
    // A grasp for both hands: reuse one a hand already waits at, else choose one.
    const GraspKind kind = lid ? GraspKind::lid : GraspKind::two_hand;
    int e = -1;
    for (int s = 0; s < 2; ++s)
      if (near_[s].entry >= 0 && d_.entries[near_[s].entry].kind == kind) e = near_[s].entry;
    if (e < 0) e = choose(d_.entries_of(kind), o);
    check(e >= 0, "sequence " + plan_.id + ": no " + (lid ? "lid grasp of '" : "two-hand grasp of '") +
                      d_.object->name() + (lid ? "' fits its articulation" : "'"));
    for (int h = 0; h < 2; ++h) out[idx(d_.entries[e].hands[h].side)] = {e, h};
    return out;
  }
  const Side s = step.hands[0];
  if (near_[idx(s)].entry >= 0 && d_.entries[near_[idx(s)].entry].hands.size() == 1) {
    out[idx(s)] = near_[idx(s)];
    return out;
  }
  int e = choose(one_hand_entries(s), o);
  if (e < 0) e = choose(d_.entries_of(GraspKind::power, idx(s)), o);
  check(e >= 0, "sequence " + plan_.id + ": no " + side_str(s) + "-hand grasp of '" + d_.object->name() + "'");
  out[idx(s)] = {e, 0};
  return out;
}

// Both (or one) hands travel to their pre-grasp poses together, then move in along the approach
// while the fingers close (the slow last quarter of a reach), and hold.
void Run::reach_and_close(const std::array<Hold, 2>& holds) {
  const ObjState o = frames_.back().obj;
  std::array<HandPath, 2> go{};
  double t_go = 0;
  for (int s = 0; s < 2; ++s) {
    if (holds[s].entry < 0) continue;
    const bool waiting = near_[s].entry == holds[s].entry && near_[s].hand == holds[s].hand;
    if (waiting) continue;
    HandState a = start_of(s), b = pregrasp(holds[s], o);
    const Travel tr = travel(s, a, b, near_[s], holds[s]);
    go[s] = tr.path;
    t_go = std::max(t_go, travel_time(tr, a, b, 1.1, 1.7));
  }
  if (go[0] || go[1]) {
    for (int s = 0; s < 2; ++s)
      if (go[s]) near_[s] = holds[s];
    phase(t_go, nullptr, go);
  }
  std::array<HandPath, 2> close{};
  for (int s = 0; s < 2; ++s) {
    if (holds[s].entry < 0) continue;
    const auto& g = gh(holds[s]);
    HandState a = frames_.back().hand[s];
    HandState target{hand_world(g, o), g.angles};
    close[s] = closing(s, a, target, o);
  }
  phase(uniform(0.35, 0.5), nullptr, close);
  for (int s = 0; s < 2; ++s)
    if (holds[s].entry >= 0) {
      hold_[s] = holds[s];
      near_[s] = {};
      frames_.back().held[s] = true;
      frames_.back().grasp[s][0] = holds[s].entry;
      frames_.back().grasp[s][1] = holds[s].hand;
    }
}

// The hands open their fingers and back off along the approach to the pre-grasp pose.
void Run::release(const std::vector<Side>& sides) {
  const ObjState o = frames_.back().obj;
  std::array<HandPath, 2> open{};
  std::array<Hold, 2> was{};
  for (Side side : sides) {
    const int s = idx(side);
    if (hold_[s].entry < 0) continue;
    was[s] = hold_[s];
    HandState a = frames_.back().hand[s], b = pregrasp(hold_[s], o);
    open[s] = [a, b](double u) {
      HandState h = interpolate(a, b, min_jerk(u));
      h.angles = lerp(a.angles, b.angles, min_jerk(std::clamp(u / 0.6, 0.0, 1.0)));  // fingers first
      return h;
    };
    hold_[s] = {};
  }
  phase(uniform(0.35, 0.5), nullptr, open);
  for (int s = 0; s < 2; ++s)
    if (was[s].entry >= 0) near_[s] = was[s];
}

void Run::retreat(const std::vector<Side>& sides) {
  std::array<HandPath, 2> back{};
  double t = 0;
  for (Side side : sides) {
    const int s = idx(side);
    if (hold_[s].entry >= 0) continue;
    HandState a = start_of(s), b = home_state(s);
    const Travel tr = travel(s, a, b, near_[s], Hold{});
    back[s] = tr.path;
    t = std::max(t, travel_time(tr, a, b, 0.9, 1.5));
    near_[s] = {};
  }
  if (t > 0) phase(t, nullptr, back);
}

void Run::put_down() {
  const ObjState a = frames_.back().obj;
  // Upright again, turned about z as little as possible, lowest point on the table, clear of the
  // resting hands (where they are and where they are going): of up to eight spots near the
  // current one, the first at least 3 cm from them, else the clearest.
  Mat3d M = a.pose.R * d_.rest_rotation.transposed();
  const double yaw = std::atan2(M.m[1][0] - M.m[0][1], M.m[0][0] + M.m[1][1]);
  ObjState b = a, best = a;
  b.pose.R = rot_z(yaw) * d_.rest_rotation;
  const Vec3d c = a.pose.R * d_.center + a.pose.t;
  const Vec3d c_rest = b.pose.R * d_.center;
  double best_clear = -1e9;
  for (int k = 0; k < 8 && best_clear < 0.03; ++k) {
    const double spread = 1.0 + 0.5 * k;
    Vec3d xy{std::clamp(c.x + spread * uniform(-0.08, 0.08), -0.3, 0.3),
             std::clamp(c.y + spread * uniform(-0.06, 0.06), -0.1, 0.25), 0};
    b.pose.t = {xy.x - c_rest.x, xy.y - c_rest.y, d_.rest_height};  // the centre's horizontal position at xy
    double clear = 1e9;
    for (int s = 0; s < 2; ++s)
      if (hold_[s].entry < 0 && !waiting(s))
        clear = std::min({clear, rest_clearance(s, frames_.back().hand[s], b), rest_clearance(s, rest_[s].to, b)});
    if (clear > best_clear) best_clear = clear, best = b;
  }
  landing_ = best;
  const double dist = norm(best.pose.t - a.pose.t) + 0.05 * angle_between(a.pose.R, best.pose.R);
  carry(duration_for(dist, uniform(0.6, 1.1), 0.6, 1.6), rigid(a, best));
  landing_.reset();
}

}  // namespace hoi::synth::build
