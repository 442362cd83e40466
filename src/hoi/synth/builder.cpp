// The sequence builder: scripts played as minimum-jerk phases of reaching, closing the fingers,
// carrying the object and letting go, on plain double-precision poses; LibTorch only for the final
// tensors and the contact measurement.
#include "hoi/synth/builder.h"

#include <torch/torch.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <functional>
#include <map>
#include <optional>
#include <tuple>
#include <random>

#include "hoi/core/error.h"
#include "hoi/hand/poses.h"
#include "hoi/synth/caption.h"
#include "hoi/synth/hold.h"
#include "hoi/synth/trajectory.h"

namespace hoi::synth {
namespace {

using hand::Side;
constexpr double kPi = 3.14159265358979323846;
constexpr int kNumAngles = 48;  // 16 joints x (twist, spread, bend)

// ---------------------------------------------------------------------------------------------
// Small double-precision rigid maths (per-frame LibTorch calls would cost more than the work).

struct V3 {
  double x = 0, y = 0, z = 0;
  V3 operator+(const V3& o) const { return {x + o.x, y + o.y, z + o.z}; }
  V3 operator-(const V3& o) const { return {x - o.x, y - o.y, z - o.z}; }
  V3 operator*(double s) const { return {x * s, y * s, z * s}; }
};
double dot(const V3& a, const V3& b) { return a.x * b.x + a.y * b.y + a.z * b.z; }
double norm(const V3& a) { return std::sqrt(dot(a, a)); }
V3 unit(const V3& a) {
  double n = norm(a);
  return n > 1e-12 ? a * (1.0 / n) : V3{0, 0, 1};
}

struct M3 {  // row-major
  double m[3][3] = {{1, 0, 0}, {0, 1, 0}, {0, 0, 1}};
  V3 operator*(const V3& v) const {
    return {m[0][0] * v.x + m[0][1] * v.y + m[0][2] * v.z, m[1][0] * v.x + m[1][1] * v.y + m[1][2] * v.z,
            m[2][0] * v.x + m[2][1] * v.y + m[2][2] * v.z};
  }
  M3 operator*(const M3& o) const {
    M3 r;
    for (int i = 0; i < 3; ++i)
      for (int j = 0; j < 3; ++j) r.m[i][j] = m[i][0] * o.m[0][j] + m[i][1] * o.m[1][j] + m[i][2] * o.m[2][j];
    return r;
  }
  M3 t() const {
    M3 r;
    for (int i = 0; i < 3; ++i)
      for (int j = 0; j < 3; ++j) r.m[i][j] = m[j][i];
    return r;
  }
};

M3 from_columns(const V3& a, const V3& b, const V3& c) {
  M3 r;
  const V3 cols[3] = {a, b, c};
  for (int j = 0; j < 3; ++j) {
    r.m[0][j] = cols[j].x;
    r.m[1][j] = cols[j].y;
    r.m[2][j] = cols[j].z;
  }
  return r;
}

M3 rot_axis(const V3& axis, double angle) {
  V3 k = unit(axis);
  double c = std::cos(angle), s = std::sin(angle), t = 1 - c;
  M3 r;
  r.m[0][0] = c + k.x * k.x * t;       r.m[0][1] = k.x * k.y * t - k.z * s; r.m[0][2] = k.x * k.z * t + k.y * s;
  r.m[1][0] = k.y * k.x * t + k.z * s; r.m[1][1] = c + k.y * k.y * t;       r.m[1][2] = k.y * k.z * t - k.x * s;
  r.m[2][0] = k.z * k.x * t - k.y * s; r.m[2][1] = k.z * k.y * t + k.x * s; r.m[2][2] = c + k.z * k.z * t;
  return r;
}
M3 rot_z(double a) { return rot_axis({0, 0, 1}, a); }

M3 from_mat3f(const geometry::Mat3f& f) {
  M3 r;
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j) r.m[i][j] = f.m[i][j];
  return r;
}

struct Quat {
  double w = 1, x = 0, y = 0, z = 0;
};

Quat to_quat(const M3& R) {
  const auto& m = R.m;
  Quat q;
  double tr = m[0][0] + m[1][1] + m[2][2];
  if (tr > 0) {
    double s = std::sqrt(tr + 1.0) * 2;
    q = {0.25 * s, (m[2][1] - m[1][2]) / s, (m[0][2] - m[2][0]) / s, (m[1][0] - m[0][1]) / s};
  } else if (m[0][0] > m[1][1] && m[0][0] > m[2][2]) {
    double s = std::sqrt(1.0 + m[0][0] - m[1][1] - m[2][2]) * 2;
    q = {(m[2][1] - m[1][2]) / s, 0.25 * s, (m[0][1] + m[1][0]) / s, (m[0][2] + m[2][0]) / s};
  } else if (m[1][1] > m[2][2]) {
    double s = std::sqrt(1.0 + m[1][1] - m[0][0] - m[2][2]) * 2;
    q = {(m[0][2] - m[2][0]) / s, (m[0][1] + m[1][0]) / s, 0.25 * s, (m[1][2] + m[2][1]) / s};
  } else {
    double s = std::sqrt(1.0 + m[2][2] - m[0][0] - m[1][1]) * 2;
    q = {(m[1][0] - m[0][1]) / s, (m[0][2] + m[2][0]) / s, (m[1][2] + m[2][1]) / s, 0.25 * s};
  }
  double n = std::sqrt(q.w * q.w + q.x * q.x + q.y * q.y + q.z * q.z);
  return {q.w / n, q.x / n, q.y / n, q.z / n};
}

M3 to_matrix(const Quat& q) {
  M3 r;
  const double w = q.w, x = q.x, y = q.y, z = q.z;
  r.m[0][0] = 1 - 2 * (y * y + z * z); r.m[0][1] = 2 * (x * y - w * z);     r.m[0][2] = 2 * (x * z + w * y);
  r.m[1][0] = 2 * (x * y + w * z);     r.m[1][1] = 1 - 2 * (x * x + z * z); r.m[1][2] = 2 * (y * z - w * x);
  r.m[2][0] = 2 * (x * z - w * y);     r.m[2][1] = 2 * (y * z + w * x);     r.m[2][2] = 1 - 2 * (x * x + y * y);
  return r;
}

M3 slerp(const M3& A, const M3& B, double s) {
  Quat a = to_quat(A), b = to_quat(B);
  double d = a.w * b.w + a.x * b.x + a.y * b.y + a.z * b.z;
  if (d < 0) {
    b = {-b.w, -b.x, -b.y, -b.z};
    d = -d;
  }
  double wa, wb;
  if (d > 0.9995) {
    wa = 1 - s;
    wb = s;
  } else {
    double th = std::acos(std::min(1.0, d));
    wa = std::sin((1 - s) * th) / std::sin(th);
    wb = std::sin(s * th) / std::sin(th);
  }
  Quat q{wa * a.w + wb * b.w, wa * a.x + wb * b.x, wa * a.y + wb * b.y, wa * a.z + wb * b.z};
  double n = std::sqrt(q.w * q.w + q.x * q.x + q.y * q.y + q.z * q.z);
  return to_matrix({q.w / n, q.x / n, q.y / n, q.z / n});
}

// Rotation angle between two rotations (radians).
double angle_between(const M3& A, const M3& B) {
  M3 D = A.t() * B;
  double c = std::clamp((D.m[0][0] + D.m[1][1] + D.m[2][2] - 1) / 2, -1.0, 1.0);
  return std::acos(c);
}

V3 vec_of(const torch::Tensor& t) {
  auto c = t.to(torch::kFloat64).contiguous();
  const double* p = c.data_ptr<double>();
  return {p[0], p[1], p[2]};
}
M3 mat_of(const torch::Tensor& t) {
  auto c = t.to(torch::kFloat64).contiguous();
  const double* p = c.data_ptr<double>();
  M3 r;
  for (int i = 0; i < 9; ++i) r.m[i / 3][i % 3] = p[i];
  return r;
}
using Angles = std::array<double, kNumAngles>;
Angles angles_of(const torch::Tensor& t) {
  auto c = t.to(torch::kFloat64).contiguous();
  const double* p = c.data_ptr<double>();
  Angles a{};
  for (int i = 0; i < kNumAngles; ++i) a[i] = p[i];
  return a;
}
Angles lerp(const Angles& a, const Angles& b, double s) {
  Angles r{};
  for (int i = 0; i < kNumAngles; ++i) r[i] = a[i] + (b[i] - a[i]) * s;
  return r;
}

// ---------------------------------------------------------------------------------------------
// Poses of one frame.

struct Pose {
  M3 R;
  V3 t;
};
struct HandState {
  Pose pose;     // global orientation, wrist (HandModel translation)
  Angles angles{};
};
struct ObjState {
  Pose pose;
  double angle = 0;  // articulation
};
struct Frame {
  ObjState obj;
  HandState hand[2];
  bool held[2] = {false, false};  // attached to the object this frame
  bool idle[2] = {false, false};  // resting: no action, not holding, not waiting at a pre-grasp pose
  int grasp[2][2] = {{-1, 0}, {-1, 0}};  // the entry and hand of the grasp holding, when held
};

HandState interpolate(const HandState& a, const HandState& b, double s) {
  return {{slerp(a.pose.R, b.pose.R, s), a.pose.t + (b.pose.t - a.pose.t) * s}, lerp(a.angles, b.angles, s)};
}

int idx(Side s) { return static_cast<int>(s); }
const char* side_str(Side s) { return s == Side::kLeft ? "left" : "right"; }

}  // namespace

