// The data engine's action scripts and captions: valid, varied, deterministic, and naming exactly
// the hands that touch the object.
#include <gtest/gtest.h>

#include <algorithm>
#include <map>
#include <set>

#include "hoi/core/error.h"
#include "hoi/synth/caption.h"
#include "hoi/synth/script.h"

using namespace hoi::synth;
using hoi::hand::Side;

namespace {

std::vector<ObjectTraits> sample_objects() {
  return {object_traits("mug", false, 0.118f),   object_traits("box", true, 0.34f),
          object_traits("laptop", true, 0.33f),  object_traits("hammer", false, 0.31f),
          object_traits("ketchup", true, 0.21f), object_traits("stanfordbunny", false, 0.15f)};
}

std::vector<CaptionStep> contact_steps(const Script& s) {
  std::vector<CaptionStep> out;
  for (const auto& st : s.steps)
    out.push_back({st.action, st.action == Action::approach ? std::vector<Side>{} : st.hands});
  return out;
}

}  // namespace

TEST(Actions, NamesRoundTripAndUnknownListed) {
  EXPECT_EQ(all_actions().size(), static_cast<size_t>(kNumActions));
  for (Action a : all_actions()) EXPECT_EQ(parse_action(action_name(a)), a);
  try {
    parse_action("juggle");
    FAIL() << "no error";
  } catch (const hoi::Error& e) {
    EXPECT_NE(std::string(e.what()).find("put_down"), std::string::npos);
  }
}

TEST(ObjectTraits, DisplayUseAndTwoHanded) {
  auto bottle = object_traits("waterbottle", false, 0.229f);
  EXPECT_EQ(bottle.display, "water bottle");
  EXPECT_EQ(bottle.use, "drinks from it");
  EXPECT_FALSE(bottle.two_handed);
  EXPECT_TRUE(object_traits("box", true, 0.34f).two_handed);
  EXPECT_FALSE(object_traits("phone", true, 0.105f).two_handed);
  EXPECT_TRUE(object_traits("cube", false, 0.06f).use.empty());
}

TEST(Script, SampledScriptsAreValidVariedAndDeterministic) {
  std::set<Action> seen;
  int long_scripts = 0, total = 0;
  for (const auto& obj : sample_objects()) {
    std::mt19937_64 rng(7);
    for (int i = 0; i < 300; ++i) {
      Script s = sample_script(obj, rng);
      ASSERT_GE(s.steps.size(), 1u);
      ASSERT_LE(s.steps.size(), 4u);
      EXPECT_NO_THROW(check_script(obj, s)) << obj.name << " " << s.key();
      for (const auto& st : s.steps) seen.insert(st.action);
      long_scripts += s.steps.size() >= 3;
      ++total;
      if (obj.two_handed)
        for (const auto& st : s.steps)
          if (st.action == Action::lift) EXPECT_EQ(st.hands.size(), 2u) << s.key();
    }
  }
  EXPECT_GE(seen.size(), 15u);
  EXPECT_GE(long_scripts, total / 4);
  std::mt19937_64 a(42), b(42);
  for (int i = 0; i < 50; ++i)
    EXPECT_EQ(sample_script(sample_objects()[0], a).key(), sample_script(sample_objects()[0], b).key());
}

TEST(Script, InvalidScriptsRejectedWithTheStep) {
  auto mug = object_traits("mug", false, 0.118f);
  Script tilt_first{{{Action::tilt, {Side::kRight}}}};
  try {
    check_script(mug, tilt_first);
    FAIL() << "no error";
  } catch (const hoi::Error& e) {
    EXPECT_NE(std::string(e.what()).find("step 0 (tilt)"), std::string::npos) << e.what();
  }
  Script wrong_hand{{{Action::lift, {Side::kRight}}, {Action::put_down, {Side::kLeft}}}};
  EXPECT_THROW(check_script(mug, wrong_hand), hoi::Error);
  Script open_mug{{{Action::open, {Side::kLeft, Side::kRight}}}};
  EXPECT_THROW(check_script(mug, open_mug), hoi::Error);
  Script ok{
      {{Action::lift, {Side::kRight}}, {Action::pass, {Side::kRight, Side::kLeft}}, {Action::put_down, {Side::kLeft}}}};
  EXPECT_NO_THROW(check_script(mug, ok));
  EXPECT_EQ(ok.key(), "lift:R,pass:RL,put_down:L");
}

