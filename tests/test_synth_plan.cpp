// Dataset plans: unseen test scripts, every object used, deterministic per-sequence seeds.
#include <gtest/gtest.h>

#include <map>
#include <set>

#include "hoi/core/error.h"
#include "hoi/synth/plan.h"
#include "test_support.h"

using namespace hoi::synth;

using hoi::test_support::message_of;

namespace {

std::vector<ObjectTraits> objects() {
  return {object_traits("mug", false, 0.118f),   object_traits("box", true, 0.34f),
          object_traits("cube", false, 0.06f),   object_traits("phone", true, 0.105f),
          object_traits("hammer", false, 0.31f), object_traits("laptop", true, 0.33f)};
}

}  // namespace

TEST(Plan, TestCombinationsAreUnseenInTraining) {
  PlanOptions o;
  o.n_train = 3000;
  o.n_test = 300;
  auto plan = plan_dataset(objects(), o);
  ASSERT_EQ(plan.size(), 3300u);
  std::set<std::string> train, test;
  for (const auto& p : plan) (p.split == "test" ? test : train).insert(p.object.name + "|" + p.script.key());
  for (const auto& c : test) EXPECT_EQ(train.count(c), 0u) << c;
  EXPECT_GT(test.size(), 100u);  // the test split is varied, not one script repeated
}

TEST(Plan, EveryObjectInBothSplitsAndLongScriptsCommon) {
  PlanOptions o;
  o.n_train = 600;
  o.n_test = 60;
  auto plan = plan_dataset(objects(), o);
  std::map<std::string, std::set<std::string>> splits_of;
  int long_scripts = 0;
  for (const auto& p : plan) {
    splits_of[p.object.name].insert(p.split);
    long_scripts += p.script.steps.size() >= 3;
    EXPECT_NO_THROW(check_script(p.object, p.script));
  }
  EXPECT_EQ(splits_of.size(), objects().size());
  for (const auto& [name, s] : splits_of) EXPECT_EQ(s.size(), 2u) << name;
  EXPECT_GE(long_scripts, static_cast<int>(plan.size()) / 4);
  EXPECT_EQ(plan.front().id, "test_000000");
  EXPECT_EQ(plan.back().id, "train_000599");
}

TEST(Plan, DeterministicAndSeedDependent) {
  PlanOptions o;
  o.n_train = 200;
  o.n_test = 20;
  auto a = plan_dataset(objects(), o), b = plan_dataset(objects(), o);
  o.seed = 1;
  auto c = plan_dataset(objects(), o);
  int differ = 0;
  for (size_t i = 0; i < a.size(); ++i) {
    EXPECT_EQ(a[i].script.key(), b[i].script.key());
    EXPECT_EQ(a[i].seed, b[i].seed);
    differ += a[i].script.key() != c[i].script.key();
  }
  EXPECT_GT(differ, 50);
  EXPECT_NE(sequence_seed(0, "train", 1), sequence_seed(0, "train", 2));
  EXPECT_NE(sequence_seed(0, "train", 1), sequence_seed(0, "test", 1));
}

TEST(Plan, BadRequestsRejected) {
  PlanOptions o;
  EXPECT_NE(message_of([&] { plan_dataset({}, o); }).find("no objects"), std::string::npos);
  o.n_train = -1;
  EXPECT_NE(message_of([&] { plan_dataset(objects(), o); }).find("--train and --test must be >= 0"), std::string::npos);
  // Only one-action scripts and every one of them taken by the test split: training cannot be unseen.
  PlanOptions tight;
  tight.max_steps = 1;
  tight.n_test = 200;
  tight.n_train = 10;
  const auto msg = message_of([&] { plan_dataset({object_traits("cube", false, 0.06f)}, tight); });
  EXPECT_NE(msg.find("is used by a test sequence; use fewer test sequences"), std::string::npos) << msg;
}

TEST(Plan, RedrawnScriptsAreValidDeterministicAndNew) {
  PlanOptions o;
  o.n_train = 30;
  o.n_test = 0;
  o.max_steps = 8;
  auto plan = plan_dataset(objects(), o);
  int changed = 0;
  for (const auto& p : plan) {
    PlannedSequence a = p, b = p;
    redraw_script(a, 1, o);
    redraw_script(b, 1, o);
    EXPECT_EQ(a.script.key(), b.script.key());
    EXPECT_NO_THROW(check_script(a.object, a.script));
    EXPECT_GE(a.script.steps.size(), 1u);
    EXPECT_LE(a.script.steps.size(), 8u);
    changed += a.script.key() != p.script.key();
    PlannedSequence c = p;
    redraw_script(c, 2, o);
    changed += c.script.key() != a.script.key();
  }
  EXPECT_GT(changed, 40);
  PlannedSequence p = plan[0];
  EXPECT_NE(message_of([&] { redraw_script(p, 0, o); }).find("attempts count from 1"), std::string::npos);
}