// ---------------------------------------------------------------------------------------------
// What every sequence of one object shares.

struct SequenceBuilder::Data {
  struct GraspHand {
    Side side = Side::kRight;
    int part = 0;
    Pose pose;           // in the part frame
    V3 approach;         // part frame, unit
    double clearance = 0;
    Angles angles{}, open{};
    std::vector<V3> samples;  // every 8th hand vertex at the grasp, part frame (collision tests)
    torch::Tensor vertices;   // [V, 3] float32, every hand vertex at the grasp, part frame
    std::vector<V3> open_samples;  // every 8th vertex of the open pre-grasp hand, hand frame
  };
  struct Entry {
    GraspKind kind = GraspKind::power;
    std::vector<GraspHand> hands;
  };

  std::shared_ptr<const objects::Object> object;
  const hand::HandModel* models[2] = {nullptr, nullptr};
  ObjectTraits traits;
  std::vector<Entry> entries;
  M3 rest_rotation;
  double rest_height = 0;
  V3 center;            // canonical bounding-box centre
  double radius = 0;    // of the canonical points about `center`
  double radius_xy = 0; // horizontal half-extent at rest
  std::array<float, 2> range{0, 0};
  M3 home_rotation[2];
  double home_height[2] = {0, 0};
  Angles relaxed{};     // fingers of a hand at rest on the table
  // The base's top face where typing hands go (keyboard objects): canonical x from the front
  // edge to the hinge, the face's height y, and its z extent (left to right as the typist sees it).
  double keys_x[2] = {0, 0}, keys_y = 0, keys_z[2] = {0, 0};
  std::vector<V3> relaxed_samples[2];  // every 8th vertex of the relaxed hand, hand frame

  std::vector<int> entries_of(GraspKind kind, int side = -1) const {
    std::vector<int> out;
    for (size_t i = 0; i < entries.size(); ++i)
      if (entries[i].kind == kind && (side < 0 || idx(entries[i].hands[0].side) == side)) out.push_back(static_cast<int>(i));
    return out;
  }
};

namespace {

using Data = SequenceBuilder::Data;

// World pose of a part for the object state.
Pose part_pose(const ObjState& o, int part) {
  if (part == 0) return o.pose;
  M3 A = from_mat3f(objects::articulation_rotation(static_cast<float>(o.angle)));
  return {o.pose.R * A, o.pose.t};
}

Pose hand_world(const Data::GraspHand& g, const ObjState& o) {
  Pose p = part_pose(o, g.part);
  return {p.R * g.pose.R, p.R * g.pose.t + p.t};
}

V3 approach_world(const Data::GraspHand& g, const ObjState& o) { return part_pose(o, g.part).R * g.approach; }

// How natural a hand pose is for a person sitting at -y: the forearm (from the wrist toward the
// elbow) pointing at the shoulder of its side scores 1, pointing away -1.
double naturalness(Side side, const Pose& hand) {
  const V3 forearm_canonical = side == Side::kRight ? V3{1, 0, 0} : V3{-1, 0, 0};
  const V3 shoulder = side == Side::kRight ? V3{0.2, -0.5, 0.35} : V3{-0.2, -0.5, 0.35};
  return dot(hand.R * forearm_canonical, unit(shoulder - hand.t));
}

// The playing of one script: a growing list of frames and what each hand is doing.
class Run {
 public:
  Run(const Data& d, const PlannedSequence& plan, const BuildOptions& options, double time_scale)
      : d_(d), plan_(plan), rng_(plan.seed), fps_(options.fps), scale_(time_scale),
        pause_{options.pause_min_s, options.pause_max_s}, repeats_(options.max_repeats) {}

  void play();
  const std::vector<Frame>& frames() const { return frames_; }
  const std::vector<std::pair<int64_t, int64_t>>& spans() const { return spans_; }
  void pad_to(int64_t n) {
    while (static_cast<int64_t>(frames_.size()) < n) phase(1.0 / fps_, nullptr, {});
    if (!spans_.empty()) spans_.back().second = static_cast<int64_t>(frames_.size());
  }
  // Keeps the longest run of whole actions that ends within `max_frames`; returns how many
  // actions that is (0: not even the first fits).
  size_t cut_to(int64_t max_frames) {
    size_t k = 0;
    while (k < spans_.size() && spans_[k].second <= max_frames) ++k;
    if (k == 0) return 0;
    frames_.resize(static_cast<size_t>(spans_[k - 1].second));
    spans_.resize(k);
    return k;
  }

 private:
  using ObjPath = std::function<ObjState(double u)>;
  using HandPath = std::function<HandState(double u)>;
  struct Hold {
    int entry = -1;  // index into d_.entries
    int hand = 0;    // which hand of the entry
  };

  double uniform(double a, double b) { return std::uniform_real_distribution<double>(a, b)(rng_); }
  int pick(int n) { return static_cast<int>(std::uniform_int_distribution<int>(0, n - 1)(rng_)); }
  const Data::GraspHand& gh(const Hold& h) const { return d_.entries[h.entry].hands[h.hand]; }

