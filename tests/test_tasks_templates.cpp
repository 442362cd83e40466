// The task prompt templates (the built-in file, validation, the held-out fifth, filling) and
// finding the object a sentence names.
#include <gtest/gtest.h>

#include <nlohmann/json.hpp>

#include <algorithm>
#include <filesystem>
#include <fstream>
#include <functional>
#include <set>

#include "hoi/core/error.h"
#include "hoi/tasks/object_match.h"
#include "hoi/tasks/templates.h"
#include "test_support.h"

using namespace hoi::tasks;
using hoi::test_support::message_of;

namespace {

bool contains(const std::string& s, const std::string& part) { return s.find(part) != std::string::npos; }

// A valid file with `n` templates per list, each list passed through `edit` (list name, templates).
std::string small_file(size_t n, const std::function<void(const std::string&, std::vector<std::string>&)>& edit = {}) {
  nlohmann::json j;
  for (const auto& list : PromptTemplates::list_names()) {
    std::vector<std::string> t;
    for (size_t i = 0; i < n; ++i) {
      const std::string k = std::to_string(i);
      if (list == "t2hoi")
        t.push_back("Do " + k + ": {caption}");
      else if (list == "t2hoi_length")
        t.push_back("Do " + k + " in " + (i % 2 ? "{frames} frames" : "{seconds} s") + ": {caption}");
      else
        t.push_back("Task " + k + " on {motion}" + (i % 2 ? " with the {object}" : ""));
    }
    if (edit) edit(list, t);
    j[list] = t;
  }
  return j.dump();
}

const std::vector<ObjectName>& names() {
  static const hoi::objects::ObjectLibrary library;
  static const std::vector<ObjectName> n = object_names(library);
  return n;
}

}  // namespace

// ---- tasks -------------------------------------------------------------------------------------

TEST(Tasks, NamesRoundTripAndAnUnknownOneListsThemAll) {
  ASSERT_EQ(all_tasks().size(), 5u);
  std::set<std::string> seen;
  for (Task t : all_tasks()) {
    EXPECT_EQ(task_from_name(task_name(t)), t);
    seen.insert(task_name(t));
  }
  EXPECT_EQ(seen, (std::set<std::string>{"t2hoi", "hoi2t", "predict", "interpolate", "handgen"}));
  const auto msg = message_of([] { task_from_name("caption"); });
  EXPECT_TRUE(contains(msg, "'caption'")) << msg;
  for (const auto& n : seen) EXPECT_TRUE(contains(msg, n)) << msg;
}

// ---- the built-in templates --------------------------------------------------------------------

TEST(Templates, TheBuiltinFileParsesWithAtLeast24PerList) {
  const auto& t = PromptTemplates::builtin();
  ASSERT_EQ(PromptTemplates::list_names(),
            (std::vector<std::string>{"t2hoi", "t2hoi_length", "hoi2t", "predict", "interpolate", "handgen"}));
  for (const auto& list : PromptTemplates::list_names()) EXPECT_GE(t.all(list).size(), 24u) << list;
}

// A caption is asked for with the sequence's object named (a sequence file always names it), so
// the model need not guess the object from motion tokens alone.
TEST(Templates, EveryBuiltinCaptionTemplateNamesTheObject) {
  for (const auto& t : PromptTemplates::builtin().all("hoi2t")) EXPECT_TRUE(contains(t, "{object}")) << t;
}

TEST(Templates, LengthTemplatesSplitBetweenSecondsAndFrames) {
  int seconds = 0, frames = 0;
  for (const auto& s : PromptTemplates::builtin().all("t2hoi_length")) {
    seconds += contains(s, "{seconds}");
    frames += contains(s, "{frames}");
  }
  EXPECT_GE(seconds, 10);
  EXPECT_GE(frames, 10);
}

TEST(Templates, EveryBuiltinTemplateFills) {
  PromptFields f;
  f.caption = "The right hand lifts the mug.";
  f.motion = "<hoi> <hand_1> <hand_2> <obj_3> </hoi>";
  f.object = "mug";
  f.seconds = 4.5;
  f.frames = 90;
  const auto& t = PromptTemplates::builtin();
  for (const auto& list : PromptTemplates::list_names())
    for (const auto& s : t.all(list)) {
      const auto out = PromptTemplates::fill(s, f);
      EXPECT_FALSE(contains(out, "{")) << out;
      EXPECT_TRUE(contains(out, list.rfind("t2hoi", 0) == 0 ? f.caption : f.motion)) << out;
    }
}

