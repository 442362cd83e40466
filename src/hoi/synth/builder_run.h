// The sequence builder's inside, shared by its three files (builder.cpp: the object's shared
// data and the sequence out; builder_reach.cpp: the hands' phases, travel, grasps, closing and
// letting go; builder_play.cpp: a script's actions). Only those files include it. Poses are plain
// double-precision numbers (geometry/rigid.h); LibTorch only for the hand model, signed distances
// and the final tensors.
#pragma once
#include <torch/types.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <functional>
#include <optional>
#include <random>
#include <string>
#include <vector>

#include "hoi/geometry/rigid.h"
#include "hoi/synth/builder.h"
#include "hoi/synth/hold.h"
#include "hoi/synth/trajectory.h"

namespace hoi::synth {
namespace build {

using geometry::Mat3d;
using geometry::Vec3d;
using hand::Side;
using Pose = geometry::Posed;
constexpr double kPi = 3.14159265358979323846;
constexpr int kNumAngles = 48;  // 16 joints x (twist, spread, bend)

// The unit vector along a (+z for a zero vector), and rotations about an axis and about z.
inline Vec3d unit(const Vec3d& a) { return geometry::direction(a); }
inline Mat3d rot_axis(const Vec3d& axis, double angle) { return geometry::rotation_about_unit(unit(axis), angle); }
inline Mat3d rot_z(double angle) { return rot_axis({0, 0, 1}, angle); }

using Angles = std::array<double, kNumAngles>;
inline Angles lerp(const Angles& a, const Angles& b, double s) {
  Angles r{};
  for (int i = 0; i < kNumAngles; ++i) r[i] = a[i] + (b[i] - a[i]) * s;
  return r;
}

// ---------------------------------------------------------------------------------------------
// Poses of one frame.

struct HandState {
  Pose pose;  // global orientation, wrist (HandModel translation)
  Angles angles{};
};
struct ObjState {
  Pose pose;
  double angle = 0;  // articulation
};
struct Frame {
  ObjState obj;
  HandState hand[2];
  bool held[2] = {false, false};         // attached to the object this frame
  bool idle[2] = {false, false};         // resting: no action, not holding, not waiting at a pre-grasp pose
  int grasp[2][2] = {{-1, 0}, {-1, 0}};  // the entry and hand of the grasp holding, when held
};

inline HandState interpolate(const HandState& a, const HandState& b, double s) {
  return {rigid_between(a.pose, b.pose, s), lerp(a.angles, b.angles, s)};
}

inline int idx(Side s) { return static_cast<int>(s); }
inline const char* side_str(Side s) { return s == Side::kLeft ? "left" : "right"; }

}  // namespace build

// What every sequence of one object shares.
struct SequenceBuilder::Data {
  using Vec3d = build::Vec3d;
  using Mat3d = build::Mat3d;
  using Pose = build::Pose;
  using Angles = build::Angles;
  using Side = build::Side;
  struct GraspHand {
    Side side = Side::kRight;
    int part = 0;
    Pose pose;       // in the part frame
    Vec3d approach;  // part frame, unit
    double clearance = 0;
    Angles angles{}, open{};
    std::vector<Vec3d> samples;       // every 8th hand vertex at the grasp, part frame (collision tests)
    torch::Tensor vertices;           // [V, 3] float32, every hand vertex at the grasp, part frame
    std::vector<Vec3d> open_samples;  // every 8th vertex of the open pre-grasp hand, hand frame
  };
  struct Entry {
    GraspKind kind = GraspKind::power;
    std::vector<GraspHand> hands;
  };

  std::shared_ptr<const objects::Object> object;
  const hand::HandModel* models[2] = {nullptr, nullptr};
  ObjectTraits traits;
  std::vector<Entry> entries;
  Mat3d rest_rotation;
  double rest_height = 0;
  Vec3d center;          // canonical bounding-box centre
  double radius = 0;     // of the canonical points about `center`
  double radius_xy = 0;  // horizontal half-extent at rest
  std::array<float, 2> range{0, 0};
  Mat3d home_rotation[2];
  double home_height[2] = {0, 0};
  Angles relaxed{};  // fingers of a hand at rest on the table
  // The base's top face where typing hands go (keyboard objects): canonical x from the front
  // edge to the hinge, the face's height y, and its z extent (left to right as the typist sees it).
  double keys_x[2] = {0, 0}, keys_y = 0, keys_z[2] = {0, 0};
  std::vector<Vec3d> relaxed_samples[2];  // every 8th vertex of the relaxed hand, hand frame