TEST(Caption, ExampleReadsAsExpected) {
  auto mug = object_traits("mug", false, 0.118f);
  std::mt19937_64 rng(1);
  auto caps = make_captions(
      mug, {{Action::lift, {Side::kRight}}, {Action::tilt, {Side::kRight}}, {Action::put_down, {Side::kRight}}}, rng,
      3);
  ASSERT_EQ(caps.size(), 3u);
  for (const auto& c : caps) {
    EXPECT_EQ(c.rfind("The right hand ", 0), 0u) << c;
    EXPECT_NE(c.find("the mug"), std::string::npos) << c;
    EXPECT_EQ(c.find("the mug"), c.rfind("the mug")) << "object named once, then 'it': " << c;
    EXPECT_EQ(c.back(), '.');
    EXPECT_EQ(hands_named(c), std::set<Side>{Side::kRight});
  }
  EXPECT_NE(caps[0], caps[1]);
}

TEST(Caption, NamedHandsAgreeWithContactOnSampledScripts) {
  for (const auto& obj : sample_objects()) {
    std::mt19937_64 rng(3);
    for (int i = 0; i < 200; ++i) {
      Script s = sample_script(obj, rng);
      auto steps = contact_steps(s);
      std::set<Side> touched;
      for (const auto& st : steps) touched.insert(st.hands.begin(), st.hands.end());
      auto caps = make_captions(obj, steps, rng, 3);
      ASSERT_GE(caps.size(), 3u) << s.key();
      for (const auto& c : caps) EXPECT_EQ(hands_named(c), touched) << obj.name << " " << s.key() << ": " << c;
    }
  }
}

// Long scripts (up to eight actions): one clause per action in order, the last one introduced by
// "finally" or "at the end", and exactly the touching hands named.
TEST(Caption, LongScriptsNameEveryActionInOrder) {
  for (const auto& obj : sample_objects()) {
    std::mt19937_64 rng(5);
    for (int i = 0; i < 60; ++i) {
      Script s = sample_script(obj, rng, 5, 8);
      auto steps = contact_steps(s);
      std::set<Side> touched;
      for (const auto& st : steps) touched.insert(st.hands.begin(), st.hands.end());
      for (const auto& c : make_captions(obj, steps, rng, 3)) {
        EXPECT_EQ(hands_named(c), touched) << s.key() << ": " << c;
        EXPECT_TRUE(c.find("finally") != std::string::npos || c.find("Finally") != std::string::npos ||
                    c.find("at the end") != std::string::npos)
            << c;
        size_t at = 0;
        for (const auto& st : steps) {
          size_t found = std::string::npos;
          for (std::string vp : verb_phrases(st.action, obj)) {
            // The phrase's words before its first placeholder, searched from where the last one ended.
            vp = vp.substr(0, std::min({vp.find('{'), vp.find(" it"), vp.find(" them")}));
            while (!vp.empty() && vp.back() == ' ') vp.pop_back();
            const size_t p = vp.empty() ? at : c.find(vp, at);
            if (p != std::string::npos) found = std::min(found, p);
          }
          ASSERT_NE(found, std::string::npos) << "no clause for " << action_name(st.action) << " after position " << at
                                              << " in: " << c << " (" << s.key() << ")";
          at = found + 1;
        }
      }
    }
  }
}

TEST(Caption, HandsNamedParsesSubjects) {
  EXPECT_EQ(hands_named("The left hand lifts the cup."), std::set<Side>{Side::kLeft});
  EXPECT_EQ(hands_named("The person opens the box with both hands."), (std::set<Side>{Side::kLeft, Side::kRight}));
  EXPECT_EQ(hands_named("The right hand passes it to the left hand."), (std::set<Side>{Side::kLeft, Side::kRight}));
  EXPECT_TRUE(hands_named("A hand reaches toward the mug.").empty());
  std::mt19937_64 rng(1);
  EXPECT_THROW(make_captions(object_traits("cube", false, 0.06f), {{Action::use, {Side::kRight}}}, rng), hoi::Error);
}

