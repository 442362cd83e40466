// Tests of the sequence builder: determinism, a held object keeping its pose in the holding hand,
// the object resting on the table whenever no hand holds it, no slip, shallow penetration, lengths
// within the limits, manifest lines that validate, and captions that name exactly the hands
// measured in contact. Everything is re-measured here with measure::pose_sequence/measure_frames.
#include <gtest/gtest.h>

#include <set>

#include "hoi/measure/contact.h"
#include "hoi/objects/library.h"
#include "hoi/synth/builder.h"
#include "hoi/synth/caption.h"
#include "hoi/synth/hold.h"
#include "test_support.h"

namespace {

namespace hs = hoi::synth;
namespace hd = hoi::data;
using hoi::hand::Side;
using hoi::test_support::webxr;

const hoi::objects::ObjectLibrary& objects() {
  static const hoi::objects::ObjectLibrary lib;
  return lib;
}

hs::GraspOptions test_grasp_options() {
  hs::GraspOptions o;
  o.candidates = 8;
  o.steps = 100;
  o.grasps_per_kind = 4;
  o.use_cache = false;
  return o;
}

const hs::SequenceBuilder& builder(const std::string& name) {
  static std::map<std::string, std::unique_ptr<hs::SequenceBuilder>> builders;
  auto& b = builders[name];
  if (!b) {
    auto obj = objects().get(name);
    auto lib = hs::GraspLibrary::build(*obj, webxr(Side::kLeft), webxr(Side::kRight), test_grasp_options());
    b = std::make_unique<hs::SequenceBuilder>(obj, lib, webxr(Side::kLeft), webxr(Side::kRight));
  }
  return *b;
}

hs::PlannedSequence planned(const std::string& object, const std::string& script_key, uint64_t seed) {
  hs::PlannedSequence p;
  p.id = "train_000001";
  p.split = "train";
  p.object = builder(object).traits();
  p.seed = seed;
  std::stringstream ss(script_key);
  for (std::string step; std::getline(ss, step, ',');) {
    const auto colon = step.find(':');
    hs::ScriptStep st{hs::parse_action(step.substr(0, colon)), {}};
    for (char c : step.substr(colon + 1)) st.hands.push_back(c == 'L' ? Side::kLeft : Side::kRight);
    p.script.steps.push_back(st);
  }
  hs::check_script(p.object, p.script);
  return p;
}

// A spread of scripts: every kind of action and hand change for the mug.
const std::vector<std::string>& mug_scripts() {
  static const std::vector<std::string> s = {
      "lift:R,tilt:R,pass:RL,put_down:L",      "approach:R,grasp:R,rotate:R,release:R",
      "lift:L,shake:L,turn_over:L,put_down:L", "lift:R,use:R,inspect:R,move:R",
      "grasp:R,release:R,retreat:R,lift:L",
  };
  return s;
}

bool held_by(const hs::BuiltSequence& b, int64_t t, Side s) {
  for (const auto& h : b.held)
    if (t >= h.start && t < h.end && std::find(h.hands.begin(), h.hands.end(), s) != h.hands.end()) return true;
  return false;
}

TEST(SequenceBuilder, SameSeedSameSequence) {
  REQUIRE_WEBXR_ASSETS();
  auto p = planned("mug", mug_scripts()[0], 7);
  auto a = builder("mug").build(p), b = builder("mug").build(p);
  EXPECT_TRUE(torch::equal(a.sequence.frames, b.sequence.frames));
  EXPECT_EQ(hd::to_json(a.info).dump(), hd::to_json(b.info).dump());
  p.seed = 8;
  auto c = builder("mug").build(p);
  EXPECT_FALSE(c.sequence.n_frames() == a.sequence.n_frames() && torch::equal(a.sequence.frames, c.sequence.frames));
}

TEST(SequenceBuilder, HeldObjectKeepsItsPoseInTheHand) {
  REQUIRE_WEBXR_ASSETS();
  for (const auto& key : mug_scripts()) {
    auto b = builder("mug").build(planned("mug", key, 3));
    ASSERT_FALSE(b.held.empty()) << key;
    auto R_o = b.sequence.object_rotation();     // [T,3,3]
    auto t_o = b.sequence.object_translation();  // [T,3]
    for (const auto& span : b.held) {
      for (Side s : span.hands) {
        auto R_h = b.sequence.hand_rotations(s).select(1, 0);  // [T,3,3] global
        auto t_h = b.sequence.hand_translation(s);             // [T,3]
        // Object pose in the hand frame: R_h^T R_o, R_h^T (t_o - t_h).
        auto rel_R = torch::matmul(R_h.transpose(1, 2), R_o).slice(0, span.start, span.end);
        auto rel_t =
            torch::matmul(R_h.transpose(1, 2), (t_o - t_h).unsqueeze(-1)).squeeze(-1).slice(0, span.start, span.end);
        EXPECT_LT((rel_R - rel_R[0]).abs().max().item<float>(), 1e-4f) << key << " held span from " << span.start;
        EXPECT_LT((rel_t - rel_t[0]).abs().max().item<float>(), 1e-4f) << key << " held span from " << span.start;
      }
    }
  }
}

TEST(SequenceBuilder, ObjectRestsOnTheTableWhenNotHeld) {
  REQUIRE_WEBXR_ASSETS();
  const auto& obj = *objects().get("mug");
  for (const auto& key : mug_scripts()) {
    auto b = builder("mug").build(planned("mug", key, 5));
    const auto& seq = b.sequence;
    auto world_t = seq.object_translation() + seq.origin;
    auto pts = obj.posed_points(seq.object_articulation(), seq.object_rotation(), world_t).points;  // [T,P,3]
    auto lowest = std::get<0>(pts.select(2, 2).min(1));                                             // [T]
    int free_frames = 0;
    for (int64_t t = 0; t < seq.n_frames(); ++t) {
      if (held_by(b, t, Side::kLeft) || held_by(b, t, Side::kRight)) continue;
      ++free_frames;
      EXPECT_NEAR(lowest[t].item<float>(), 0.0f, 1.5e-3f) << key << " frame " << t;
      if (t > 0 && !held_by(b, t - 1, Side::kLeft) && !held_by(b, t - 1, Side::kRight))
        EXPECT_LT((world_t[t] - world_t[t - 1]).abs().max().item<float>(), 1e-6f) << key << " moved at " << t;
    }
    EXPECT_GT(free_frames, 0) << key;
  }
}

TEST(SequenceBuilder, MeasuresAgreeWithAnIndependentPosing) {
  REQUIRE_WEBXR_ASSETS();
  const auto& obj = *objects().get("mug");
  for (const auto& key : mug_scripts()) {
    auto b = builder("mug").build(planned("mug", key, 11));
    auto posed = hoi::measure::pose_sequence(b.sequence, webxr(Side::kLeft), webxr(Side::kRight));
    auto m = hoi::measure::measure_frames(posed, obj);
    for (int s = 0; s < 2; ++s) {
      EXPECT_LT((m.penetration_m[s] - b.measures.penetration_m[s]).abs().max().item<float>(), 1e-4f) << key;
      EXPECT_EQ((m.contact[s] != b.measures.contact[s]).sum().item<int64_t>(), 0) << key;
      // Penetration stays shallow: grasps are at most 2 mm deep and reaching closes onto them
      // (the data set's guarantee is a p99 under 5 mm).
      EXPECT_LT(m.penetration_m[s].max().item<float>(), 0.005f) << key;
    }
    // No slip: a held object is within 5 mm of a holding hand in every held frame.
    for (const auto& span : b.held)
      for (int64_t t = span.start; t < span.end; ++t) {
        float best = 1e9f;
        for (Side s : span.hands) best = std::min(best, m.distance_m[static_cast<int>(s)][t].item<float>());
        EXPECT_LE(best, 0.005f) << key << " frame " << t;
      }
  }
}

TEST(SequenceBuilder, CaptionsNameTheHandsMeasuredInContact) {
  REQUIRE_WEBXR_ASSETS();
  for (const auto& key : mug_scripts()) {
    auto b = builder("mug").build(planned("mug", key, 13));
    std::set<Side> touched;
    if (b.info.contact_left) touched.insert(Side::kLeft);
    if (b.info.contact_right) touched.insert(Side::kRight);
    ASSERT_GE(b.info.captions.size(), 3u) << key;
    for (const auto& c : b.info.captions) EXPECT_EQ(hs::hands_named(c), touched) << key << ": " << c;
    // Per-action hands are measured: a pass is touched by both hands, an approach by none.
    for (const auto& a : b.info.actions) {
      if (a.name == "pass") EXPECT_EQ(a.hands.size(), 2u) << key;
      if (a.name == "approach") EXPECT_TRUE(a.hands.empty()) << key;
    }
  }
}

TEST(SequenceBuilder, ManifestLinesValidateAndSpansTileTheSequence) {
  REQUIRE_WEBXR_ASSETS();
  for (const auto& key : mug_scripts()) {
    auto b = builder("mug").build(planned("mug", key, 17));
    b.sequence.validate(key);
    auto info = b.info;
    info.n_frames = b.sequence.n_frames();
    auto back = hd::sequence_info_from_json(hd::to_json(info), key);
    // The played script is the planned one or, when it does not fit, its first actions.
    ASSERT_EQ(back.actions.size(), b.played.steps.size());
    ASSERT_GE(back.actions.size(), 1u);
    EXPECT_EQ(key.rfind(b.played.key(), 0), 0u) << b.played.key();
    EXPECT_EQ(back.extra["script"], b.played.key());
    EXPECT_EQ(back.actions.front().start, 0);
    for (size_t i = 1; i < back.actions.size(); ++i) EXPECT_EQ(back.actions[i].start, back.actions[i - 1].end);
    EXPECT_EQ(back.actions.back().end, b.sequence.n_frames());
    EXPECT_TRUE(back.extra.contains("held"));
  }
}

TEST(SequenceBuilder, LengthsStayWithinTheLimits) {
  REQUIRE_WEBXR_ASSETS();
  hs::BuildOptions o;
  auto shortest = builder("mug").build(planned("mug", "approach:R", 1), o);
  EXPECT_EQ(shortest.sequence.n_frames(), o.min_frames);
  const auto plan = planned("mug", mug_scripts()[0], 1);
  o.max_frames = 800;
  auto whole = builder("mug").build(plan, o);
  ASSERT_EQ(whole.played.key(), plan.script.key());
  // A script that does not fit keeps the whole actions that do, played as fast as before: the
  // same frames, cut after the last action that ends within the limit.
  const int64_t end_of_first_two = whole.info.actions[1].end;
  o.max_frames = static_cast<int>(end_of_first_two + 5);
  auto cut = builder("mug").build(plan, o);
  ASSERT_EQ(cut.played.steps.size(), 2u);
  EXPECT_EQ(cut.info.extra["script"], cut.played.key());
  EXPECT_EQ(cut.info.actions.size(), 2u);
  EXPECT_EQ(cut.sequence.n_frames(), std::max<int64_t>(end_of_first_two, o.min_frames));
  EXPECT_TRUE(torch::equal(cut.sequence.frames, whole.sequence.frames.narrow(0, 0, cut.sequence.n_frames())));
  // Only a first action that alone is too long is played faster.
  o.max_frames = 30;
  auto squeezed = builder("mug").build(planned("mug", "lift:R,tilt:R", 1), o);
  EXPECT_LE(squeezed.sequence.n_frames(), 30);
  EXPECT_EQ(squeezed.played.steps.size(), 1u);
}

// Wrist speeds (m/s) as data stats measures them: centred differences over three frames.
std::vector<double> wrist_speeds(const hs::BuiltSequence& b, Side s) {
  auto p = b.sequence.hand_translation(s).to(torch::kFloat64);
  std::vector<double> v;
  for (int64_t t = 1; t + 1 < p.size(0); ++t) v.push_back((p[t + 1] - p[t - 1]).norm().item<double>() * 20.0 / 2.0);
  return v;
}

TEST(SequenceBuilder, IdleHandsRestOnTheTableAndKeepMoving) {
  REQUIRE_WEBXR_ASSETS();
  for (const std::string key : {"lift:R,use:R,inspect:R,move:R", "approach:L,grasp:L,rotate:L,release:L"}) {
    const auto b = builder("mug").build(planned("mug", key, 4));
    const Side idle_side = key[key.find(':') + 1] == 'R' ? Side::kLeft : Side::kRight;
    const int s = static_cast<int>(idle_side);
    const auto v = wrist_speeds(b, idle_side);
    auto posed = hoi::measure::pose_sequence(b.sequence, webxr(Side::kLeft), webxr(Side::kRight));
    // [T] lowest hand vertex above the table (the pose is relative to the first-frame object)
    const auto lowest = std::get<0>(posed.vertices[s].select(2, 2).min(1)) + b.sequence.origin[2];
    int64_t still = 0, longest_still = 0, idle_frames = 0;
    for (int64_t t = 1; t + 1 < b.sequence.n_frames(); ++t) {
      if (!b.idle[s][t]) continue;
      ++idle_frames;
      // Resting on the table: the lowest vertex within 15 cm of it, never below it.
      EXPECT_LT(lowest[t].item<float>(), 0.15f) << key << " frame " << t;
      EXPECT_GT(lowest[t].item<float>(), -0.002f) << key << " frame " << t;
      still = v[t - 1] < 0.01 ? still + 1 : 0;
      longest_still = std::max(longest_still, still);
    }
    EXPECT_EQ(idle_frames, b.sequence.n_frames() - 2) << key << ": the other hand does nothing else";
    EXPECT_LE(longest_still, 20) << key << ": the idle hand is still for more than a second";
    double sum = 0;
    for (double x : v) sum += x;
    EXPECT_GT(sum / v.size(), 0.02) << key << ": the idle hand hardly moves";
  }
}

TEST(SequenceBuilder, ReachesPeakAtCapturedSpeeds) {
  REQUIRE_WEBXR_ASSETS();
  for (uint64_t seed : {1, 2, 3}) {
    const auto b = builder("mug").build(planned("mug", "lift:R,move:R,put_down:R,release:R,retreat:R", seed));
    const auto v = wrist_speeds(b, Side::kRight);
    const double peak = *std::max_element(v.begin(), v.end());
    EXPECT_GT(peak, 1.0) << seed;
    EXPECT_LT(peak, 2.2) << seed;
    const auto o = b.sequence.object_translation().to(torch::kFloat64);
    double object_peak = 0;
    for (int64_t t = 1; t + 1 < o.size(0); ++t)
      object_peak = std::max(object_peak, (o[t + 1] - o[t - 1]).norm().item<double>() * 10.0);
    EXPECT_GT(object_peak, 0.4) << seed;
    EXPECT_LT(object_peak, 1.6) << seed;
  }
}

TEST(SequenceBuilder, LidsOpenAndCloseWithAHandOnEachPart) {
  REQUIRE_WEBXR_ASSETS();
  const auto& b = builder("box");
  ASSERT_TRUE(b.traits().articulated) << "the box has no lid grasps under the test settings";
  hs::BuildOptions o;
  o.max_frames = 400;  // two lid actions take longer than the default 9.8 s
  auto built = b.build(planned("box", "open:LR,close:LR", 2), o);
  ASSERT_EQ(built.played.steps.size(), 2u);
  auto angle = built.sequence.object_articulation();
  const auto range = objects().get("box")->articulation_range();
  EXPECT_GT(angle.max().item<float>(), range[0] + 0.8f * (range[1] - range[0]));
  EXPECT_NEAR(angle[-1].item<float>(), range[0], 1e-5);
  EXPECT_TRUE(built.info.contact_left && built.info.contact_right);
  auto posed = hoi::measure::pose_sequence(built.sequence, webxr(Side::kLeft), webxr(Side::kRight));
  auto m = hoi::measure::measure_frames(posed, *objects().get("box"));
  for (int s = 0; s < 2; ++s) EXPECT_LT(m.penetration_m[s].max().item<float>(), 0.004f);
}

TEST(SequenceBuilder, RejectsScriptsAndObjectsThatDoNotFit) {
  REQUIRE_WEBXR_ASSETS();
  auto p = planned("mug", "lift:R", 1);
  p.script.steps.push_back({hs::Action::release, {Side::kRight}});  // release while in the air
  EXPECT_NE(hoi::test_support::message_of([&] { builder("mug").build(p); }).find("not possible"), std::string::npos);
  auto q = planned("mug", "lift:R", 1);
  q.object.name = "laptop";
  EXPECT_NE(hoi::test_support::message_of([&] { builder("mug").build(q); }).find("laptop"), std::string::npos);
}

}  // namespace