  std::vector<int> entries_of(GraspKind kind, int side = -1) const {
    std::vector<int> out;
    for (size_t i = 0; i < entries.size(); ++i)
      if (entries[i].kind == kind && (side < 0 || build::idx(entries[i].hands[0].side) == side))
        out.push_back(static_cast<int>(i));
    return out;
  }
};

namespace build {

using Data = SequenceBuilder::Data;

// World pose of a part for the object state, and of a hand holding it with a grasp (hold.h).
inline Pose part_pose(const ObjState& o, int part) { return part_world_pose(part, o.pose, o.angle); }
inline Pose hand_world(const Data::GraspHand& g, const ObjState& o) {
  return hand_world_pose(g.pose, g.part, o.pose, o.angle);
}

inline Vec3d approach_world(const Data::GraspHand& g, const ObjState& o) { return part_pose(o, g.part).R * g.approach; }

// How natural a hand pose is for a person sitting at -y: the forearm (from the wrist toward the
// elbow) pointing at the shoulder of its side scores 1, pointing away -1.
inline double naturalness(Side side, const Pose& hand) {
  const Vec3d forearm_canonical = side == Side::kRight ? Vec3d{1, 0, 0} : Vec3d{-1, 0, 0};
  const Vec3d shoulder = side == Side::kRight ? Vec3d{0.2, -0.5, 0.35} : Vec3d{-0.2, -0.5, 0.35};
  return dot(hand.R * forearm_canonical, unit(shoulder - hand.t));
}

// The playing of one script: a growing list of frames and what each hand is doing.
class Run {
 public:
  Run(const Data& d, const PlannedSequence& plan, const BuildOptions& options, double time_scale)
      : d_(d),
        plan_(plan),
        rng_(plan.seed),
        fps_(options.fps),
        scale_(time_scale),
        pause_{options.pause_min_s, options.pause_max_s},
        repeats_(options.max_repeats) {}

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
  Vec3d drift_offset(int s, int64_t f) const {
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
  void phase(double duration_s, const ObjPath& obj, const std::array<HandPath, 2>& hands);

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
  Travel travel(int s, const HandState& a, const HandState& b, const Hold& from, const Hold& to) const;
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
  static Vec3d bezier(const Vec3d& p0, const Vec3d& p1, const Vec3d& p2, const Vec3d& p3, double s) {
    const double r = 1 - s;
    return p0 * (r * r * r) + p1 * (3 * r * r * s) + p2 * (3 * r * s * s) + p3 * (s * s * s);
  }
  // How far (m) the rigid hand sample comes closer than kPathClearance to the object, or below the
  // table, along a path (0 or less: clear).
  static constexpr double kPathClearance = 0.006;
  double path_depth(const HandState& a, const HandState& b, const Vec3d& c1, const Vec3d& c2,
                    const std::vector<Vec3d>& samples, const ObjState& o) const;
  // Duration of a reach or withdrawal along `t`: minimum-jerk with a peak wrist speed of
  // v_lo..v_hi m/s (captured reaches peak at 1-1.7 m/s, hoi-facts.md).
  double travel_time(const Travel& t, const HandState& a, const HandState& b, double v_lo, double v_hi) {
    const double dist = t.length_m + 0.05 * angle_between(a.pose.R, b.pose.R);
    return duration_for(dist, uniform(v_lo, v_hi), 0.4, 1.6);
  }

  Vec3d object_center() const { return frames_.back().obj.pose.R * d_.center + frames_.back().obj.pose.t; }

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
  double entry_score(int e, const ObjState& o) const;
  // How an entry's hands sit on the object at another articulation angle than the one its grasps
  // were made at (0): the deepest vertex, and whether every hand still touches (a hand that held
  // the closed lid may hold nothing once it is open).
  struct Fit {
    double depth = 0;
    bool touching = true;
  };
  Fit entry_fit(int e, double angle) const;
  // Smallest distance between the sampled vertices of two grasp hands on the object.
  double hands_gap(const Data::GraspHand& a, const Data::GraspHand& b, const ObjState& o) const;
  // Picks one of the best-scoring candidates (a little randomness among the top three). With the
  // lid away from its closed angle, candidates deeper than 2 mm or no longer touching are skipped;
  // when that leaves none, the shallowest touching one (or the shallowest) is used.
  int choose(std::vector<int> candidates, const ObjState& o, const std::function<bool(int)>& ok = nullptr);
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
  ObjState moved(const ObjState& o, const Mat3d& delta, const Vec3d& shift) const {
    const Vec3d c = o.pose.R * d_.center + o.pose.t;
    ObjState r = o;
    r.pose.R = delta * o.pose.R;
    r.pose.t = c + delta * (o.pose.t - c) + shift;
    return r;
  }
  ObjPath rigid(const ObjState& a, const ObjState& b, std::function<double(double)> profile = min_jerk) const {
    return [a, b, profile](double u) {
      ObjState o = a;
      o.pose = rigid_between(a.pose, b.pose, profile(u));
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
  Hold hold_[2];  // what each hand holds (entry -1: nothing)
  Hold near_[2];  // the grasp a hand waits at the pre-grasp pose of (after approach/release)
  Pose home_[2];
  HandState anchor_[2];
  int64_t anchor_frame_[2] = {0, 0};
  Drift drift_[2];
  Vec3d drift_axis_[2];
  Rest rest_[2];
  std::optional<ObjState> landing_;  // where a put_down being played sets the object (resting hands keep clear)
  double pause_[2] = {0.1, 0.5};
  int repeats_ = 1;
};

}  // namespace build
}  // namespace hoi::synth