  // Drift of an idle hand: a few slow sinusoids per channel, amplitude of millimetres.
  struct Drift {
    double amp[6], freq[6], phase[6];
  };
  V3 drift_offset(int s, int64_t f) const {
    const Drift& dr = drift_[s];
    const double t = static_cast<double>(f) / fps_;
    return {dr.amp[0] * std::sin(2 * kPi * dr.freq[0] * t + dr.phase[0]),
            dr.amp[1] * std::sin(2 * kPi * dr.freq[1] * t + dr.phase[1]),
            dr.amp[2] * std::sin(2 * kPi * dr.freq[2] * t + dr.phase[2])};
  }
  double drift_angle(int s, int64_t f) const {
    const Drift& dr = drift_[s];
    const double t = static_cast<double>(f) / fps_;
    return dr.amp[3] * std::sin(2 * kPi * dr.freq[3] * t + dr.phase[3]);
  }
  // A resting hand moves between rest spots on the table: small re-adjustments near where it is
  // and, now and then, a repositioning across its side of the table, each a minimum-jerk move
  // with the wrist rising a little on the way, with short pauses between (drift continues).
  struct Rest {
    HandState from, to;
    int64_t start = 0, n = 1;  // the move's frames
    int64_t until = 0;         // the next move starts at this frame
    double lift = 0;           // the wrist rises this much halfway (m)
  };
  HandState rest_pose(int s, int64_t f) {
    while (f >= rest_[s].until) next_rest_move(s);
    const Rest& r = rest_[s];
    const double u = std::clamp(static_cast<double>(f - r.start) / static_cast<double>(r.n), 0.0, 1.0);
    HandState h = interpolate(r.from, r.to, min_jerk(u));
    h.pose.t.z += r.lift * std::sin(kPi * u);
    return h;
  }
  void next_rest_move(int s);
  // Smallest signed distance (m) from the object to the relaxed hand's vertex sample at `h`.
  double rest_clearance(int s, const HandState& h, const ObjState& o) const;
  bool waiting(int s) const { return near_[s].entry >= 0; }
  // The idle hand at frame f: resting (moving between rest spots) or waiting at a pre-grasp pose,
  // plus the drift since it became idle.
  HandState idle(int s, int64_t f) {
    HandState h = waiting(s) ? anchor_[s] : rest_pose(s, f);
    const double gain = waiting(s) ? 2.0 : 1.0;  // a hand hovering at a pre-grasp pose sways more
    h.pose.t = h.pose.t + (drift_offset(s, f) - drift_offset(s, anchor_frame_[s])) * gain;
    const double da = drift_angle(s, f) - drift_angle(s, anchor_frame_[s]);
    h.pose.R = rot_axis(drift_axis_[s], da) * h.pose.R;
    for (int j = 1; j < 16; ++j) h.angles[3 * j + 2] += 0.6 * da;  // fingers flex a little with it
    return h;
  }
  void set_anchor(int s) {
    anchor_[s] = frames_.back().hand[s];
    anchor_frame_[s] = static_cast<int64_t>(frames_.size()) - 1;
    const int64_t f = anchor_frame_[s];
    rest_[s] = {anchor_[s], anchor_[s], f, 1, f + frames_for_s(uniform(0.15, 0.6)), 0.0};
  }
  int64_t frames_for_s(double seconds) const { return std::max<int64_t>(1, std::lround(seconds * fps_)); }