namespace {

TEST(SequenceBuilder, AnOpenLidIsWorkedBackAndForth) {
  REQUIRE_WEBXR_ASSETS();
  const auto& b = builder("box");
  ASSERT_TRUE(b.traits().articulated);
  hs::BuildOptions o;
  o.max_frames = 800;
  auto built = b.build(planned("box", "open:LR,work_lid:LR", 3), o);
  ASSERT_EQ(built.played.steps.size(), 2u);
  const auto range = objects().get("box")->articulation_range();
  const auto& work = built.info.actions[1];
  auto angle = built.sequence.object_articulation().narrow(0, work.start, work.end - work.start).contiguous();
  const float* a = angle.data_ptr<float>();
  const float open = a[0];
  EXPECT_GT(open, range[0] + 0.8f * (range[1] - range[0]));
  // Turns toward closed and back at least twice: count the descents below the middle.
  int dips = 0;
  bool low = false;
  const float mid = open - 0.3f * (open - range[0]);
  for (int64_t t = 0; t < angle.size(0); ++t) {
    if (!low && a[t] < mid) ++dips, low = true;
    if (low && a[t] > open - 0.02f) low = false;
  }
  EXPECT_GE(dips, 2);
  EXPECT_NEAR(a[angle.size(0) - 1], open, 1e-4);
  auto posed = hoi::measure::pose_sequence(built.sequence, webxr(Side::kLeft), webxr(Side::kRight));
  auto m = hoi::measure::measure_frames(posed, *objects().get("box"));
  for (int s = 0; s < 2; ++s) EXPECT_LT(m.penetration_m[s].max().item<float>(), 0.005f);
  for (const auto& c : built.info.captions) EXPECT_NE(c.find("opens and closes"), std::string::npos) << c;
}

// Typing: after opening, both hands rest on the keyboard (touching it, not inside it), the
// fingers move while the laptop and its lid stay still, and the captions say so.
TEST(SequenceBuilder, AnOpenLaptopIsTypedOn) {
  REQUIRE_WEBXR_ASSETS();
  const auto& b = builder("laptop");
  ASSERT_TRUE(b.traits().keyboard);
  hs::BuildOptions o;
  o.max_frames = 800;
  auto built = b.build(planned("laptop", "open:LR,type:LR", 4), o);
  ASSERT_EQ(built.played.steps.size(), 2u);
  const auto& typing = built.info.actions[1];
  const int64_t n = typing.end - typing.start;
  ASSERT_GT(n, 40);  // 2 s of typing and more
  auto angle = built.sequence.object_articulation().narrow(0, typing.start, n);
  EXPECT_LT((angle.max() - angle.min()).item<float>(), 1e-5f);
  auto obj_t = built.sequence.object_translation().narrow(0, typing.start, n);
  EXPECT_LT((obj_t - obj_t[0]).abs().max().item<float>(), 1e-5f);
  auto posed = hoi::measure::pose_sequence(built.sequence, webxr(Side::kLeft), webxr(Side::kRight));
  auto m = hoi::measure::measure_frames(posed, *objects().get("laptop"));
  for (int s = 0; s < 2; ++s) {
    EXPECT_LT(m.penetration_m[s].max().item<float>(), 0.005f);
    // In contact for most of the action (the reach there and the withdrawal are not).
    auto touching = m.contact[s].narrow(0, typing.start, n).to(torch::kFloat32).mean().item<float>();
    EXPECT_GT(touching, 0.4f) << "side " << s;
    // The fingers strike keys: the finger angles change from frame to frame while typing.
    auto pose = built.sequence.hand_rot6d(s == 0 ? Side::kLeft : Side::kRight)
                    .narrow(0, typing.start, n)
                    .narrow(1, 1, 15)
                    .reshape({n, -1});
    EXPECT_GT((pose.slice(0, 1) - pose.slice(0, 0, -1)).abs().amax(1).gt(1e-3).sum().item<int64_t>(), n / 4);
  }
  for (const auto& c : built.info.captions) EXPECT_NE(c.find("types"), std::string::npos) << c;
  EXPECT_TRUE(built.info.contact_left && built.info.contact_right);
}

}  // namespace