TEST(Templates, TheHeldOutFifthIsEveryFifthIndexAndDisjointFromTheSeen) {
  const auto& t = PromptTemplates::builtin();
  for (const auto& list : PromptTemplates::list_names()) {
    const auto& all = t.all(list);
    const auto seen = t.seen(list), held = t.held_out(list);
    EXPECT_EQ(seen.size() + held.size(), all.size());
    std::vector<std::string> expected_held;
    for (size_t i = 0; i < all.size(); ++i)
      if (i % 5 == 4) expected_held.push_back(all[i]);
    EXPECT_EQ(held, expected_held) << list;
    for (const auto& s : seen) EXPECT_EQ(std::count(held.begin(), held.end(), s), 0) << list << ": " << s;
  }
  EXPECT_FALSE(PromptTemplates::is_held_out(0));
  EXPECT_TRUE(PromptTemplates::is_held_out(4));
  EXPECT_TRUE(PromptTemplates::is_held_out(9));
  EXPECT_FALSE(PromptTemplates::is_held_out(10));
}

TEST(Templates, RoundTripThroughJson) {
  const auto& t = PromptTemplates::builtin();
  const auto back = PromptTemplates::parse(t.to_json(), "round trip");
  for (const auto& list : PromptTemplates::list_names()) EXPECT_EQ(back.all(list), t.all(list)) << list;
  EXPECT_EQ(back.to_json(), t.to_json());
}

TEST(Templates, LoadReadsAFile) {
  const auto path = hoi::test_support::scratch_root("tasks_templates") / "t.json";
  std::filesystem::create_directories(path.parent_path());
  {
    std::ofstream f(path);
    f << small_file(5);
  }
  EXPECT_EQ(PromptTemplates::load(path.string()).all("predict").size(), 5u);
  const auto msg = message_of([&] { PromptTemplates::load((path.parent_path() / "missing.json").string()); });
  EXPECT_TRUE(contains(msg, "missing.json")) << msg;
}

TEST(Templates, AnUnknownListNamesTheLists) {
  const auto msg = message_of([] { PromptTemplates::builtin().all("captions"); });
  EXPECT_TRUE(contains(msg, "captions") && contains(msg, "t2hoi_length")) << msg;
}

// ---- fill --------------------------------------------------------------------------------------

TEST(Fill, ReplacesEveryPlaceholderAndFormatsSeconds) {
  PromptFields f;
  f.caption = "A hand waves the {object}.";  // field text is not read as a template
  f.motion = "<hoi> <hand_0> <hand_1> <obj_2> </hoi>";
  f.object = "water bottle";
  f.seconds = 4;
  f.frames = 80;
  EXPECT_EQ(PromptTemplates::fill("{caption}|{motion}|{object}|{seconds}|{frames}|{object}", f),
            "A hand waves the {object}.|<hoi> <hand_0> <hand_1> <obj_2> </hoi>|water bottle|4|80|water bottle");
  EXPECT_EQ(PromptTemplates::fill("no placeholders", f), "no placeholders");
  f.seconds = 4.5;
  EXPECT_EQ(PromptTemplates::fill("{seconds} s", f), "4.5 s");
  f.seconds = 3.25;
  EXPECT_EQ(PromptTemplates::fill("{seconds}", f), "3.3");
  f.seconds = 3.24;
  EXPECT_EQ(PromptTemplates::fill("{seconds}", f), "3.2");
  f.seconds = 2.96;
  EXPECT_EQ(PromptTemplates::fill("{seconds}", f), "3");
  f.seconds = 12;
  EXPECT_EQ(PromptTemplates::fill("{seconds}", f), "12");
}

TEST(Fill, AMissingFieldIsAnErrorNamingIt) {
  PromptFields f;
  f.caption = "x";
  EXPECT_EQ(PromptTemplates::fill("{caption}", f), "x");
  for (const char* name : {"motion", "object", "seconds", "frames"}) {
    const auto msg = message_of([&] { PromptTemplates::fill(std::string("a {") + name + "} b", f); });
    EXPECT_TRUE(contains(msg, std::string("{") + name + "}") && contains(msg, std::string("PromptFields.") + name))
        << msg;
  }
  const auto msg = message_of([] { PromptTemplates::fill("{caption}", {}); });
  EXPECT_TRUE(contains(msg, "PromptFields.caption")) << msg;
}

TEST(Fill, AnUnknownPlaceholderIsAnError) {
  PromptFields f;
  f.caption = "x";
  auto msg = message_of([&] { PromptTemplates::fill("{caption} {length}", f); });
  EXPECT_TRUE(contains(msg, "unknown placeholder {length}")) << msg;
  msg = message_of([&] { PromptTemplates::fill("{caption", f); });
  EXPECT_TRUE(contains(msg, "without a closing")) << msg;
}

