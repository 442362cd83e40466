// Tests of the sequence builder: determinism, a held object keeping its pose in the holding hand,
// the object resting on the table whenever no hand holds it, no slip, shallow penetration, lengths
// within the limits, manifest lines that validate, and captions that name exactly the hands
// measured in contact. Everything is re-measured here with data::pose_sequence/measure_frames.
#include <gtest/gtest.h>

#include <set>

#include "hoi/data/contact.h"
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
      "lift:R,tilt:R,pass:RL,put_down:L",
      "approach:R,grasp:R,rotate:R,release:R",
      "lift:L,shake:L,turn_over:L,put_down:L",
      "lift:R,use:R,inspect:R,move:R",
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
    auto R_o = b.sequence.object_rotation();                         // [T,3,3]
    auto t_o = b.sequence.object_translation();                      // [T,3]
    for (const auto& span : b.held) {
      for (Side s : span.hands) {
        auto R_h = b.sequence.hand_rotations(s).select(1, 0);        // [T,3,3] global
        auto t_h = b.sequence.hand_translation(s);                   // [T,3]
        // Object pose in the hand frame: R_h^T R_o, R_h^T (t_o - t_h).
        auto rel_R = torch::matmul(R_h.transpose(1, 2), R_o).slice(0, span.start, span.end);
        auto rel_t = torch::matmul(R_h.transpose(1, 2), (t_o - t_h).unsqueeze(-1)).squeeze(-1).slice(0, span.start, span.end);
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
    auto posed = hd::pose_sequence(b.sequence, webxr(Side::kLeft), webxr(Side::kRight));
    auto m = hd::measure_frames(posed, obj);
    for (int s = 0; s < 2; ++s) {
      EXPECT_LT((m.penetration_m[s] - b.measures.penetration_m[s]).abs().max().item<float>(), 1e-4f) << key;
      EXPECT_EQ((m.contact[s] != b.measures.contact[s]).sum().item<int64_t>(), 0) << key;
      // Penetration stays shallow: grasps are at most 2 mm deep and reaching closes onto them.
      EXPECT_LT(m.penetration_m[s].max().item<float>(), 0.004f) << key;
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
    ASSERT_EQ(back.actions.size(), planned("mug", key, 17).script.steps.size());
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
  o.max_frames = 80;
  auto squeezed = builder("mug").build(planned("mug", mug_scripts()[0], 1), o);
  EXPECT_LE(squeezed.sequence.n_frames(), 80);
  EXPECT_GE(squeezed.sequence.n_frames(), 40);
  o.max_frames = 196;
  auto normal = builder("mug").build(planned("mug", mug_scripts()[0], 1), o);
  EXPECT_GT(normal.sequence.n_frames(), squeezed.sequence.n_frames());
}

TEST(SequenceBuilder, LidsOpenAndCloseWithAHandOnEachPart) {
  REQUIRE_WEBXR_ASSETS();
  const auto& b = builder("box");
  ASSERT_TRUE(b.traits().articulated) << "the box has no lid grasps under the test settings";
  auto built = b.build(planned("box", "open:LR,close:LR", 2));
  auto angle = built.sequence.object_articulation();
  const auto range = objects().get("box")->articulation_range();
  EXPECT_GT(angle.max().item<float>(), range[0] + 0.5f * (range[1] - range[0]));
  EXPECT_NEAR(angle[-1].item<float>(), range[0], 1e-5);
  EXPECT_TRUE(built.info.contact_left && built.info.contact_right);
  auto posed = hd::pose_sequence(built.sequence, webxr(Side::kLeft), webxr(Side::kRight));
  auto m = hd::measure_frames(posed, *objects().get("box"));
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