namespace {

// A long script (eight actions, the long profile's options): played whole, spans tiling the
// sequence, the captions naming exactly the hands measured in contact and ending "finally".
TEST(SequenceBuilder, LongScriptsPlayWholeWithCaptionsOfMeasuredHands) {
  REQUIRE_WEBXR_ASSETS();
  hs::BuildOptions o;
  o.min_frames = 60;
  o.max_frames = 800;
  o.pause_min_s = 0.2;
  o.pause_max_s = 0.8;
  o.max_repeats = 4;
  const std::string key = "lift:R,shake:R,pass:RL,move:L,put_down:L,release:L,retreat:L,lift:R";
  auto b = builder("mug").build(planned("mug", key, 21), o);
  ASSERT_EQ(b.played.key(), key);
  EXPECT_GT(b.sequence.n_frames(), 200);  // 10 s and more
  EXPECT_LE(b.sequence.n_frames(), 800);
  ASSERT_EQ(b.info.actions.size(), 8u);
  for (size_t i = 1; i < b.info.actions.size(); ++i) EXPECT_EQ(b.info.actions[i].start, b.info.actions[i - 1].end);
  EXPECT_EQ(b.info.actions.back().end, b.sequence.n_frames());
  std::set<Side> touched;
  for (int s = 0; s < 2; ++s)
    if (b.measures.contact[s].any().item<bool>()) touched.insert(static_cast<Side>(s));
  EXPECT_EQ(touched.size(), 2u);
  for (const auto& c : b.info.captions) {
    EXPECT_EQ(hs::hands_named(c), touched) << c;
    EXPECT_TRUE(c.find("finally") != std::string::npos || c.find("Finally") != std::string::npos ||
                c.find("at the end") != std::string::npos)
        << c;
  }
}

}  // namespace