// ---- validation --------------------------------------------------------------------------------

TEST(Validation, ASmallValidFileParses) {
  const auto t = PromptTemplates::parse(small_file(5), "small.json");
  EXPECT_EQ(t.all("handgen").size(), 5u);
  EXPECT_EQ(t.held_out("handgen").size(), 1u);
}

TEST(Validation, AnUnknownPlaceholderNamesTheSourceListIndexAndFix) {
  const auto msg = message_of([] {
    PromptTemplates::parse(small_file(6,
                                      [](const std::string& l, auto& t) {
                                        if (l == "predict") t[3] = "Continue {motion} for {foo}";
                                      }),
                           "my.json");
  });
  EXPECT_TRUE(contains(msg, "my.json") && contains(msg, "\"predict\"[3]") && contains(msg, "{foo}") &&
              contains(msg, "use only"))
      << msg;
}

TEST(Validation, AMissingRequiredPlaceholderIsAnError) {
  auto msg = message_of([] {
    PromptTemplates::parse(small_file(5,
                                      [](const std::string& l, auto& t) {
                                        if (l == "hoi2t") t[2] = "Describe the {object}.";
                                      }),
                           "my.json");
  });
  EXPECT_TRUE(contains(msg, "my.json") && contains(msg, "\"hoi2t\"[2]") && contains(msg, "lacks {motion}")) << msg;
  msg = message_of([] {
    PromptTemplates::parse(small_file(5,
                                      [](const std::string& l, auto& t) {
                                        if (l == "t2hoi_length") t[1] = "Make it: {caption}";
                                      }),
                           "my.json");
  });
  EXPECT_TRUE(contains(msg, "\"t2hoi_length\"[1]") && contains(msg, "neither")) << msg;
  msg = message_of([] {
    PromptTemplates::parse(small_file(5,
                                      [](const std::string& l, auto& t) {
                                        if (l == "t2hoi_length") t[0] = "{seconds} s, {frames} frames: {caption}";
                                      }),
                           "my.json");
  });
  EXPECT_TRUE(contains(msg, "\"t2hoi_length\"[0]") && contains(msg, "exactly one")) << msg;
}

TEST(Validation, APlaceholderTheListMayNotUseIsAnError) {
  const auto msg = message_of([] {
    PromptTemplates::parse(small_file(5,
                                      [](const std::string& l, auto& t) {
                                        if (l == "hoi2t") t[0] = "{motion} is {caption}";
                                      }),
                           "my.json");
  });
  EXPECT_TRUE(contains(msg, "\"hoi2t\"[0]") && contains(msg, "{caption}") && contains(msg, "may not use")) << msg;
}

TEST(Validation, UnknownKeyMissingListTooFewAndDuplicatesAreErrors) {
  auto j = nlohmann::json::parse(small_file(5));
  j["captions"] = j["t2hoi"];
  auto msg = message_of([&] { PromptTemplates::parse(j.dump(), "my.json"); });
  EXPECT_TRUE(contains(msg, "my.json") && contains(msg, "unknown key \"captions\"")) << msg;

  j = nlohmann::json::parse(small_file(5));
  j.erase("handgen");
  msg = message_of([&] { PromptTemplates::parse(j.dump(), "my.json"); });
  EXPECT_TRUE(contains(msg, "missing list \"handgen\"")) << msg;

  msg = message_of([] { PromptTemplates::parse(small_file(4), "my.json"); });
  EXPECT_TRUE(contains(msg, "has 4 templates") && contains(msg, "at least 5")) << msg;

  msg = message_of([] {
    PromptTemplates::parse(small_file(6,
                                      [](const std::string& l, auto& t) {
                                        if (l == "interpolate") t[5] = t[1];
                                      }),
                           "my.json");
  });
  EXPECT_TRUE(contains(msg, "\"interpolate\"[5] repeats [1]")) << msg;

  msg = message_of([] {
    PromptTemplates::parse(small_file(5,
                                      [](const std::string& l, auto& t) {
                                        if (l == "t2hoi") t[4] = "  ";
                                      }),
                           "my.json");
  });
  EXPECT_TRUE(contains(msg, "\"t2hoi\"[4] is empty")) << msg;

  msg = message_of([] { PromptTemplates::parse("[1, 2]", "my.json"); });
  EXPECT_TRUE(contains(msg, "must be a JSON object")) << msg;
  msg = message_of([] { PromptTemplates::parse("{\"t2hoi\": [", "my.json"); });
  EXPECT_TRUE(contains(msg, "my.json") && contains(msg, "not valid JSON")) << msg;
}