TEST(Script, FavourLongDrawsMoreActionsMoreOften) {
  const auto mug = object_traits("mug", false, 0.118f);
  std::mt19937_64 a(9), b(9);
  std::map<size_t, int> uniform, favoured;
  for (int i = 0; i < 3000; ++i) {
    ++uniform[sample_script(mug, a, 1, 8).steps.size()];
    ++favoured[sample_script(mug, b, 1, 8, true).steps.size()];
  }
  // Uniform: ~375 each; favoured: weight n, 1/36 of the draws for one action, 8/36 for eight.
  EXPECT_NEAR(uniform[1], 375, 80);
  EXPECT_NEAR(uniform[8], 375, 80);
  EXPECT_NEAR(favoured[1], 3000 / 36.0, 40);
  EXPECT_NEAR(favoured[8], 3000 * 8 / 36.0, 100);
  for (const auto& [n, count] : favoured) EXPECT_TRUE(n >= 1 && n <= 8) << n;
}

// A laptop is typed on with its lid open, by both hands; nothing else has a keyboard.
TEST(Script, OnlyAnOpenLaptopIsTypedOn) {
  const auto laptop = object_traits("laptop", true, 0.33f);
  ASSERT_TRUE(laptop.keyboard);
  EXPECT_FALSE(object_traits("box", true, 0.34f).keyboard);
  EXPECT_FALSE(object_traits("mug", false, 0.118f).keyboard);
  const std::vector<Side> both{Side::kLeft, Side::kRight};
  EXPECT_NO_THROW(check_script(laptop, Script{{{Action::open, both}, {Action::type_on, both}}}));
  EXPECT_THROW(check_script(laptop, Script{{{Action::type_on, both}}}), hoi::Error);  // still closed
  EXPECT_THROW(check_script(laptop, Script{{{Action::open, both}, {Action::type_on, {Side::kRight}}}}), hoi::Error);
  EXPECT_THROW(check_script(object_traits("box", true, 0.34f), Script{{{Action::open, both}, {Action::type_on, both}}}),
               hoi::Error);
  EXPECT_EQ(parse_action("type"), Action::type_on);
  std::mt19937_64 rng(5);
  int typed = 0;
  for (int i = 0; i < 300; ++i) {
    const Script s = sample_script(laptop, rng, 1, 8, true);
    bool open = false;
    for (const auto& st : s.steps) {
      if (st.action == Action::open) open = true;
      if (st.action == Action::close) open = false;
      if (st.action == Action::type_on) {
        EXPECT_TRUE(open) << s.key();
        ++typed;
      }
    }
  }
  EXPECT_GT(typed, 10);
}

TEST(Script, LargeLiddedObjectsAreClosedBeforeBothHandsTakeThem) {
  const auto box = object_traits("box", true, 0.34f);
  ASSERT_TRUE(box.two_handed && box.articulated);
  Script open_lift{{{Action::open, {Side::kLeft, Side::kRight}}, {Action::lift, {Side::kLeft, Side::kRight}}}};
  EXPECT_THROW(check_script(box, open_lift), hoi::Error);
  Script closed_first{{{Action::open, {Side::kLeft, Side::kRight}},
                       {Action::close, {Side::kLeft, Side::kRight}},
                       {Action::lift, {Side::kLeft, Side::kRight}}}};
  EXPECT_NO_THROW(check_script(box, closed_first));
  std::mt19937_64 rng(2);
  for (int i = 0; i < 300; ++i) {
    const Script s = sample_script(box, rng, 1, 8, true);
    bool open = false;
    for (const auto& st : s.steps) {
      if (st.action == Action::open) open = true;
      if (st.action == Action::close) open = false;
      if (st.action == Action::grasp || st.action == Action::lift) EXPECT_FALSE(open) << s.key();
    }
  }
}