  // Appends the frames of a phase of `duration_s` (scaled): the object follows `obj` (or stays),
  // hands with a path follow it, held hands follow the object, the others idle.
  void phase(double duration_s, const ObjPath& obj, const std::array<HandPath, 2>& hands) {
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

  // The current hand state as a path would start from it (the idle pose at the next frame).
  HandState start_of(int s) {
    if (hold_[s].entry >= 0) return frames_.back().hand[s];
    return idle(s, static_cast<int64_t>(frames_.size()));
  }

  // Hand path from `a` to `b` with minimum-jerk progress along a cubic Bezier curve that leaves
  // `a` along the approach direction of the grasp `from` (when the hand is at its pre-grasp pose)
  // and arrives at `b` along that of `to`. Candidates lead further out and higher until the hand,
  // checked as a rigid sample of its vertices at nine points of the path, stays out of the object
  // and above the table.
  struct Travel {
    HandPath path;
    double length_m = 0;  // of the wrist's curve
  };
  Travel travel(int s, const HandState& a, const HandState& b, const Hold& from, const Hold& to) const {
    const ObjState& o = frames_.back().obj;
    const V3 none{0, 0, 0}, up{0, 0, 1};
    const V3 lead_a = from.entry >= 0 ? approach_world(gh(from), o) : none;
    const V3 lead_b = to.entry >= 0 ? approach_world(gh(to), o) : none;
    const std::vector<V3>& samples =
        to.entry >= 0 ? gh(to).open_samples : (from.entry >= 0 ? gh(from).open_samples : d_.relaxed_samples[s]);
    static constexpr double kLead[] = {0.05, 0.1, 0.15, 0.2, 0.25, 0.3, 0.4, 0.5};
    static constexpr double kUp[] = {0.0, 0.04, 0.1, 0.18, 0.26, 0.35, 0.45, 0.55};
    V3 c1, c2;
    double best = 1e9;
    for (int k = 0; k < 8; ++k) {
      V3 k1 = a.pose.t + lead_a * kLead[k] + up * kUp[k], k2 = b.pose.t + lead_b * kLead[k] + up * kUp[k];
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
  // Moving in from the pre-grasp pose while the fingers close: of three timings (fingers closing
  // over the last 75 %, the wrist arriving first, both together) the one whose hand, skinned at six
  // points of the motion, goes least deep into the object.
  struct Timing {
    double wrist_end, finger_start;  // wrist progress over [0, wrist_end], fingers over [finger_start, 1]
  };
  static HandState closing_state(const HandState& a, const HandState& b, const Timing& k, double u) {
    HandState h = interpolate(a, b, min_jerk(std::clamp(u / k.wrist_end, 0.0, 1.0)));
    h.angles = lerp(a.angles, b.angles, min_jerk(std::clamp((u - k.finger_start) / (1 - k.finger_start), 0.0, 1.0)));
    return h;
  }
  HandPath closing(int s, const HandState& a, const HandState& b, const ObjState& o) const;
  static V3 bezier(const V3& p0, const V3& p1, const V3& p2, const V3& p3, double s) {
    const double r = 1 - s;
    return p0 * (r * r * r) + p1 * (3 * r * r * s) + p2 * (3 * r * s * s) + p3 * (s * s * s);
  }
  // How far (m) the rigid hand sample comes closer than kPathClearance to the object, or below the
  // table, along a path (0 or less: clear).
  static constexpr double kPathClearance = 0.006;
  double path_depth(const HandState& a, const HandState& b, const V3& c1, const V3& c2, const std::vector<V3>& samples,
                    const ObjState& o) const;
  // Duration of a reach or withdrawal along `t`: minimum-jerk with a peak wrist speed of
  // v_lo..v_hi m/s (captured reaches peak at 1-1.7 m/s, hoi-facts.md).
  double travel_time(const Travel& t, const HandState& a, const HandState& b, double v_lo, double v_hi) {
    const double dist = t.length_m + 0.05 * angle_between(a.pose.R, b.pose.R);
    return duration_for(dist, uniform(v_lo, v_hi), 0.4, 1.6);
  }

  V3 object_center() const { return frames_.back().obj.pose.R * d_.center + frames_.back().obj.pose.t; }

  HandState pregrasp(const Hold& h, const ObjState& o) const {
    const auto& g = gh(h);
    Pose p = hand_world(g, o);
    p.t = p.t + approach_world(g, o) * (g.clearance + kPreGraspMargin);
    return {p, g.open};
  }
  HandState home_state(int s) const { return {home_[s], d_.relaxed}; }

  static constexpr double kPreGraspMargin = 0.012;

  // Choosing grasps -------------------------------------------------------------------------

  // How well an entry suits the hands where they are: natural forearms, and an approach direction
  // that faces the hand (so the reach need not go round the object).
  double entry_score(int e, const ObjState& o) const {
    double score = 1e9;
    for (const auto& g : d_.entries[e].hands) {
      const Pose w = hand_world(g, o);
      const int s = idx(g.side);
      const V3 from = frames_.empty() ? home_[s].t : frames_.back().hand[s].pose.t;
      const double facing = dot(approach_world(g, o), unit(from - w.t));
      score = std::min(score, naturalness(g.side, w) + 0.6 * facing);
    }
    return score;
  }
  // How an entry's hands sit on the object at another articulation angle than the one its grasps
  // were made at (0): the deepest vertex, and whether every hand still touches (a hand that held
  // the closed lid may hold nothing once it is open).
  struct Fit {
    double depth = 0;
    bool touching = true;
  };
  Fit entry_fit(int e, double angle) const;
  // Smallest distance between the sampled vertices of two grasp hands on the object.
  double hands_gap(const Data::GraspHand& a, const Data::GraspHand& b, const ObjState& o) const {
    Pose pa = part_pose(o, a.part), pb = part_pose(o, b.part);
    double best = 1e9;
    for (const V3& va : a.samples) {
      V3 wa = pa.R * va + pa.t;
      for (const V3& vb : b.samples) best = std::min(best, norm(wa - (pb.R * vb + pb.t)));
    }
    return best;
  }
  // Picks one of the best-scoring candidates (a little randomness among the top three). With the
  // lid away from its closed angle, candidates deeper than 2 mm or no longer touching are skipped;
  // when that leaves none, the shallowest touching one (or the shallowest) is used.
  int choose(std::vector<int> candidates, const ObjState& o, const std::function<bool(int)>& ok = nullptr) {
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
  std::vector<int> one_hand_entries(Side s) {
    auto power = d_.entries_of(GraspKind::power, idx(s));
    auto precision = d_.entries_of(GraspKind::precision, idx(s));
    if (!precision.empty() && (power.empty() || uniform(0, 1) < 0.3)) return precision;
    return power;
  }
  // The grasp the hands of `step` will use, as one Hold per side (entry -1 for unused sides).
  std::array<Hold, 2> plan_grasp(const ScriptStep& step, const ObjState& o);

  // Actions ---------------------------------------------------------------------------------
  void reach_and_close(const std::array<Hold, 2>& holds);
  void release(const std::vector<Side>& sides);
  void retreat(const std::vector<Side>& sides);
  void carry(double duration_s, const ObjPath& path) { phase(duration_s, path, {}); }
  void manipulate(const ScriptStep& step);
  void manipulate_repeatedly(const ScriptStep& step);
  void pass(Side giver, Side taker);
  void lid(const ScriptStep& step, double target);
  void put_down();
  void choose_start_pose(const ScriptStep& first);
  void pause(double duration_s);
  // How deep (m) one hand of a grasp goes into the object at articulation `angle`, and whether it
  // still touches.
  Fit hand_fit(const Data::GraspHand& g, double angle) const;
  void sweep_lid(double from, double to, double min_s = 0.6);
  // The lid grasp to turn the lid from `from` toward `target`, how far of the way its lid hand can
  // turn it (at least one of kLidChecks steps) and how far the base hand stays out of the lid's way.
  static constexpr int kLidChecks = 10;
  struct LidChoice {
    int entry = -1;
    double lid_reach = 0, base_reach = 0;
  };
  LidChoice choose_lid(double from, double target) const;
  // Both hands take the chosen lid grasp; returns the base hand's side and the lid hand's.
  std::pair<Side, Side> take_lid(const LidChoice& c);
  void work_lid(const ScriptStep& step);
  void type_on(const ScriptStep& step);
  // The hand of side s at rest on the keyboard (palm down over the keys, its lowest sampled vertex
  // 2 mm above them), `lateral` metres toward the typist's right of its home spot.
  HandState typing_pose(int s, const ObjState& o, double lateral, double yaw) const;

  // Rigid motion of the object about its centre by delta (world), plus a translation.
  ObjState moved(const ObjState& o, const M3& delta, const V3& shift) const {
    const V3 c = o.pose.R * d_.center + o.pose.t;
    ObjState r = o;
    r.pose.R = delta * o.pose.R;
    r.pose.t = c + delta * (o.pose.t - c) + shift;
    return r;
  }
  ObjPath rigid(const ObjState& a, const ObjState& b, std::function<double(double)> profile = min_jerk) const {
    return [a, b, profile](double u) {
      const double s = profile(u);
      ObjState o = a;
      o.pose.R = slerp(a.pose.R, b.pose.R, s);
      o.pose.t = a.pose.t + (b.pose.t - a.pose.t) * s;
      return o;
    };
  }
  double min_center_height() const { return d_.radius + 0.15; }

  const Data& d_;
  const PlannedSequence& plan_;
  std::mt19937_64 rng_;
  double fps_, scale_;
  std::vector<Frame> frames_;
  std::vector<std::pair<int64_t, int64_t>> spans_;
  Hold hold_[2];     // what each hand holds (entry -1: nothing)
  Hold near_[2];     // the grasp a hand waits at the pre-grasp pose of (after approach/release)
  Pose home_[2];
  HandState anchor_[2];
  int64_t anchor_frame_[2] = {0, 0};
  Drift drift_[2];
  V3 drift_axis_[2];
  Rest rest_[2];
  std::optional<ObjState> landing_;  // where a put_down being played sets the object (resting hands keep clear)
  double pause_[2] = {0.1, 0.5};
  int repeats_ = 1;
};

double Run::path_depth(const HandState& a, const HandState& b, const V3& c1, const V3& c2,
                       const std::vector<V3>& samples, const ObjState& o) const {
  torch::NoGradGuard no_grad;
  constexpr int kSteps = 13;
  const int64_t n = static_cast<int64_t>(samples.size());
  auto pts = torch::empty({1, kSteps * n, 3}, torch::kFloat32);
  float* p = pts.data_ptr<float>();
  double lowest = 1e9;
  const M3 Rt = o.pose.R.t();
  for (int k = 0; k < kSteps; ++k) {
    const double s = 0.05 + 0.8 * k / (kSteps - 1.0);  // the end is the pre-grasp pose, close by design
    const M3 R = slerp(a.pose.R, b.pose.R, s);
    const V3 t = bezier(a.pose.t, c1, c2, b.pose.t, s);
    for (int64_t i = 0; i < n; ++i) {
      const V3 w = R * samples[i] + t;
      lowest = std::min(lowest, w.z);
      const V3 c = Rt * (w - o.pose.t);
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
  auto sdf = d_.object->sdf(verts, torch::full({n}, static_cast<float>(o.angle)), R.expand({n, 3, 3}), t.expand({n, 3}));
  auto depth = (-sdf.amin(1)).clamp_min(0).view({nt, nu}).amax(1);  // [nt]
  const int best = static_cast<int>(depth.argmin().item<int64_t>());
  const Timing k = kTimings[best];
  return [a, b, k](double u) { return closing_state(a, b, k, u); };
}

Run::Fit Run::hand_fit(const Data::GraspHand& g, double angle) const {
  torch::NoGradGuard no_grad;
  auto v = g.vertices;  // part frame = canonical for the bottom part
  if (g.part == 1) v = torch::matmul(v, objects::articulation_rotation(torch::full({1}, static_cast<float>(angle)))[0].t());
  auto m = measure::measure_vertices(v.unsqueeze(0), torch::full({1}, static_cast<float>(angle)), torch::eye(3).unsqueeze(0),
                                  torch::zeros({1, 3}), *d_.object);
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
  const M3 Rt = o.pose.R.t();
  for (int64_t i = 0; i < n; ++i) {
    const V3 c = Rt * (h.pose.R * samples[i] + h.pose.t - o.pose.t);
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
    V3 t;
    if (reposition) {  // anywhere on the hand's side of the table, toward the person
      t = {sign * uniform(0.08, 0.4), uniform(-0.48, -0.16), d_.home_height[s]};
    } else {  // a re-adjustment near where it rests
      const double dir = uniform(0, 2 * kPi), dist = uniform(0.04, 0.12);
      t = from.pose.t + V3{dist * std::cos(dir), dist * std::sin(dir), 0};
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
    const V3 dir = unit({uniform(-1, 1), uniform(-1, 1), uniform(-0.5, 0.5)});
    const double amp = std::min(uniform(0.002, 0.006), 0.004 * duration_s);  // under 0.02 m/s: no motion bout
    hover = [this, a, dir, amp](double u) { return moved(a, M3{}, dir * (amp * 0.5 * (1 - std::cos(2 * kPi * u)))); };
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
  M3 M = a.pose.R * d_.rest_rotation.t();
  const double yaw = std::atan2(M.m[1][0] - M.m[0][1], M.m[0][0] + M.m[1][1]);
  ObjState b = a, best = a;
  b.pose.R = rot_z(yaw) * d_.rest_rotation;
  const V3 c = a.pose.R * d_.center + a.pose.t;
  const V3 c_rest = b.pose.R * d_.center;
  double best_clear = -1e9;
  for (int k = 0; k < 8 && best_clear < 0.03; ++k) {
    const double spread = 1.0 + 0.5 * k;
    V3 xy{std::clamp(c.x + spread * uniform(-0.08, 0.08), -0.3, 0.3), std::clamp(c.y + spread * uniform(-0.06, 0.06), -0.1, 0.25), 0};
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

// A manipulation played once or, up to the options' max_repeats, again from where it ended (moved
// on to another spot, turned further, shaken or used or poured for longer); inspecting and turning
// over are done once.
void Run::manipulate_repeatedly(const ScriptStep& step) {
  const bool repeatable = step.action != Action::inspect && step.action != Action::turn_over;
  const int n = repeatable && repeats_ > 1 ? 1 + pick(repeats_) : 1;
  for (int k = 0; k < n; ++k) manipulate(step);
}

void Run::manipulate(const ScriptStep& step) {
  const ObjState a = frames_.back().obj;
  const double yaw_axis = uniform(0, 2 * kPi);
  const V3 horizontal{std::cos(yaw_axis), std::sin(yaw_axis), 0};
  switch (step.action) {
    case Action::move: {
      const V3 c = object_center();
      const double dir = uniform(0, 2 * kPi), dist = uniform(0.2, 0.4);
      V3 target{std::clamp(c.x + dist * std::cos(dir), -0.3, 0.3), std::clamp(c.y + dist * std::sin(dir), -0.15, 0.25),
                std::max(min_center_height(), c.z + uniform(-0.05, 0.08))};
      ObjState b = moved(a, rot_z(uniform(-0.4, 0.4)), target - c);
      carry(duration_for(norm(target - c), uniform(0.7, 1.3), 0.7, 1.5), rigid(a, b));
      break;
    }
    case Action::rotate: {
      const double ang = (uniform(0, 1) < 0.5 ? -1 : 1) * uniform(1.0, 2.4);
      ObjState b = moved(a, rot_z(ang), {0, 0, 0});
      carry(uniform(1.0, 1.6), rigid(a, b));
      break;
    }
    case Action::turn_over: {
      ObjState b = moved(a, rot_axis(horizontal, kPi * 0.999), {0, 0, 0});
      carry(uniform(1.2, 1.8), rigid(a, b));
      break;
    }
    case Action::shake: {
      // Back and forth along one axis with a little sideways sway, so the object keeps moving
      // through the turns as a shaken object does.
      const V3 axis = uniform(0, 1) < 0.5 ? horizontal : V3{0, 0, 1};
      const V3 side = axis.z > 0.5 ? horizontal : V3{0, 0, 1};
      const double amp = uniform(0.02, 0.04), hz = uniform(2.0, 3.0), dur = uniform(1.0, 1.5);
      carry(dur, [this, a, axis, side, amp, hz, dur](double u) {
        const double w = std::sin(kPi * u), ph = 2 * kPi * hz * dur * u;
        return moved(a, M3{}, (axis * std::sin(ph) + side * (0.4 * (1 - std::cos(ph)))) * (amp * w * w));
      });
      break;
    }
    case Action::tilt: {
      ObjState b = moved(a, rot_axis(horizontal, uniform(0.9, 1.6)), {0, 0, 0});
      const double out = 0.4, hold = 0.2;  // of the phase: tilt, hold, back
      carry(uniform(1.8, 2.6), rigid(a, b, [out, hold](double u) {
        if (u < out) return min_jerk(u / out);
        if (u < out + hold) return 1.0;
        return 1.0 - min_jerk((u - out - hold) / (1 - out - hold));
      }));
      break;
    }
    case Action::inspect: {
      const V3 c = object_center();
      V3 target{c.x * 0.5, std::max(-0.2, c.y - 0.12), std::max(min_center_height(), c.z + 0.08)};
      M3 turn = rot_axis({1, 0, 0}, uniform(-0.5, -0.2)) * rot_z(uniform(-1.2, 1.2));
      carry(uniform(1.4, 2.0), rigid(a, moved(a, turn, target - c)));
      break;
    }
    case Action::use: {
      const std::string& use = d_.traits.use;
      const V3 c = object_center();
      if (use == "drinks from it" || use == "takes a bite of it" || use == "holds it to the ear") {
        const bool ear = use == "holds it to the ear";
        V3 mouth{ear ? 0.1 : 0.0, -0.3, 0.42};
        const double tip = use == "drinks from it" ? uniform(0.7, 1.1) : 0.0;
        const V3 side_axis{1, 0, 0};
        ObjState b = moved(a, rot_axis(side_axis, -tip), mouth - c);
        const double go = 0.4, stay = 0.25;
        carry(uniform(2.2, 3.0), rigid(a, b, [go, stay](double u) {
          if (u < go) return min_jerk(u / go);
          if (u < go + stay) return 1.0;
          return 1.0 - min_jerk((u - go - stay) / (1 - go - stay));
        }));
      } else if (use == "hammers with it" || use == "screws it in" || use == "shines it around" ||
                 use == "squeezes it" || use == "flips food in it") {
        // Repeated turns: strokes about a horizontal axis (hammer, flip) or the vertical one.
        const bool vertical = use == "screws it in" || use == "shines it around";
        const V3 axis = vertical ? V3{0, 0, 1} : horizontal;
        const double amp = vertical ? uniform(0.5, 0.9) : uniform(0.3, 0.5);
        const double n = std::floor(uniform(2, 4)), dur = uniform(1.6, 2.4);
        carry(dur, [this, a, axis, amp, n](double u) {
          const double w = std::sin(kPi * u);
          return moved(a, rot_axis(axis, amp * w * std::sin(2 * kPi * n * u)), {0, 0, 0});
        });
      } else {
        // Strokes back and forth (cutting, brushing, peeling).
        const double amp = uniform(0.025, 0.045), n = std::floor(uniform(2, 5)), dur = uniform(1.5, 2.2);
        const V3 up{0, 0, 1};
        carry(dur, [this, a, horizontal, up, amp, n](double u) {
          const double w = std::sin(kPi * u), ph = 2 * kPi * n * u;
          return moved(a, M3{}, (horizontal * std::sin(ph) + up * (0.3 * (1 - std::cos(ph)))) * (amp * w));
        });
      }
      break;
    }
    default:
      throw Error("manipulate: not a manipulation: " + std::string(action_name(step.action)));
  }
}

void Run::pass(Side giver, Side taker) {
  // Bring the object between the hands, the other hand takes it, the first lets go and withdraws.
  const ObjState a = frames_.back().obj;
  const V3 c = object_center();
  V3 target{uniform(-0.04, 0.04), uniform(-0.08, 0.02), std::max(min_center_height(), c.z)};
  ObjState b = moved(a, rot_z(uniform(-0.3, 0.3)), target - c);
  carry(duration_for(norm(target - c), uniform(0.6, 1.1), 0.8, 1.4), rigid(a, b));
  const ObjState o = frames_.back().obj;
  const auto& held = gh(hold_[idx(giver)]);
  auto free_of_giver = [&](int e) { return hands_gap(held, d_.entries[e].hands[0], o) > 0.015; };
  int e = choose(d_.entries_of(GraspKind::power, idx(taker)), o, free_of_giver);
  if (e < 0) e = choose(d_.entries_of(GraspKind::precision, idx(taker)), o, free_of_giver);
  if (e < 0) {  // no clean hand-over grasp: the one farthest from the giver's hand
    double best = -1;
    for (int c2 : d_.entries_of(GraspKind::power, idx(taker))) {
      double gap = hands_gap(held, d_.entries[c2].hands[0], o);
      if (gap > best) best = gap, e = c2;
    }
  }
  check(e >= 0, "sequence " + plan_.id + ": no " + side_str(taker) + "-hand grasp of '" + d_.object->name() + "' to pass to");
  std::array<Hold, 2> holds{};
  holds[idx(taker)] = {e, 0};
  reach_and_close(holds);
  release({giver});
  retreat({giver});
}

// Opening or closing: both hands take the lid grasp whose lid hand can turn the lid farthest
// toward `target` without going deeper than 2 mm into the object (checked at ten angles of the
// sweep; then the base hand that stays out of the lid's way longest, then shallower, then more
// natural). The base hand steadies the object while the lid turns; when the lid would sweep into
// it, it lets go and withdraws first and the lid hand turns the lid the rest of the way alone.
Run::LidChoice Run::choose_lid(double from, double target) const {
  const ObjState& o = frames_.back().obj;
  LidChoice best;
  double best_cost = 1e18;
  for (int e : d_.entries_of(GraspKind::lid)) {
    const auto& base = d_.entries[e].hands[0];
    const auto& top = d_.entries[e].hands[1];
    double worst = entry_fit(e, from).depth, lid_reach = 0, base_reach = 0;
    bool base_clear = true;
    for (int k = 1; k <= kLidChecks; ++k) {
      const double angle = from + (target - from) * k / kLidChecks;
      const double depth = hand_fit(top, angle).depth;
      if (depth > 0.002) break;
      worst = std::max(worst, depth);
      lid_reach = static_cast<double>(k) / kLidChecks;
      if (base_clear && hand_fit(base, angle).depth <= 0.002) base_reach = lid_reach;
      else base_clear = false;
    }
    const double cost = 10.0 * (1.0 - lid_reach) + 0.5 * (1.0 - base_reach) + worst - 1e-3 * entry_score(e, o);
    if (cost < best_cost) best_cost = cost, best = {e, lid_reach, base_reach};
  }
  check(best.entry >= 0, "sequence " + plan_.id + ": no lid grasp of '" + d_.object->name() + "'");
  best.lid_reach = std::max(best.lid_reach, 1.0 / kLidChecks);
  return best;
}

std::pair<Side, Side> Run::take_lid(const LidChoice& c) {
  const auto& hands = d_.entries[c.entry].hands;
  std::array<Hold, 2> holds{};
  for (int h = 0; h < 2; ++h) holds[idx(hands[h].side)] = {c.entry, h};
  reach_and_close(holds);
  return {hands[0].side, hands[1].side};
}

void Run::lid(const ScriptStep& step, double target) {
  const double from = frames_.back().obj.angle;
  const LidChoice c = choose_lid(from, target);
  const auto [base_side, top_side] = take_lid(c);
  const double to = from + (target - from) * c.lid_reach;
  if (c.base_reach >= c.lid_reach) {
    sweep_lid(from, to);
    release(step.hands);
    retreat(step.hands);
    return;
  }
  // The base hand steadies the object while the lid is clear of it, then gets out of the way.
  const double safe = from + (target - from) * std::max(0.0, c.base_reach - 1.0 / kLidChecks);
  if (std::abs(safe - from) > 0.05) sweep_lid(from, safe);
  release({base_side});
  retreat({base_side});
  sweep_lid(frames_.back().obj.angle, to);
  release({top_side});
  retreat({top_side});
}

// Working an open lid: both hands take it, turn it 45-80% of the way closed and open again two
// or three times (the base hand leaves first when the lid would reach it), let go and withdraw.
void Run::work_lid(const ScriptStep& step) {
  const double from = frames_.back().obj.angle;
  const double target = from - (from - d_.range[0]) * uniform(0.45, 0.8);
  const LidChoice c = choose_lid(from, target);
  const auto [base_side, top_side] = take_lid(c);
  const bool alone = c.base_reach < c.lid_reach;
  if (alone) {
    release({base_side});
    retreat({base_side});
  }
  const double to = from + (target - from) * c.lid_reach;
  const int cycles = 2 + pick(2);
  for (int k = 0; k < cycles; ++k) {
    sweep_lid(from, to, 0.5);
    sweep_lid(to, from, 0.5);
  }
  const std::vector<Side> still = alone ? std::vector<Side>{top_side} : step.hands;
  release(still);
  retreat(still);
}

// Typing on an open laptop: both hands travel to the keyboard and rest there palm down, then the
// fingers strike keys in turn (a finger lifts 1-2 cm and comes down again, 3-6 strikes a second
// per hand) while the wrists drift slowly along the rows, for 2-4 s; then both withdraw.
void Run::type_on(const ScriptStep& step) {
  const ObjState o = frames_.back().obj;
  check(d_.traits.keyboard, "sequence " + plan_.id + ": '" + d_.object->name() + "' has no keyboard to type on");
  HandState key[2];
  std::array<HandPath, 2> go{};
  double t_go = 0;
  for (Side side : step.hands) {
    const int s = idx(side);
    const double yaw = (s == idx(Side::kRight) ? 1 : -1) * uniform(0.1, 0.3);  // wrists turned in a little
    key[s] = typing_pose(s, o, uniform(-0.01, 0.01), yaw);
    const HandState a = start_of(s);
    const Travel tr = travel(s, a, key[s], near_[s], Hold{});
    go[s] = tr.path;
    t_go = std::max(t_go, travel_time(tr, a, key[s], 0.9, 1.5));
    near_[s] = {};
  }
  phase(t_go, nullptr, go);

  // Strikes: (time in [0,1] of the phase, finger chain 0-3: index, middle, pinky, ring; height).
  struct Strike {
    double at, lift;
    int chain;
  };
  const double duration = uniform(2.0, 4.0);
  std::array<HandPath, 2> typing{};
  for (Side side : step.hands) {
    const int s = idx(side);
    std::vector<Strike> strikes;
    const double rate = uniform(3.0, 6.0);  // per second
    for (double t = uniform(0.0, 0.3); t < duration - 0.2; t += uniform(0.5, 1.5) / rate)
      strikes.push_back({t / duration, uniform(0.25, 0.45), pick(4)});
    const double wander = uniform(0.005, 0.02), wander_hz = uniform(0.2, 0.5), phase0 = uniform(0, 2 * kPi);
    const HandState rest = key[s];
    const V3 across = frames_.back().obj.pose.R * V3{0, 0, 1};  // along the rows
    const double strike_u = 0.2 / duration;                       // one strike lasts 0.2 s
    typing[s] = [rest, strikes, across, wander, wander_hz, phase0, duration, strike_u](double u) {
      HandState h = rest;
      const double t = u * duration;
      const double ramp = std::min(1.0, std::min(t, duration - t) / 0.3);
      h.pose.t = h.pose.t + across * (wander * ramp * std::sin(2 * kPi * wander_hz * t + phase0));
      for (const Strike& k : strikes) {
        const double v = (u - k.at) / strike_u;
        if (v <= 0 || v >= 1) continue;
        const double bump = 0.5 * (1 - std::cos(2 * kPi * v));  // up and down again
        const int mcp = 1 + 3 * k.chain;
        h.angles[3 * mcp + 2] -= k.lift * bump;            // the finger lifts at its knuckle
        h.angles[3 * (mcp + 1) + 2] -= 0.5 * k.lift * bump;  // and straightens a little
      }
      return h;
    };
  }
  phase(duration, nullptr, typing);
  retreat(step.hands);
}

HandState Run::typing_pose(int s, const ObjState& o, double lateral, double yaw) const {
  // Canonical -x is the laptop's front and +z the typist's right; y is up from the base.
  const double sign = s == idx(Side::kRight) ? 1 : -1;
  const double x = d_.keys_x[0] + 0.45 * (d_.keys_x[1] - d_.keys_x[0]);
  const double zc = 0.5 * (d_.keys_z[0] + d_.keys_z[1]), half = 0.5 * (d_.keys_z[1] - d_.keys_z[0]);
  const V3 spot = o.pose.R * V3{x, d_.keys_y, zc + sign * 0.45 * half + lateral} + o.pose.t;
  // The hand turned with the laptop: its yaw away from rest, plus a little inward.
  const M3 M = o.pose.R * d_.rest_rotation.t();
  const double laptop_yaw = std::atan2(M.m[1][0] - M.m[0][1], M.m[0][0] + M.m[1][1]);
  HandState h{{rot_z(laptop_yaw + yaw) * d_.home_rotation[s], {0, 0, 0}}, d_.relaxed};
  // The centroid of the hand's sample over the spot, then lowered until it is 2 mm above the keys.
  V3 c{0, 0, 0};
  for (const V3& v : d_.relaxed_samples[s]) c = c + v;
  c = h.pose.R * (c * (1.0 / static_cast<double>(d_.relaxed_samples[s].size())));
  h.pose.t = {spot.x - c.x, spot.y - c.y, spot.z + d_.home_height[s]};
  for (int k = 0; k < 3; ++k) h.pose.t.z -= rest_clearance(s, h, o) - 0.002;
  return h;
}

// The lid turns from `from` to `to` with the hands holding it (minimum jerk, its free edge moving
// at about 0.25-0.45 m/s at the peak, at least min_s seconds).
void Run::sweep_lid(double from, double to, double min_s) {
  const ObjState a = frames_.back().obj;
  carry(duration_for(std::abs(to - from) * 0.15, uniform(0.25, 0.45), min_s, 1.8), [a, from, to](double u) {
    ObjState s = a;
    s.angle = from + (to - from) * min_jerk(u);
    return s;
  });
}

// The object's first pose: upright on the table, turned about z so that the first grasp is
// natural for the person; and the hands' home poses beside it.
void Run::choose_start_pose(const ScriptStep& first) {
  ObjState o;
  o.angle = d_.range[0];
  const double x0 = uniform(-0.05, 0.05), y0 = uniform(-0.03, 0.05);
  auto at_yaw = [&](double yaw) {
    ObjState s = o;
    s.pose.R = rot_z(yaw) * d_.rest_rotation;
    V3 c = s.pose.R * d_.center;
    s.pose.t = {x0 - c.x, y0 - c.y, d_.rest_height};
    return s;
  };
  const V3 c{x0, y0, 0};
  for (int s = 0; s < 2; ++s) {
    const double sign = s == idx(Side::kRight) ? 1 : -1;
    const double yaw = sign * uniform(0.1, 0.35);  // wrists turned a little toward the middle
    home_[s].R = rot_z(yaw) * d_.home_rotation[s];
    home_[s].t = {c.x + sign * (d_.radius_xy + uniform(0.1, 0.2)), c.y - d_.radius_xy - uniform(0.2, 0.3), d_.home_height[s]};
  }
  std::vector<int> cands;
  if (first.action == Action::open || first.action == Action::close) cands = d_.entries_of(GraspKind::lid);
  else if (first.hands.size() == 2) cands = d_.entries_of(GraspKind::two_hand);
  else cands = one_hand_entries(first.hands[0]);
  double best_yaw = uniform(0, 2 * kPi);
  if (!cands.empty()) {
    const int e = cands[pick(static_cast<int>(cands.size()))];
    double best = -1e9;
    for (int k = 0; k < 36; ++k) {
      const double yaw = k * kPi / 18;
      const double sc = entry_score(e, at_yaw(yaw));
      if (sc > best) best = sc, best_yaw = yaw;
    }
    best_yaw += uniform(-0.15, 0.15);
  }
  o = at_yaw(best_yaw);

  Frame f;
  f.obj = o;
  for (int s = 0; s < 2; ++s) {
    f.hand[s] = home_state(s);
    f.idle[s] = true;
    anchor_[s] = f.hand[s];
    rest_[s] = {f.hand[s], f.hand[s], 0, 1, frames_for_s(uniform(0.1, 0.6)), 0.0};
    auto& dr = drift_[s];
    for (int k = 0; k < 6; ++k) {
      dr.amp[k] = k < 3 ? uniform(0.003, 0.008) : uniform(0.01, 0.025);
      dr.freq[k] = uniform(0.2, 0.6);
      dr.phase[k] = uniform(0, 2 * kPi);
    }
    dr.amp[2] *= 0.4;  // the wrist barely rises and sinks while the hand rests on the table
    drift_axis_[s] = unit({uniform(-1, 1), uniform(-1, 1), uniform(-1, 1)});
  }
  frames_.push_back(f);
}

void Run::play() {
  const Script& script = plan_.script;
  check(!script.steps.empty(), "sequence " + plan_.id + ": empty script");
  choose_start_pose(script.steps[0]);
  for (size_t i = 0; i < script.steps.size(); ++i) {
    const ScriptStep& step = script.steps[i];
    const int64_t start = static_cast<int64_t>(frames_.size()) - 1;
    const ObjState o = frames_.back().obj;
    switch (step.action) {
      case Action::approach: {
        // Wait at the pre-grasp pose of the grasp the next step needs.
        const Side s = step.hands[0];
        ScriptStep need = i + 1 < script.steps.size() ? script.steps[i + 1] : ScriptStep{Action::grasp, {s}};
        if (need.action == Action::retreat) need = {Action::grasp, {s}};
        auto holds = plan_grasp(need, o);
        Hold h = holds[idx(s)];
        check(h.entry >= 0, "sequence " + plan_.id + ": no grasp to approach with");
        HandState a = start_of(idx(s)), b = pregrasp(h, o);
        std::array<HandPath, 2> go{};
        const Travel tr = travel(idx(s), a, b, near_[idx(s)], h);
        go[idx(s)] = tr.path;
        near_[idx(s)] = h;
        phase(travel_time(tr, a, b, 1.1, 1.7), nullptr, go);
        break;
      }
      case Action::grasp:
        reach_and_close(plan_grasp(step, o));
        break;
      case Action::lift: {
        bool holding = true;
        for (Side s : step.hands) holding = holding && hold_[idx(s)].entry >= 0;
        if (!holding) reach_and_close(plan_grasp(step, o));
        const ObjState a = frames_.back().obj;
        const V3 c = object_center();
        const double h = uniform(0.15, 0.35);  // captured lifts: 0.1-0.5 m (hoi-facts.md)
        V3 target{c.x * 0.8, c.y - uniform(0.03, 0.12), std::max(min_center_height(), c.z + h)};
        carry(duration_for(norm(target - c), uniform(0.7, 1.1), 0.7, 1.5), rigid(a, moved(a, M3{}, target - c)));
        break;
      }
      case Action::put_down: put_down(); break;
      case Action::release: release(step.hands); break;
      case Action::retreat: retreat(step.hands); break;
      case Action::rotate:
        if (frames_.back().obj.pose.t.z <= d_.rest_height + 1e-6) {  // on the table: turn it in place
          const ObjState a = frames_.back().obj;
          carry(uniform(1.0, 1.6), rigid(a, moved(a, rot_z((uniform(0, 1) < 0.5 ? -1 : 1) * uniform(0.8, 1.8)), {0, 0, 0})));
        } else {
          manipulate_repeatedly(step);
        }
        break;
      case Action::move:
      case Action::turn_over:
      case Action::shake:
      case Action::tilt:
      case Action::inspect:
      case Action::use: manipulate_repeatedly(step); break;
      case Action::pass: pass(step.hands[0], step.hands[1]); break;
      case Action::open: lid(step, d_.range[0] + (d_.range[1] - d_.range[0]) * uniform(0.85, 1.0)); break;
      case Action::close: lid(step, d_.range[0]); break;
      case Action::work_lid: work_lid(step); break;
      case Action::type_on: type_on(step); break;
    }
    if (i + 1 < script.steps.size()) pause(uniform(pause_[0], pause_[1]));  // none while holding on the table
    spans_.push_back({start == 0 ? 0 : start + 1, static_cast<int64_t>(frames_.size())});
  }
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
  return data::HoiSequence::from_components(rot[0], trans[0], rot[1], trans[1], c.angle, c.R, c.t, d.object->name(), fps);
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
      if (f.held[s]) held[{f.grasp[s][0], f.grasp[s][1], static_cast<float>(f.obj.angle)}].push_back(t);
      else free_frames.push_back(t);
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
std::vector<V3> hand_frame_samples(const hand::HandModel& model, const torch::Tensor& angles) {
  auto rot = hand_joint_rotations(model.anatomy(), angles.to(torch::kFloat32).unsqueeze(0), torch::eye(3).unsqueeze(0));
  auto verts = model.forward(rot).vertices[0];
  auto sub = verts.index({torch::indexing::Slice(0, torch::indexing::None, 8)}).to(torch::kFloat64).contiguous();
  const double* p = sub.data_ptr<double>();
  std::vector<V3> out;
  for (int64_t i = 0; i < sub.size(0); ++i) out.push_back({p[3 * i], p[3 * i + 1], p[3 * i + 2]});
  return out;
}

}  // namespace

SequenceBuilder::SequenceBuilder(std::shared_ptr<const objects::Object> object, std::shared_ptr<const GraspLibrary> grasps,
                                 const hand::HandModel& left, const hand::HandModel& right)
    : d_(std::make_unique<Data>()) {
  check(object != nullptr && grasps != nullptr, "SequenceBuilder: needs an object and its grasp library");
  check(grasps->object_name() == object->name(),
        "SequenceBuilder: grasps of '" + grasps->object_name() + "' given for object '" + object->name() + "'");
  check(left.side() == Side::kLeft && right.side() == Side::kRight, "SequenceBuilder: pass the left hand model, then the right");
  torch::NoGradGuard no_grad;
  Data& d = *d_;
  d.object = object;
  d.models[0] = &left;
  d.models[1] = &right;
  d.rest_rotation = from_mat3f(object->rest_rotation());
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
        "SequenceBuilder: the grasp library of '" + object->name() + "' has no power grasp for one of the hands; "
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
  d.home_rotation[idx(Side::kRight)] = from_columns({0, -1, 0}, {0, 0, 1}, {-1, 0, 0});
  d.home_rotation[idx(Side::kLeft)] = from_columns({0, 1, 0}, {0, 0, 1}, {1, 0, 0});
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
    for (int64_t t = 0; t < T; ++t) out.idle[s][static_cast<size_t>(t)] = frames[static_cast<size_t>(t)].idle[s] ? 1 : 0;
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
