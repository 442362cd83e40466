// Tests of the grasp libraries: every kept grasp is re-measured here, independently of the
// optimiser, for penetration and contact; seeds reproduce; the cache round-trips; lid grasps hold
// one part each; mug power grasps wrap. Also writes a picture of grasps to the build folder.
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>

#include "hoi/core/assets.h"
#include "hoi/core/error.h"
#include "hoi/core/files.h"
#include "hoi/hand/hand_model.h"
#include "hoi/io/safetensors.h"
#include "hoi/objects/library.h"
#include "hoi/render/panel_grid.h"
#include "hoi/render/png.h"
#include "hoi/synth/grasp.h"
#include "test_support.h"

namespace {

namespace hs = hoi::synth;
namespace ho = hoi::objects;
using hoi::hand::HandModel;
using hoi::hand::Side;
namespace F = torch::indexing;

using hoi::test_support::webxr;

const ho::ObjectLibrary& objects() {
  static const ho::ObjectLibrary lib;
  return lib;
}

// Small, fast settings for tests (the contact schedule settles and closes the hand before the
// steps; extra batches run while a kind has fewer than 2 wrapping grasps).
hs::GraspOptions test_options() {
  hs::GraspOptions o;
  o.candidates = 16;
  o.steps = 60;
  o.grasps_per_kind = 4;
  o.min_grasps_per_kind = 2;
  o.max_batches = 3;
  o.use_cache = false;
  return o;
}

std::shared_ptr<const hs::GraspLibrary> library(const std::string& name) {
  static std::map<std::string, std::shared_ptr<const hs::GraspLibrary>> libs;
  auto& l = libs[name];
  if (!l) l = hs::GraspLibrary::build(*objects().get(name), webxr(Side::kLeft), webxr(Side::kRight), test_options());
  return l;
}

// The hand of `g` posed in its part frame: vertices [V, 3], computed here from the rotations.
torch::Tensor hand_vertices(const hs::HandGrasp& g) {
  const auto& model = webxr(g.side);
  auto rots = model.anatomy().to_rotations(g.angles.unsqueeze(0));  // [1, 16, 3, 3]
  rots.index_put_({0, 0}, g.rotation);
  return model.forward(rots, g.translation.unsqueeze(0)).vertices[0];
}

// Object signed distance at angle 0 (both parts) of points [N, 3] -> [N].
torch::Tensor object_sdf(const ho::Object& o, const torch::Tensor& p) {
  return o.sdf_canonical(p.unsqueeze(0), torch::zeros({1}))[0];
}

const std::vector<std::string> kObjects = {"mug", "laptop"};

TEST(GraspLibrary, NoHandVertexPenetratesDeeperThan2mm) {
  REQUIRE_WEBXR_ASSETS();
  for (const auto& name : kObjects) {
    auto obj = objects().get(name);
    auto lib = library(name);
    ASSERT_GT(lib->size(), 0u) << name;
    for (auto kind : hs::grasp_kinds())
      for (const auto& g : lib->grasps(kind))
        for (const auto& h : g.hands) {
          float deepest = -object_sdf(*obj, hand_vertices(h)).min().item<float>();
          EXPECT_LE(deepest, 0.002f) << name << " " << hs::to_string(kind);
          EXPECT_NEAR(deepest > 0 ? deepest : 0.f, h.max_penetration_m, 1e-4f);
        }
  }
}

TEST(GraspLibrary, HandsTouchTheObject) {
  REQUIRE_WEBXR_ASSETS();
  for (const auto& name : kObjects) {
    auto obj = objects().get(name);
    for (auto kind : hs::grasp_kinds())
      for (const auto& g : library(name)->grasps(kind))
        for (const auto& h : g.hands) {
          auto v = hand_vertices(h);
          // One-hand and two-hand grasps hold the whole object; lid grasps one part each.
          auto d = kind == hs::GraspKind::lid ? obj->part_sdf(h.part, v) : object_sdf(*obj, v);
          int touching = (d.abs() < 0.005f).sum().item<int>();
          EXPECT_GE(touching, 10) << name << " " << hs::to_string(kind);
          // Each hand of a two-hand grasp may touch with 2 of its 6 regions (the other shares).
          bool pair = kind == hs::GraspKind::two_hand || kind == hs::GraspKind::lid;
          EXPECT_GE(h.contact_fraction, pair ? 0.3f : 0.5f);
          // The approach direction is a unit vector that leads away from the object.
          EXPECT_NEAR(h.approach.norm().item<float>(), 1.f, 1e-4f);
          EXPECT_LE(h.clearance_m, 0.14f);
        }
  }
}

TEST(GraspLibrary, BuildsEveryKindThatApplies) {
  REQUIRE_WEBXR_ASSETS();
  auto mug = library("mug");
  for (Side side : {Side::kLeft, Side::kRight}) {
    EXPECT_GE(mug->grasps(hs::GraspKind::power, side).size(), 1u);
    EXPECT_GE(mug->grasps(hs::GraspKind::precision, side).size(), 1u);
  }
  EXPECT_TRUE(mug->grasps(hs::GraspKind::lid).empty());
  EXPECT_TRUE(mug->grasps(hs::GraspKind::two_hand).empty());
  EXPECT_GE(library("laptop")->grasps(hs::GraspKind::lid).size(), 1u);
  EXPECT_GE(library("laptop")->grasps(hs::GraspKind::two_hand).size(), 1u);
  hs::GraspOptions o;
  EXPECT_TRUE(hs::grasp_kind_applies(*objects().get("box"), hs::GraspKind::two_hand, o));
  EXPECT_FALSE(hs::grasp_kind_applies(*objects().get("mug"), hs::GraspKind::two_hand, o));
  // What the data engine lifts with two hands: large articulated objects and the frying pan.
  for (const auto& name : {"fryingpan", "box", "laptop", "microwave"})
    EXPECT_TRUE(hs::grasp_kind_applies(*objects().get(name), hs::GraspKind::two_hand, o)) << name;
}

TEST(GraspLibrary, LidGraspsHoldOnePartWithEachHand) {
  REQUIRE_WEBXR_ASSETS();
  auto laptop = objects().get("laptop");
  ASSERT_FALSE(library("laptop")->grasps(hs::GraspKind::lid).empty());
  for (const auto& g : library("laptop")->grasps(hs::GraspKind::lid)) {
    ASSERT_EQ(g.hands.size(), 2u);
    EXPECT_EQ(g.hands[0].part, 0);
    EXPECT_EQ(g.hands[1].part, 1);
    EXPECT_NE(g.hands[0].side, g.hands[1].side);
    for (const auto& h : g.hands) {
      auto v = hand_vertices(h);
      EXPECT_LT(laptop->part_sdf(h.part, v).abs().min().item<float>(), 0.005f);
    }
  }
}

// Two-hand grasps put the palms on opposite sides: approach directions (object -> palm) opposed,
// palms far apart, no hand below the table at rest.
TEST(GraspLibrary, TwoHandGraspsHaveOpposingPalms) {
  REQUIRE_WEBXR_ASSETS();
  auto laptop = objects().get("laptop");
  const auto& grasps = library("laptop")->grasps(hs::GraspKind::two_hand);
  ASSERT_FALSE(grasps.empty());
  auto R = laptop->rest_rotation();
  for (const auto& g : grasps) {
    ASSERT_EQ(g.hands.size(), 2u);
    EXPECT_EQ(g.hands[0].side, Side::kLeft);
    EXPECT_EQ(g.hands[1].side, Side::kRight);
    EXPECT_LE((g.hands[0].approach * g.hands[1].approach).sum().item<float>(), -0.4f);
    auto palm = [](const hs::HandGrasp& h) {
      const auto& model = webxr(h.side);
      auto rots = model.anatomy().to_rotations(h.angles.unsqueeze(0));
      rots.index_put_({0, 0}, h.rotation);
      auto kp = model.forward(rots, h.translation.unsqueeze(0)).keypoints[0];
      return kp.index_select(0, torch::tensor({0, 1, 4, 7, 10})).mean(0);
    };
    EXPECT_GE((palm(g.hands[0]) - palm(g.hands[1])).norm().item<float>(), 0.08f);
    for (const auto& h : g.hands) {
      auto v = hand_vertices(h);
      auto z =
          v.select(1, 0) * R.m[2][0] + v.select(1, 1) * R.m[2][1] + v.select(1, 2) * R.m[2][2] + laptop->rest_height();
      EXPECT_GE(z.min().item<float>(), -0.001f);
    }
  }
}

TEST(GraspLibrary, MugPowerGraspsWrap) {
  REQUIRE_WEBXR_ASSETS();
  auto mug = objects().get("mug");
  const auto& model = webxr(Side::kRight);
  auto owner = model.skinning_weights().argmax(1);  // [V]
  auto grasps = library("mug")->grasps(hs::GraspKind::power, Side::kRight);
  ASSERT_FALSE(grasps.empty());
  auto d = object_sdf(*mug, hand_vertices(grasps[0]->hands[0])).abs();  // [V]
  int fingers = 0;
  for (int distal : hoi::hand::tip_parents()) fingers += (d.masked_select(owner == distal) < 0.005f).any().item<bool>();
  EXPECT_GE(fingers, 3);
}

TEST(GraspLibrary, SameSeedSameGrasps) {
  REQUIRE_WEBXR_ASSETS();
  auto opts = test_options();
  opts.candidates = 4;
  opts.steps = 20;
  opts.max_batches = 1;
  opts.min_contact_regions = 0;
  auto cube = objects().get("cube");
  const auto& l = webxr(Side::kLeft);
  const auto& r = webxr(Side::kRight);
  auto a = hs::GraspLibrary::build(*cube, l, r, opts);
  auto b = hs::GraspLibrary::build(*cube, l, r, opts);
  ASSERT_GT(a->size(), 0u);
  ASSERT_EQ(a->size(), b->size());
  for (auto kind : hs::grasp_kinds())
    for (size_t i = 0; i < a->grasps(kind).size(); ++i) {
      const auto& ga = a->grasps(kind)[i];
      const auto& gb = b->grasps(kind)[i];
      EXPECT_EQ(ga.energy, gb.energy);
      for (size_t h = 0; h < ga.hands.size(); ++h) {
        EXPECT_TRUE(torch::equal(ga.hands[h].angles, gb.hands[h].angles));
        EXPECT_TRUE(torch::equal(ga.hands[h].translation, gb.hands[h].translation));
      }
    }
  opts.seed = 1;
  auto c = hs::GraspLibrary::build(*cube, l, r, opts);
  EXPECT_NE(hs::GraspLibrary::digest(*cube, l, r, opts), hs::GraspLibrary::digest(*cube, l, r, test_options()));
  bool differs = c->size() != a->size();
  for (size_t i = 0; !differs && i < a->grasps(hs::GraspKind::power).size(); ++i)
    differs = !torch::equal(a->grasps(hs::GraspKind::power)[i].hands[0].translation,
                            c->grasps(hs::GraspKind::power)[i].hands[0].translation);
  EXPECT_TRUE(differs);
}

TEST(GraspLibrary, CacheRoundTripsAndRejectsBadFiles) {
  REQUIRE_WEBXR_ASSETS();
  auto dir = std::filesystem::temp_directory_path() / "hoigpt_test_grasps";
  std::filesystem::remove_all(dir);
  std::filesystem::create_directories(dir);
  auto opts = test_options();
  opts.cache_dir = dir.string();
  auto laptop = objects().get("laptop");
  const auto& l = webxr(Side::kLeft);
  const auto& r = webxr(Side::kRight);
  auto built = library("laptop");
  const std::string path = hs::GraspLibrary::cache_path("laptop", opts);
  EXPECT_EQ(path, (dir / "laptop_grasps_v2.safetensors").string());
  built->save(path);
  auto loaded = hs::GraspLibrary::load(path, *laptop, l, r, opts);
  ASSERT_TRUE(loaded);
  ASSERT_EQ(loaded->size(), built->size());
  for (auto kind : hs::grasp_kinds())
    for (size_t i = 0; i < built->grasps(kind).size(); ++i) {
      const auto& a = built->grasps(kind)[i];
      const auto& b = loaded->grasps(kind)[i];
      EXPECT_EQ(a.energy, b.energy);
      EXPECT_EQ(a.closure, b.closure);
      ASSERT_EQ(a.hands.size(), b.hands.size());
      for (size_t h = 0; h < a.hands.size(); ++h) {
        EXPECT_EQ(a.hands[h].side, b.hands[h].side);
        EXPECT_EQ(a.hands[h].part, b.hands[h].part);
        EXPECT_TRUE(torch::equal(a.hands[h].angles, b.hands[h].angles));
        EXPECT_TRUE(torch::equal(a.hands[h].rotation, b.hands[h].rotation));
        EXPECT_TRUE(torch::equal(a.hands[h].translation, b.hands[h].translation));
        EXPECT_TRUE(torch::equal(a.hands[h].open_angles, b.hands[h].open_angles));
        EXPECT_EQ(a.hands[h].clearance_m, b.hands[h].clearance_m);
        EXPECT_EQ(a.hands[h].contact_vertices, b.hands[h].contact_vertices);
        EXPECT_EQ(a.hands[h].contact_regions, b.hands[h].contact_regions);
      }
    }
  // Other options (a different seed) make the file stale: load says so with nullptr.
  auto other = opts;
  other.seed = 7;
  EXPECT_EQ(hs::GraspLibrary::load(path, *laptop, l, r, other), nullptr);
  // A truncated file is an error naming the file.
  auto bytes = hoi::read_file(path);
  hoi::write_file_atomic(path, bytes.substr(0, bytes.size() / 2));
  try {
    hs::GraspLibrary::load(path, *laptop, l, r, opts);
    ADD_FAILURE() << "a truncated grasp cache loaded";
  } catch (const hoi::Error& e) {
    EXPECT_NE(std::string(e.what()).find(path), std::string::npos) << e.what();
  }
  std::filesystem::remove_all(dir);
}

// Renders the best grasp of every kind of the test objects at rest, for a person to look at:
// <build>/grasps_test.png.
TEST(GraspLibrary, RendersGrasps) {
  REQUIRE_WEBXR_ASSETS();
  std::vector<hoi::render::Panel> panels;
  for (const auto& name : kObjects) {
    auto obj = objects().get(name);
    auto R = obj->rest_rotation();
    auto rest = torch::tensor(
                    {R.m[0][0], R.m[0][1], R.m[0][2], R.m[1][0], R.m[1][1], R.m[1][2], R.m[2][0], R.m[2][1], R.m[2][2]})
                    .view({3, 3});
    auto lift = torch::tensor({0.f, 0.f, obj->rest_height()});
    for (auto kind : hs::grasp_kinds())
      for (size_t i = 0; i < std::min<size_t>(2, library(name)->grasps(kind).size()); ++i) {
        const auto& g = library(name)->grasps(kind)[i];
        hoi::render::Panel p;
        for (const auto& m : obj->rest_meshes(0)) p.scene.meshes.push_back({m, hoi::render::colors::object});
        for (const auto& h : g.hands) {
          auto v = hand_vertices(h).matmul(rest.t()) + lift;
          p.scene.meshes.push_back({webxr(h.side).mesh(v), h.side == Side::kLeft ? hoi::render::colors::left_hand
                                                                                 : hoi::render::colors::right_hand});
        }
        p.label = name + " " + hs::to_string(kind);
        panels.push_back(std::move(p));
      }
  }
  ASSERT_FALSE(panels.empty());
  hoi::render::PanelGridOptions opts;
  opts.framing = hoi::render::Framing::per_panel;
  opts.tile.columns = 4;
  auto image = hoi::render::render_panels(panels, opts);
  EXPECT_EQ(image.width, 4 * opts.render.width);
  hoi::render::write_png(std::string(HOIGPT_TEST_BIN_DIR) + "/grasps_test.png", image);
}

}  // namespace