// ---- object matching ---------------------------------------------------------------------------

TEST(ObjectMatch, TheLibraryHasDisplayNames) {
  const auto& n = names();
  auto find = [&](const std::string& name) {
    return std::find_if(n.begin(), n.end(), [&](const ObjectName& o) { return o.name == name; });
  };
  ASSERT_NE(find("waterbottle"), n.end());
  EXPECT_EQ(find("waterbottle")->display, "water bottle");
  ASSERT_NE(find("teapot"), n.end());
  EXPECT_EQ(find("teapot")->display, "teapot");
}

TEST(ObjectMatch, FindsTheObjectASentenceNames) {
  EXPECT_EQ(match_object("Grab the teapot with your left hand.", names()), "teapot");
  EXPECT_EQ(match_object("the water bottle", names()), "waterbottle");
  EXPECT_EQ(match_object("A waterbottle is lifted.", names()), "waterbottle");
  EXPECT_EQ(match_object("Pick up the mugs", names()), "mug");
  EXPECT_EQ(match_object("open both BOXES", names()), "box");
  EXPECT_EQ(match_object("The Water Bottle is tilted", names()), "waterbottle");
  EXPECT_EQ(match_object("Turn the frying-pan over.", names()), "fryingpan");
  EXPECT_EQ(match_object("pet the bunny", names()), "stanfordbunny");
  EXPECT_EQ(match_object("Put the mug down, then lift the mug again.", names()), "mug");
}

TEST(ObjectMatch, OnlyWholeWordsMatch) {
  EXPECT_EQ(match_object("Open the cupboard.", names()), std::nullopt);
  EXPECT_EQ(match_object("a smartphone", names()), std::nullopt);
  EXPECT_EQ(match_object("mugshot", names()), std::nullopt);
}

TEST(ObjectMatch, TheLongestMatchWins) {
  const std::vector<ObjectName> n = {{"bottle", "bottle"}, {"waterbottle", "water bottle"}};
  EXPECT_EQ(match_object("Lift the water bottle.", n), "waterbottle");
  EXPECT_EQ(match_object("Lift the bottle.", n), "bottle");
}

TEST(ObjectMatch, NoObjectIsNulloptAndRequireObjectListsTheNames) {
  EXPECT_EQ(match_object("Wave both hands.", names()), std::nullopt);
  const auto msg = message_of([] { require_object("Wave both hands.", names()); });
  EXPECT_TRUE(contains(msg, "Wave both hands.") && contains(msg, "names no known object") &&
              contains(msg, "apple, banana") && contains(msg, "waterbottle") && contains(msg, "--object NAME"))
      << msg;
  EXPECT_EQ(require_object("grab the apple", names()), "apple");
}

TEST(ObjectMatch, TwoObjectsAreAnErrorNamingBoth) {
  const auto msg = message_of([] { match_object("Put the mug into the bowl.", names()); });
  EXPECT_TRUE(contains(msg, "'mug'") && contains(msg, "'bowl'") && contains(msg, "--object NAME")) << msg;
}

TEST(ObjectMatch, ACaptionNamesItsOwnObject) {
  EXPECT_EQ(name_the_object("The right hand picks the toothbrush up, then turns it around.", "bowl", names()),
            "The right hand picks the bowl up, then turns it around.");
  // Several mentions, multi-word names both ways, articles and capitals agree.
  EXPECT_EQ(name_the_object("A water bottle is lifted; an apple is left alone.", "mug", names()),
            "A mug is lifted; a mug is left alone.");
  EXPECT_EQ(name_the_object("Toothbrush in hand, a hand tilts it.", "waterbottle", names()),
            "Water bottle in hand, a hand tilts it.");
  EXPECT_EQ(name_the_object("The left hand lifts a cube.", "apple", names()), "The left hand lifts an apple.");
  // The object's own name, words inside other words and a caption without objects stay as they are.
  EXPECT_EQ(name_the_object("The left hand lifts the waterbottle.", "waterbottle", names()),
            "The left hand lifts the waterbottle.");
  EXPECT_EQ(name_the_object("The cupboard stays shut.", "mug", names()), "The cupboard stays shut.");
  EXPECT_EQ(name_the_object("Both hands rest.", "mug", names()), "Both hands rest.");
  EXPECT_NE(message_of([] { name_the_object("the mug", "spaceship", names()); }).find("spaceship"),
            std::string::npos);
}
