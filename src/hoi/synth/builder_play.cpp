// The builder's actions: a script played step by step (manipulations, passing, lids, typing)
// from the object's first pose on.
#include "hoi/synth/builder_run.h"

#include "hoi/core/error.h"

namespace hoi::synth::build {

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
  const Vec3d horizontal{std::cos(yaw_axis), std::sin(yaw_axis), 0};
  switch (step.action) {
    case Action::move: {
      const Vec3d c = object_center();
      const double dir = uniform(0, 2 * kPi), dist = uniform(0.2, 0.4);
      Vec3d target{std::clamp(c.x + dist * std::cos(dir), -0.3, 0.3),
                   std::clamp(c.y + dist * std::sin(dir), -0.15, 0.25),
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
      const Vec3d axis = uniform(0, 1) < 0.5 ? horizontal : Vec3d{0, 0, 1};
      const Vec3d side = axis.z > 0.5 ? horizontal : Vec3d{0, 0, 1};
      const double amp = uniform(0.02, 0.04), hz = uniform(2.0, 3.0), dur = uniform(1.0, 1.5);
      carry(dur, [this, a, axis, side, amp, hz, dur](double u) {
        const double w = std::sin(kPi * u), ph = 2 * kPi * hz * dur * u;
        return moved(a, Mat3d{}, (axis * std::sin(ph) + side * (0.4 * (1 - std::cos(ph)))) * (amp * w * w));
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
      const Vec3d c = object_center();
      Vec3d target{c.x * 0.5, std::max(-0.2, c.y - 0.12), std::max(min_center_height(), c.z + 0.08)};
      Mat3d turn = rot_axis({1, 0, 0}, uniform(-0.5, -0.2)) * rot_z(uniform(-1.2, 1.2));
      carry(uniform(1.4, 2.0), rigid(a, moved(a, turn, target - c)));
      break;
    }
    case Action::use: {
      const std::string& use = d_.traits.use;
      const Vec3d c = object_center();
      if (use == "drinks from it" || use == "takes a bite of it" || use == "holds it to the ear") {
        const bool ear = use == "holds it to the ear";
        Vec3d mouth{ear ? 0.1 : 0.0, -0.3, 0.42};
        const double tip = use == "drinks from it" ? uniform(0.7, 1.1) : 0.0;
        const Vec3d side_axis{1, 0, 0};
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
        const Vec3d axis = vertical ? Vec3d{0, 0, 1} : horizontal;
        const double amp = vertical ? uniform(0.5, 0.9) : uniform(0.3, 0.5);
        const double n = std::floor(uniform(2, 4)), dur = uniform(1.6, 2.4);
        carry(dur, [this, a, axis, amp, n](double u) {
          const double w = std::sin(kPi * u);
          return moved(a, rot_axis(axis, amp * w * std::sin(2 * kPi * n * u)), {0, 0, 0});
        });
      } else {
        // Strokes back and forth (cutting, brushing, peeling).
        const double amp = uniform(0.025, 0.045), n = std::floor(uniform(2, 5)), dur = uniform(1.5, 2.2);
        const Vec3d up{0, 0, 1};
        carry(dur, [this, a, horizontal, up, amp, n](double u) {
          const double w = std::sin(kPi * u), ph = 2 * kPi * n * u;
          return moved(a, Mat3d{}, (horizontal * std::sin(ph) + up * (0.3 * (1 - std::cos(ph)))) * (amp * w));
        });
      }
      break;
    }
    default: throw Error("manipulate: not a manipulation: " + std::string(action_name(step.action)));
  }
}

void Run::pass(Side giver, Side taker) {
  // Bring the object between the hands, the other hand takes it, the first lets go and withdraws.
  const ObjState a = frames_.back().obj;
  const Vec3d c = object_center();
  Vec3d target{uniform(-0.04, 0.04), uniform(-0.08, 0.02), std::max(min_center_height(), c.z)};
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
  check(e >= 0,
        "sequence " + plan_.id + ": no " + side_str(taker) + "-hand grasp of '" + d_.object->name() + "' to pass to");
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
      if (base_clear && hand_fit(base, angle).depth <= 0.002)
        base_reach = lid_reach;
      else
        base_clear = false;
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
    const Vec3d across = frames_.back().obj.pose.R * Vec3d{0, 0, 1};  // along the rows
    const double strike_u = 0.2 / duration;                           // one strike lasts 0.2 s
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
        h.angles[3 * mcp + 2] -= k.lift * bump;              // the finger lifts at its knuckle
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
  const Vec3d spot = o.pose.R * Vec3d{x, d_.keys_y, zc + sign * 0.45 * half + lateral} + o.pose.t;
  // The hand turned with the laptop: its yaw away from rest, plus a little inward.
  const Mat3d M = o.pose.R * d_.rest_rotation.transposed();
  const double laptop_yaw = std::atan2(M.m[1][0] - M.m[0][1], M.m[0][0] + M.m[1][1]);
  HandState h{{rot_z(laptop_yaw + yaw) * d_.home_rotation[s], {0, 0, 0}}, d_.relaxed};
  // The centroid of the hand's sample over the spot, then lowered until it is 2 mm above the keys.
  Vec3d c{0, 0, 0};
  for (const Vec3d& v : d_.relaxed_samples[s]) c = c + v;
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
    Vec3d c = s.pose.R * d_.center;
    s.pose.t = {x0 - c.x, y0 - c.y, d_.rest_height};
    return s;
  };
  const Vec3d c{x0, y0, 0};
  for (int s = 0; s < 2; ++s) {
    const double sign = s == idx(Side::kRight) ? 1 : -1;
    const double yaw = sign * uniform(0.1, 0.35);  // wrists turned a little toward the middle
    home_[s].R = rot_z(yaw) * d_.home_rotation[s];
    home_[s].t = {c.x + sign * (d_.radius_xy + uniform(0.1, 0.2)), c.y - d_.radius_xy - uniform(0.2, 0.3),
                  d_.home_height[s]};
  }
  std::vector<int> cands;
  if (first.action == Action::open || first.action == Action::close)
    cands = d_.entries_of(GraspKind::lid);
  else if (first.hands.size() == 2)
    cands = d_.entries_of(GraspKind::two_hand);
  else
    cands = one_hand_entries(first.hands[0]);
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
      case Action::grasp: reach_and_close(plan_grasp(step, o)); break;
      case Action::lift: {
        bool holding = true;
        for (Side s : step.hands) holding = holding && hold_[idx(s)].entry >= 0;
        if (!holding) reach_and_close(plan_grasp(step, o));
        const ObjState a = frames_.back().obj;
        const Vec3d c = object_center();
        const double h = uniform(0.15, 0.35);  // captured lifts: 0.1-0.5 m (hoi-facts.md)
        Vec3d target{c.x * 0.8, c.y - uniform(0.03, 0.12), std::max(min_center_height(), c.z + h)};
        carry(duration_for(norm(target - c), uniform(0.7, 1.1), 0.7, 1.5), rigid(a, moved(a, Mat3d{}, target - c)));
        break;
      }
      case Action::put_down: put_down(); break;
      case Action::release: release(step.hands); break;
      case Action::retreat: retreat(step.hands); break;
      case Action::rotate:
        if (frames_.back().obj.pose.t.z <= d_.rest_height + 1e-6) {  // on the table: turn it in place
          const ObjState a = frames_.back().obj;
          carry(uniform(1.0, 1.6),
                rigid(a, moved(a, rot_z((uniform(0, 1) < 0.5 ? -1 : 1) * uniform(0.8, 1.8)), {0, 0, 0})));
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

}  // namespace hoi::synth::build
