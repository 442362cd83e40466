// The HOI tokenizer: quantiser arithmetic, geometric losses on a sphere, shapes, save/load,
// exact resume, a tiny model that overfits, token text and corpora, and clear errors.
#include <gtest/gtest.h>
#include <torch/torch.h>

#include <filesystem>
#include <fstream>
#include <memory>

#include "dist_support.h"
#include "hoi/core/files.h"
#include "hoi/data/dataset.h"
#include "hoi/dist/communicator.h"
#include "hoi/dist/environment.h"
#include "hoi/geometry/rotation.h"
#include "hoi/geometry/sdf.h"
#include "hoi/io/module_tensors.h"
#include "hoi/io/safetensors.h"
#include "hoi/measure/contact.h"
#include "hoi/objects/library.h"
#include "hoi/objects/object.h"
#include "hoi/objects/solid.h"
#include "hoi/tokenizer/corpus.h"
#include "hoi/tokenizer/evaluate.h"
#include "hoi/tokenizer/geometry_loss.h"
#include "hoi/tokenizer/model.h"
#include "hoi/tokenizer/quantizer.h"
#include "hoi/tokenizer/refine.h"
#include "hoi/tokenizer/tokenizer.h"
#include "hoi/tokenizer/trainer.h"
#include "test_support.h"
#include "toy_sequences.h"

namespace fs = std::filesystem;
using namespace hoi;
using namespace hoi::tokenizer;
using test_support::message_of;

namespace {

fs::path temp_dir(const std::string& name) { return hoi::test_support::scratch_dir("tokenizer", name); }

// Both hands (open, wrists and a finger turning) circling near the object, which bobs.
data::HoiSequence toy_sequence(int64_t T, double phase, const std::string& object) {
  return hoi::test_support::toy_sequence(T, phase, object, 0.3f);
}

void write_toy_dataset(const fs::path& dir, int train, int test, int64_t T = 40) {
  data::DatasetWriter w(dir.string());
  for (int i = 0; i < train + test; ++i) {
    data::SequenceInfo info;
    info.id = (i < train ? "train_" : "test_") + std::to_string(i);
    info.split = i < train ? "train" : "test";
    info.captions = {"Both hands circle the box."};
    // The left hand holds the object for frames 5-19 of each test sequence (as the data engine writes it).
    if (i >= train) {
      info.extra["held"] = nlohmann::json::array({{{"start", 5}, {"end", 20}, {"hands", {"left"}}}});
      info.actions = {{"lift", {"left"}, 5, 20}};
    }
    w.add(info, toy_sequence(T + 3 * i, 0.7 * i, i % 2 ? "box" : "sphere"));
  }
  w.finish();
}

TokenizerConfig tiny_config(Variant v = Variant::decomposed) {
  auto c = preset("tiny");
  c.model.variant = v;
  return c;
}

// A fresh model whose codebooks three training-mode passes over random latents brought to life.
HoiVqVae live_model(const TokenizerConfig& cfg, uint64_t seed) {
  torch::manual_seed(seed);
  HoiVqVae model(cfg.model);
  model->train();
  for (int i = 0; i < 3; ++i) model->forward(torch::randn({4, 32, 208}), torch::rand({4, 64, 3}) * 0.1);
  return model;
}

}  // namespace

// ---- quantiser ------------------------------------------------------------------------------

TEST(Quantizer, NearestCode) {
  EmaQuantizer q(3, 2);
  auto buffers = q->named_buffers();
  buffers["codebook"].copy_(torch::tensor({{1.f, 0.f}, {0.f, 1.f}, {5.f, 5.f}}));
  auto ids = q->nearest(torch::tensor({{0.9f, 0.1f}, {0.f, 1.2f}, {4.f, 6.f}, {0.6f, 0.5f}}));
  EXPECT_EQ(ids[0].item<int64_t>(), 0);
  EXPECT_EQ(ids[1].item<int64_t>(), 1);
  EXPECT_EQ(ids[2].item<int64_t>(), 2);
  EXPECT_EQ(ids[3].item<int64_t>(), 0);
  EXPECT_NE(message_of([&] { q->lookup(torch::tensor({3})); }).find("outside the codebook"), std::string::npos);
}

TEST(Quantizer, EmaUpdateAndDeadCodeReset) {
  EmaQuantizer q(3, 2, 0.5, /*dead_ratio=*/1.0);  // dead below 1.0 * 2 latents / 3 codes
  auto b = q->named_buffers();
  b["codebook"].copy_(torch::tensor({{1.f, 0.f}, {0.f, 1.f}, {5.f, 5.f}}));
  b["code_sum"].copy_(b["codebook"]);
  b["code_count"].fill_(1.0);
  b["initialised"].fill_(true);
  auto z = torch::tensor({{2.f, 0.f}, {2.f, 0.f}});
  q->update(z, q->nearest(z));
  // code 0: count 0.5*1 + 0.5*2 = 1.5, sum 0.5*(1,0) + 0.5*(4,0) = (2.5, 0) -> (5/3, 0)
  EXPECT_NEAR(q->code_count()[0].item<float>(), 1.5f, 1e-6);
  EXPECT_NEAR(q->codebook()[0][0].item<float>(), 2.5f / 1.5f, 1e-5);
  EXPECT_NEAR(q->codebook()[0][1].item<float>(), 0.f, 1e-6);
  // codes 1 and 2 were not chosen: counts fall to 0.5 < 2/3, so both are reset onto the data.
  for (int k = 1; k < 3; ++k) {
    EXPECT_NEAR(q->code_count()[k].item<float>(), 0.5f, 1e-6);
    EXPECT_NEAR(q->codebook()[k][0].item<float>(), 2.f, 0.05f);
    EXPECT_NEAR(q->codebook()[k][1].item<float>(), 0.f, 0.05f);
  }
}

TEST(Quantizer, FirstTrainingCallInitialisesFromData) {
  torch::manual_seed(0);
  EmaQuantizer q(4, 3);
  q->train();
  auto z = torch::randn({4, 3});
  auto out = q->forward(z);
  EXPECT_TRUE(q->initialised());
  // Every code is one of the rows, so each row is quantised exactly and commitment is ~0.
  EXPECT_LT(out.commit.item<float>(), 1e-10);
  EXPECT_TRUE(torch::allclose(out.quantized, z));
}

TEST(Quantizer, StraightThroughGradientReachesTheEncoder) {
  torch::manual_seed(1);
  HoiVqVae model(tiny_config().model);
  model->train();
  auto x = torch::randn({2, 16, 208});
  auto pts = torch::rand({2, 64, 3}) * 0.1;
  auto out = model->forward(x, pts);
  torch::smooth_l1_loss(out.recon, x).backward();
  auto params = model->named_parameters();
  EXPECT_GT(params["hand_encoder.in.weight"].grad().abs().sum().item<float>(), 0);
  EXPECT_GT(params["object_encoder.in.weight"].grad().abs().sum().item<float>(), 0);
  EXPECT_GT(params["pointnet.l1.weight"].grad().abs().sum().item<float>(), 0);
}

// ---- geometric losses -------------------------------------------------------------------------

namespace {
SdfFn sphere(double r) {
  return [r](const torch::Tensor& p) { return p.norm(2, -1) - r; };
}
// N hand-frames of K vertices and 21 keypoints on a shell of radius `r` around the origin.
HandPoints shell(double r, int64_t N = 2, int64_t K = 30) {
  torch::manual_seed(5);
  auto dirs = [&](int64_t n) {
    auto d = torch::randn({N, n, 3});
    return d / d.norm(2, -1, true);
  };
  return {dirs(K) * r, dirs(21) * r};
}
}  // namespace

TEST(GeometryLoss, ZeroForTheTrueContactAndPositiveWhenPushedIn) {
  const double R = 0.05;
  auto gt = shell(R + 0.002);  // touching: 2 mm outside
  auto same = geometry_losses(gt, gt, sphere(R), sphere(R), 0.02, 0.005);
  EXPECT_EQ(same.penetration.item<float>(), 0.f);
  EXPECT_EQ(same.contact.item<float>(), 0.f);
  EXPECT_NEAR(same.region.item<float>(), 0.f, 1e-5);

  auto far = shell(R + 0.05);  // no contact anywhere: nothing qualifies
  auto none = geometry_losses(far, far, sphere(R), sphere(R), 0.02, 0.005);
  EXPECT_EQ(none.penetration.item<float>(), 0.f);
  EXPECT_NEAR(none.region.item<float>(), 0.f, 1e-5);

  // Decoded hand 1 cm inside the sphere.
  auto pred = shell(R - 0.01);
  pred.vertices.requires_grad_(true);
  pred.keypoints.requires_grad_(true);
  auto g = geometry_losses(pred, gt, sphere(R), sphere(R), 0.02, 0.005);
  EXPECT_NEAR(g.penetration.item<float>(), 1.0f, 1e-3);  // (1 cm)^2
  EXPECT_GT(g.contact.item<float>(), 0.f);
  EXPECT_GT(g.region.item<float>(), 0.f);
  // Descending each loss moves the points outwards (along +radial).
  for (auto* term : {&g.penetration, &g.contact, &g.region}) {
    pred.vertices.mutable_grad() = torch::Tensor();
    pred.keypoints.mutable_grad() = torch::Tensor();
    term->backward({}, /*retain_graph=*/true);
    for (auto* pts : {&pred.vertices, &pred.keypoints}) {
      if (!pts->grad().defined()) continue;
      auto radial = (-pts->grad() * pts->detach()).sum(-1);  // -grad . position
      EXPECT_GE(radial.min().item<float>(), -1e-7f);
      EXPECT_GT(radial.sum().item<float>(), 0.f);
    }
  }
}

TEST(GeometryLoss, KeypointErrorIsTheMeanDistanceInCmAndPullsTowardsTheTruth) {
  auto gt = shell(0.05).keypoints;  // [2, 21, 3]
  EXPECT_NEAR(keypoint_error_cm(gt, gt).item<float>(), 0.f, 1e-4);
  // Every keypoint 1 cm off along x, half of them 3 cm more along y: mean distance in cm.
  auto off = torch::zeros_like(gt);
  off.select(2, 0).fill_(0.01);
  off.narrow(1, 0, 10).select(2, 1).fill_(0.03);
  const double expect = (10 * std::sqrt(0.01 * 0.01 + 0.03 * 0.03) + 11 * 0.01) / 21 * 100;
  auto pred = (gt + off).requires_grad_(true);
  auto e = keypoint_error_cm(pred, gt);
  EXPECT_NEAR(e.item<double>(), expect, 1e-4);
  e.backward();
  // Descending it moves each keypoint straight back to its truth.
  auto toward = (-pred.grad() * -off).sum(-1) / (pred.grad().norm(2, -1) * off.norm(2, -1));
  EXPECT_GT(toward.min().item<float>(), 0.999f);
  EXPECT_THROW(keypoint_error_cm(pred, gt.narrow(1, 0, 20)), hoi::Error);
}

TEST(GeometryLoss, HandSubsetMatchesTheFullModel) {
  REQUIRE_WEBXR_ASSETS();
  const auto& m = test_support::webxr(hand::Side::kRight);
  auto sub = make_hand_subset(m, 50);
  torch::manual_seed(2);
  auto rot = geometry::axis_angle_to_matrix(torch::randn({3, 16, 3}) * 0.3);
  auto trans = torch::randn({3, 3}) * 0.1;
  auto full = m.forward(rot, trans);
  auto p = pose_subset(sub, rot, trans);
  EXPECT_TRUE(torch::allclose(p.vertices, full.vertices.index_select(1, sub.vertex_ids), 1e-5, 1e-6));
  EXPECT_TRUE(torch::allclose(p.keypoints, full.keypoints, 1e-5, 1e-6));
  // The plain-loop posing of the code search, from the 6D rotations: the same points.
  auto r6 = geometry::matrix_to_rot6d(rot);
  auto fast = hand::pose_skeleton_values(sub, r6, trans);
  EXPECT_TRUE(torch::allclose(fast.keypoints, p.keypoints, 1e-5, 1e-6));
  for (int64_t n = 0; n < 3; ++n)
    for (int64_t v = 0; v < 50; v += 7) {
      float x[3];
      hand::skin_vertex_values(sub, v, fast.transforms[n].data_ptr<float>(), x);
      for (int i = 0; i < 3; ++i) EXPECT_NEAR(x[i], p.vertices[n][v][i].item<float>(), 2e-6) << n << " " << v;
    }
  EXPECT_THROW(hand::pose_skeleton_values(sub, r6.to(torch::kFloat64), trans), hoi::Error);
  EXPECT_THROW(hand::pose_skeleton_values(sub, r6.narrow(1, 0, 15), trans), hoi::Error);
}

// ---- decode-time refinement -------------------------------------------------------------------

TEST(Refine, PushesAPenetratingHandOutAndLeavesAClearOneAlone) {
  REQUIRE_WEBXR_ASSETS();
  objects::ObjectLibrary library;
  auto sphere = library.get("sphere");
  const HandSubset hands[2] = {make_hand_subset(test_support::webxr(hand::Side::kLeft), 300),
                               make_hand_subset(test_support::webxr(hand::Side::kRight), 300)};
  const int64_t T = 4;
  auto eye = torch::eye(3).expand({T, 16, 3, 3}).clone();
  auto far_left = torch::tensor({-0.5f, 0.f, 0.f}).expand({T, 3}).clone();
  auto seq_with = [&](const torch::Tensor& right) {
    return data::HoiSequence::from_components(eye, far_left, eye, right, torch::zeros({T}),
                                              torch::eye(3).expand({T, 3, 3}), torch::zeros({T, 3}), "sphere", 20.0)
        .frames;
  };
  RefineOptions o;
  o.steps = 150;
  o.vertices = 300;
  // The right wrist 3 cm above the sphere's centre: the palm sinks into it.
  auto inside = seq_with(torch::tensor({0.f, 0.f, 0.03f}).expand({T, 3}).clone());
  RefineReport rep;
  auto out = refine_penetration(inside, *sphere, hands, o, &rep);
  EXPECT_EQ(rep.steps, 150);
  EXPECT_GT(rep.depth_before_mm, 5.0);
  EXPECT_LT(rep.depth_after_mm, 0.3 * rep.depth_before_mm) << "shift " << rep.max_shift_mm << " mm";
  EXPECT_GT(rep.max_shift_mm, 1.0);
  // The object and the far (left) hand are untouched; the right hand moved.
  EXPECT_TRUE(torch::equal(out.narrow(1, 0, 99), inside.narrow(1, 0, 99)));
  EXPECT_TRUE(torch::equal(out.narrow(1, 198, 10), inside.narrow(1, 198, 10)));
  EXPECT_GT((out - inside).abs().max().item<float>(), 1e-3f);
  // The linear depth term is what brings the last millimetres out: without it the stay term
  // holds the palm inside at the default step count.
  RefineOptions quick;
  quick.steps = 60;
  quick.vertices = 300;
  RefineReport with_linear, without;
  refine_penetration(inside, *sphere, hands, quick, &with_linear);
  quick.linear = 0;
  refine_penetration(inside, *sphere, hands, quick, &without);
  EXPECT_LT(with_linear.depth_after_mm, 0.5) << "without the linear term: " << without.depth_after_mm << " mm";
  EXPECT_LT(with_linear.depth_after_mm, without.depth_after_mm);
  // Nothing inside: returned as it came, no step taken.
  auto clear = seq_with(torch::tensor({0.5f, 0.f, 0.f}).expand({T, 3}).clone());
  auto same = refine_penetration(clear, *sphere, hands, o, &rep);
  EXPECT_EQ(rep.steps, 0);
  EXPECT_TRUE(torch::equal(same, clear));
  // Bad input is named.
  auto bad = inside.clone();
  bad[1][100] = NAN;
  EXPECT_NE(message_of([&] { refine_penetration(bad, *sphere, hands, o); }).find("NaN"), std::string::npos);
  EXPECT_NE(message_of([&] { refine_penetration(inside.narrow(1, 0, 100), *sphere, hands, o); }).find("[T > 0, 208]"),
            std::string::npos);
}

TEST(GeometryLoss, InscribedSpheresStayInsideTheHandAsItMoves) {
  REQUIRE_WEBXR_ASSETS();
  const auto& m = test_support::webxr(hand::Side::kRight);
  auto sub = make_hand_subset(m, 100);
  const int64_t S = sub.sphere_radius.size(0);
  ASSERT_GE(S, 40) << "the palm and every finger bone hold spheres";
  EXPECT_GE(sub.sphere_radius.min().item<float>(), 0.003f);
  EXPECT_LT(sub.sphere_radius.max().item<float>(), 0.03f);
  // At rest each radius is the centre's distance to the surface; posed, every centre is still
  // inside the skinned mesh (the spheres ride their bones).
  torch::manual_seed(5);
  auto rot = geometry::axis_angle_to_matrix(torch::randn({2, 16, 3}) * 0.25);
  rot[0] = torch::eye(3).expand({16, 3, 3});
  auto full = m.forward(rot, torch::zeros({2, 3}));
  auto centres = hand::sphere_centres(sub, full.keypoints).contiguous();  // [2, S, 3]
  for (int b = 0; b < 2; ++b) {
    auto mesh = m.mesh(full.vertices[b]);
    std::vector<geometry::Vec3f> pts(static_cast<size_t>(S));
    auto c = centres[b];
    for (int64_t i = 0; i < S; ++i)
      pts[static_cast<size_t>(i)] = {c[i][0].item<float>(), c[i][1].item<float>(), c[i][2].item<float>()};
    auto w = geometry::winding_numbers(mesh, pts);
    int64_t inside = 0;
    for (float x : w) inside += x >= 0.5f;
    if (b == 0) {
      EXPECT_EQ(inside, S);
      for (int64_t i = 0; i < S; i += 7)
        EXPECT_NEAR(geometry::unsigned_distance(mesh, pts[static_cast<size_t>(i)]), sub.sphere_radius[i].item<float>(),
                    1e-5);
    } else {
      EXPECT_GE(inside, S * 9 / 10) << "posed: " << inside << " of " << S << " centres inside";
    }
  }
}

namespace {
// An object of one box of `size` centred at `centre` (metres, canonical frame).
std::unique_ptr<objects::Object> box_object(const std::string& name, const geometry::Vec3f& size,
                                            const geometry::Vec3f& centre) {
  objects::ObjectDefinition def;
  def.name = name;
  def.description = "a box";
  def.parts.push_back(objects::make_part("bottom", {objects::Solid::box(size).moved(centre)}));
  return std::make_unique<objects::Object>(def, objects::build_grids(16, 0.01f));
}

// T frames of both hands at rest, the left one half a metre away, the right one at the origin,
// with `object` at rest at the origin.
torch::Tensor hands_at_rest(int64_t T, const std::string& object) {
  auto eye = torch::eye(3).expand({T, 16, 3, 3}).clone();
  return data::HoiSequence::from_components(eye, torch::tensor({-0.5f, 0.f, 0.f}).expand({T, 3}).clone(), eye,
                                            torch::zeros({T, 3}), torch::zeros({T}), torch::eye(3).expand({T, 3, 3}),
                                            torch::zeros({T, 3}), object, 20.0)
      .frames;
}
}  // namespace

TEST(Refine, InscribedSpheresPushAFingerOutOfAPlateNoVertexIsIn) {
  REQUIRE_WEBXR_ASSETS();
  const auto& right = test_support::webxr(hand::Side::kRight);
  const HandSubset hands[2] = {make_hand_subset(test_support::webxr(hand::Side::kLeft), 300),
                               make_hand_subset(right, 300)};
  // A 1.5 mm plate, 2 cm wide, across the index fingertip between its DIP and its tip, square
  // to the finger's main axis and put where none of the 300 refined vertices lies: vertex depth
  // sees nothing, while the last bone's spheres are cut.
  auto kp = right.rest_keypoints();
  auto dip = kp[hand::kIndexDip], tip = kp[hand::kIndexTip];
  const int axis = (tip - dip).abs().argmax().item<int>();
  auto coord = hands[1].rest_vertices.select(1, axis).contiguous();
  const float thick = 0.0015f;
  const float aim = (dip[axis] + 0.8 * (tip[axis] - dip[axis])).item<float>();
  float at = 0;
  bool found = false;
  for (int k = 0; k < 200 && !found; ++k) {  // nearest vertex-free slot to the aim
    for (float sign : {1.f, -1.f}) {
      const float c = aim + sign * 0.0001f * static_cast<float>(k);
      if (((coord - c).abs() < thick / 2 + 1e-4f).any().item<bool>()) continue;
      at = c, found = true;
      break;
    }
  }
  ASSERT_TRUE(found);
  geometry::Vec3f size{0.02f, 0.02f, 0.02f}, centre{tip[0].item<float>(), tip[1].item<float>(), tip[2].item<float>()};
  size[axis] = thick;
  centre[axis] = at;
  const auto plate = box_object("wall", size, centre);
  const auto& wall = *plate;
  auto frames = hands_at_rest(3, "wall");
  RefineOptions vertices_only;
  vertices_only.steps = 60;
  vertices_only.vertices = 300;
  vertices_only.spheres = 0;
  RefineReport rep;
  auto same = refine_penetration(frames, wall, hands, vertices_only, &rep);
  EXPECT_EQ(rep.depth_before_mm, 0.0);
  EXPECT_EQ(rep.steps, 0);
  EXPECT_TRUE(torch::equal(same, frames));
  RefineOptions o = vertices_only;
  o.spheres = RefineOptions{}.spheres;
  auto out = refine_penetration(frames, wall, hands, o, &rep);
  EXPECT_EQ(rep.steps, 60);
  EXPECT_GT(rep.sphere_before_mm, 3.0) << "the wall cuts the fingers' spheres";
  EXPECT_LT(rep.sphere_after_mm, 0.25 * rep.sphere_before_mm);
  EXPECT_LT(rep.depth_after_mm, 1.0);
  EXPECT_GT((out - frames).abs().max().item<float>(), 1e-3f);
  // The interpenetration volume the evaluation counts falls with it.
  auto volume = [&](const torch::Tensor& f) {
    data::HoiSequence seq{f, "wall", 20.0, torch::zeros({3})};
    auto posed = measure::pose_sequence(seq, test_support::webxr(hand::Side::kLeft), right);
    return measure::interpenetration_volume(posed, right, hand::Side::kRight, 1, wall, 0.002f);
  };
  const double before = volume(frames), after = volume(out);
  EXPECT_GT(before, 1e-7) << "the plate lies inside the finger";
  EXPECT_LT(after, 0.3 * before);
}

TEST(Refine, EscapeSearchGetsAHandOutOfABulkyObject) {
  REQUIRE_WEBXR_ASSETS();
  const auto& right = test_support::webxr(hand::Side::kRight);
  const HandSubset hands[2] = {make_hand_subset(test_support::webxr(hand::Side::kLeft), 300),
                               make_hand_subset(right, 300)};
  // A 6 cm slab round the palm: the palm's spheres on either side of its
  // mid-plane pull towards opposite faces.
  auto kp = right.rest_keypoints();
  auto palm = (kp[hand::kWrist] + kp[hand::kMiddleMcp]) / 2;
  auto normal = torch::cross(kp[hand::kIndexMcp] - kp[hand::kWrist], kp[hand::kPinkyMcp] - kp[hand::kWrist], 0);
  const int axis = normal.abs().argmax().item<int>();
  geometry::Vec3f size{0.2f, 0.2f, 0.2f}, centre{palm[0].item<float>(), palm[1].item<float>(), palm[2].item<float>()};
  size[axis] = 0.06f;
  const auto box = box_object("slab", size, centre);
  const auto& slab = *box;
  auto frames = hands_at_rest(3, "slab");
  RefineOptions o;
  o.steps = 60;
  o.vertices = 300;
  RefineReport with_escape, without;
  refine_penetration(frames, slab, hands, o, &with_escape);
  o.escape_cm = 0;
  refine_penetration(frames, slab, hands, o, &without);
  EXPECT_GT(with_escape.depth_before_mm, 10.0);
  EXPECT_LT(with_escape.sphere_after_mm, 0.5 * without.sphere_after_mm)
      << "with the escape " << with_escape.sphere_after_mm << " mm, without " << without.sphere_after_mm << " mm";
  EXPECT_LT(with_escape.depth_after_mm, 2.0);
  o.escape_cm = -1;
  EXPECT_THROW(refine_penetration(frames, slab, hands, o), hoi::Error);
}

// ---- model shapes, save / load ----------------------------------------------------------------

TEST(Tokenizer, EncodeDecodeShapesForLengthsNotDivisibleByFour) {
  torch::manual_seed(3);
  for (auto v : {Variant::decomposed, Variant::joint, Variant::separate}) {
    auto cfg = tiny_config(v);
    Tokenizer tok(cfg, HoiVqVae(cfg.model));
    for (int64_t T : {1, 30, 33, 40}) {
      auto seq = toy_sequence(T, 0.1, "box");
      auto ids = tok.encode(seq);
      ASSERT_EQ(ids.size(0), (T + 3) / 4) << to_string(v) << " T=" << T;
      ASSERT_EQ(ids.size(1), v == Variant::joint ? 1 : 3);
      auto back = tok.decode(ids, "box", T);
      EXPECT_EQ(back.frames.sizes(), (c10::IntArrayRef{T, 208}));
      EXPECT_EQ(back.object, "box");
    }
  }
}

TEST(Tokenizer, RelativeHandFeaturesInvertExactly) {
  auto cfg = tiny_config();
  cfg.model.relative_hands = true;
  HoiVqVae model(cfg.model);
  auto f = toy_sequence(12, 0.2, "box").frames;
  auto rel = model->to_feature_space(f);
  // Hand translations become hand minus object; everything else is untouched.
  EXPECT_TRUE(torch::allclose(rel.narrow(1, 195, 3), f.narrow(1, 195, 3) - f.narrow(1, 205, 3)));
  EXPECT_TRUE(torch::equal(rel.narrow(1, 0, 96), f.narrow(1, 0, 96)));
  EXPECT_TRUE(torch::equal(rel.narrow(1, 198, 10), f.narrow(1, 198, 10)));
  EXPECT_TRUE(torch::allclose(model->from_feature_space(rel), f, 1e-6, 1e-7));
  EXPECT_TRUE(torch::allclose(model->denormalize(model->normalize(f)), f, 1e-5, 1e-6));
}

TEST(Tokenizer, ObjectFrameHandsGateBetweenWorldAndObjectFrame) {
  namespace geo = hoi::geometry;
  auto cfg = tiny_config();
  cfg.model.object_frame_hands = true;
  torch::manual_seed(8);
  HoiVqVae model(cfg.model);
  // A non-trivial normalisation, which the composition has to undo and redo.
  model->set_normalization(torch::randn({208}) * 0.1, torch::rand({208}) + 0.5);
  auto f = toy_sequence(12, 0.4, "box").frames;  // [T, 208]
  const int64_t T = f.size(0);
  auto x = model->normalize(f);
  // The object-frame wrists worked out here from the components, as the decoder would predict them.
  auto RoT = geo::rot6d_to_matrix(f.narrow(1, 199, 6)).transpose(1, 2);
  auto to = f.narrow(1, 205, 3);
  auto extra = [&](double gate_logit) {
    std::vector<torch::Tensor> e;
    for (int off : {0, 99}) {
      auto r = torch::matmul(RoT, (f.narrow(1, off + 96, 3) - to).unsqueeze(2)).squeeze(2) * 10.0;
      auto rel6 = geo::matrix_to_rot6d(torch::matmul(RoT, geo::rot6d_to_matrix(f.narrow(1, off, 6)))) -
                  torch::tensor({1.0f, 0.0f, 0.0f, 1.0f, 0.0f, 0.0f});
      e.push_back(torch::cat({r, rel6, torch::full({T, 1}, gate_logit)}, 1));
    }
    return e;
  };
  // World predictions wrong in both wrists and translations.
  auto world = x.narrow(1, 0, 198).clone();
  world.narrow(1, 0, 6).add_(0.5);
  world.narrow(1, 96, 3).add_(1.0);
  world.narrow(1, 99, 6).add_(-0.5);
  world.narrow(1, 195, 3).add_(-1.0);
  auto obj = x.narrow(1, 198, 10).t().unsqueeze(0);
  auto compose = [&](double gate_logit) {
    auto e = extra(gate_logit);
    auto hands = torch::cat({world, e[0], e[1]}, 1).t().unsqueeze(0);  // [1, 218, T]
    return model->compose_hands(hands, obj).squeeze(0).t();            // [T, 198]
  };
  // Gate open: the wrists follow the object and land on the truth; the fingers come from the world part.
  EXPECT_TRUE(torch::allclose(compose(30.0), x.narrow(1, 0, 198), 1e-4, 1e-4));
  // Gate closed: the world prediction, unchanged.
  EXPECT_TRUE(torch::allclose(compose(-30.0), world, 1e-4, 1e-4));
  // Half open: the translation is the average of the two.
  auto half = compose(0.0).narrow(1, 96, 3);
  EXPECT_TRUE(torch::allclose(half, 0.5 * (world.narrow(1, 96, 3) + x.narrow(1, 96, 3)), 1e-4, 1e-4));

  // Only the decomposed variant has an object branch to follow.
  auto bad = tiny_config(Variant::joint);
  bad.model.object_frame_hands = true;
  EXPECT_THROW(HoiVqVae{bad.model}, hoi::Error);
}

TEST(Tokenizer, CodePhasesConditionEncoderAndDecoder) {
  auto cfg = tiny_config();
  cfg.model.code_phases = 4;
  auto model = live_model(cfg, 6);
  model->eval();
  torch::NoGradGuard ng;
  auto f = toy_sequence(32, 0.3, "box").frames.unsqueeze(0);  // [1, 32, 208]: 8 windows
  auto x = model->normalize(f);
  auto pts = torch::rand({1, 64, 3}) * 0.1;
  // A whole sequence starts at phase 0: forward, and encode followed by decode, agree.
  auto codes = model->encode(x, pts);
  EXPECT_TRUE(torch::allclose(model->forward(x, pts).recon, model->decode(codes, pts), 1e-5, 1e-6));
  EXPECT_TRUE(torch::equal(codes, model->encode(x, pts, torch::zeros({1}, torch::kLong))));
  // The same at another phase, which changes what the decoder makes of the same codes ...
  auto p2 = torch::full({1}, 2, torch::kLong);
  auto c2 = model->encode(x, pts, p2);
  EXPECT_TRUE(torch::allclose(model->forward(x, pts, 0.0, p2).recon, model->decode(c2, pts, p2), 1e-5, 1e-6));
  EXPECT_GT((model->decode(codes, pts, p2) - model->decode(codes, pts)).abs().max().item<double>(), 1e-4);
  // ... and phases count modulo code_phases.
  EXPECT_TRUE(
      torch::equal(model->decode(codes, pts, torch::full({1}, 6, torch::kLong)), model->decode(codes, pts, p2)));
  // A still input, 40 windows long: two windows in the middle, out of reach of the ends, differ
  // only by phase, so they are reconstructed differently; without phases, identically.
  auto still = x.narrow(1, 0, 1).expand({1, 160, 208}).contiguous();
  auto middle_gap = [&](HoiVqVae& m) {
    auto rec = m->forward(still, pts).recon.squeeze(0);
    return (rec.narrow(0, 76, 4) - rec.narrow(0, 80, 4)).abs().max().item<double>();
  };
  EXPECT_GT(middle_gap(model), 1e-4);
  auto plain = live_model(tiny_config(), 6);
  plain->eval();
  EXPECT_LT(middle_gap(plain), 1e-5);
  // One phase per row; the variants without an object branch have none.
  EXPECT_NE(message_of([&] { model->encode(x, pts, torch::zeros({2}, torch::kLong)); }).find("phase"),
            std::string::npos);
  auto bad = tiny_config(Variant::joint);
  bad.model.code_phases = 4;
  EXPECT_THROW(HoiVqVae{bad.model}, hoi::Error);
  EXPECT_NE(message_of([&] {
              config_from_json(
                  {{"format", "hoigpt-tokenizer-1"}, {"variant", "joint"}, {"model", {{"code_phases", 4}}}},
                  "cfg.json");
            }).find("code_phases"),
            std::string::npos);
  EXPECT_THROW(config_from_json({{"format", "hoigpt-tokenizer-1"}, {"model", {{"code_phases", -1}}}}, "cfg.json"),
               hoi::Error);
}

TEST(Tokenizer, SaveLoadGivesIdenticalOutputs) {
  for (int option : {0, 1, 2}) {
    const bool object_frame = option == 1;
    auto cfg = tiny_config();
    cfg.model.object_frame_hands = object_frame;
    if (option == 2) cfg.model.code_phases = 4;
    auto model = live_model(cfg, 4);
    auto dir = temp_dir("saveload");
    save_model_folder(dir.string(), cfg, model);
    Tokenizer a(cfg, model);
    auto b = Tokenizer::load(dir.string());
    auto seq = toy_sequence(37, 0.3, "sphere");
    auto ia = a.encode(seq), ib = b.encode(seq);
    ASSERT_EQ(ia.sizes(), (c10::IntArrayRef{10, 3})) << "option " << option;
    EXPECT_TRUE(torch::equal(ia, ib));
    auto back = a.decode(ia, "sphere", 37);
    EXPECT_TRUE(torch::isfinite(back.frames).all().item<bool>());
    EXPECT_TRUE(torch::equal(back.frames, b.decode(ib, "sphere", 37).frames));
    EXPECT_EQ(to_json(b.config()), to_json(cfg));
  }
}

TEST(Tokenizer, LoadErrorsNameTheProblem) {
  auto dir = temp_dir("loaderr");
  EXPECT_NE(message_of([&] { Tokenizer::load((dir / "nope").string()); }).find("not a model folder"),
            std::string::npos);
  auto cfg = tiny_config();
  HoiVqVae model(cfg.model);
  save_model_folder(dir.string(), cfg, model);
  // Truncated weights.
  auto path = (dir / "model.safetensors").string();
  auto bytes = hoi::read_file(path);
  { std::ofstream(path, std::ios::binary) << bytes.substr(0, bytes.size() / 2); }
  EXPECT_NE(message_of([&] { Tokenizer::load(dir.string()); }).find("model.safetensors"), std::string::npos);
  // Weights of another size.
  auto other = tiny_config();
  other.model.width = 48;
  save_model_folder(dir.string(), other, HoiVqVae(other.model));
  hoi::write_file_atomic((dir / "config.json").string(), to_json(cfg).dump());
  EXPECT_NE(message_of([&] { Tokenizer::load(dir.string()); }).find("has shape"), std::string::npos);
  // A config with an unknown key.
  auto j = to_json(cfg);
  j["model"]["widht"] = 3;
  hoi::write_file_atomic((dir / "config.json").string(), j.dump());
  EXPECT_NE(message_of([&] { Tokenizer::load(dir.string()); }).find("unknown key 'widht'"), std::string::npos);
  EXPECT_NE(message_of([] { preset("huge"); }).find("choose tiny, small or paper"), std::string::npos);
  EXPECT_NE(message_of([] { variant_from_string("fused"); }).find("decomposed, joint or separate"), std::string::npos);
}

TEST(Tokenizer, ModelFolderSetsTheDecodeRefinement) {
  REQUIRE_WEBXR_ASSETS();
  auto cfg = tiny_config();
  EXPECT_EQ(Tokenizer(cfg, HoiVqVae(cfg.model)).refine_steps(), 0);  // off unless the folder says so
  cfg.decode.refine_steps = 7;
  auto back = config_from_json(to_json(cfg), "test");
  EXPECT_EQ(back.decode.refine_steps, 7);
  Tokenizer tok(back, HoiVqVae(back.model));
  EXPECT_EQ(tok.refine_steps(), 7);
  RefineOptions off;
  tok.set_refinement(off);
  EXPECT_EQ(tok.refine_steps(), 0);
  auto j = to_json(cfg);
  j["decode"]["refine_steps"] = -2;
  EXPECT_NE(message_of([&] { config_from_json(j, "cfg.json"); }).find("decode.refine_steps"), std::string::npos);
  j["decode"] = {{"refine", 3}};
  EXPECT_NE(message_of([&] { config_from_json(j, "cfg.json"); }).find("unknown key 'refine'"), std::string::npos);
}

TEST(Tokenizer, RejectsBadInput) {
  auto cfg = tiny_config();
  Tokenizer tok(cfg, HoiVqVae(cfg.model));
  auto seq = toy_sequence(20, 0, "box");
  seq.frames[3][5] = std::nan("");
  EXPECT_NE(message_of([&] { tok.encode(seq); }).find("NaN"), std::string::npos);
  EXPECT_NE(message_of([&] {
              tok.decode(torch::zeros({4, 2}, torch::kLong), "box");
            }).find("[windows, 3]"),
            std::string::npos);
  EXPECT_NE(message_of([&] {
              tok.decode(torch::full({2, 3}, 999, torch::kLong), "box");
            }).find("outside the codebook"),
            std::string::npos);
  EXPECT_NE(message_of([&] {
              tok.decode(torch::zeros({2, 3}, torch::kLong), "box", 9);
            }).find("more than the 8 frames"),
            std::string::npos);
  EXPECT_NE(message_of([&] {
              tok.decode(torch::zeros({2, 3}, torch::kLong), "spaceship");
            }).find("spaceship"),
            std::string::npos);
}

// ---- training ------------------------------------------------------------------------------------

namespace {
// A tiny config of `steps` steps and quiet one-worker options over a toy dataset of 6 + 2
// sequences written under root/data.
TokenizerConfig short_run_config(int steps) {
  auto cfg = tiny_config();
  cfg.train.steps = steps;
  cfg.train.save_every = 100;
  cfg.train.val_every = 6;
  cfg.train.log_every = 3;
  return cfg;
}
TrainOptions toy_training(const fs::path& root, std::ostream* log) {
  write_toy_dataset(root / "data", 6, 2);
  TrainOptions o;
  o.data_dir = (root / "data").string();
  o.log = log;
  o.workers = 1;
  return o;
}
}  // namespace

TEST(TokenizerTraining, ResumeContinuesExactly) {
  REQUIRE_WEBXR_ASSETS();
  auto root = temp_dir("resume");
  auto cfg = short_run_config(12);
  std::ostringstream quiet;
  auto o = toy_training(root, &quiet);
  o.out_dir = (root / "straight").string();
  // The checkpoint hook sees every checkpoint with the log so far (the CLI draws loss.png there).
  std::vector<int64_t> hooked;
  o.on_checkpoint = [&](const std::string& dir, const std::vector<nlohmann::json>& lines) {
    EXPECT_EQ(dir, (root / "straight").string());
    hooked.push_back(lines.empty() ? -1 : lines.back()["step"].get<int64_t>());
  };
  train_tokenizer(cfg, o);
  EXPECT_EQ(hooked, (std::vector<int64_t>{12}));  // save_every is past the run: the last step only
  o.on_checkpoint = nullptr;
  o.out_dir = (root / "interrupted").string();
  o.stop_after = 5;
  train_tokenizer(cfg, o);
  auto mid = io::load_safetensors((root / "interrupted" / "model.safetensors").string());
  o.stop_after = 0;
  o.resume = true;
  train_tokenizer(cfg, o);
  o.resume = false;
  o.stop_after = 5;
  o.out_dir = (root / "five").string();
  train_tokenizer(cfg, o);
  auto five = io::load_safetensors((root / "five" / "model.safetensors").string());
  for (const auto& [name, t] : five.tensors)
    EXPECT_TRUE(torch::equal(t, mid.tensors.at(name))) << "at step 5: " << name;
  auto a = io::load_safetensors((root / "straight" / "model.safetensors").string());
  auto b = io::load_safetensors((root / "interrupted" / "model.safetensors").string());
  ASSERT_EQ(a.tensors.size(), b.tensors.size());
  for (const auto& [name, t] : a.tensors) EXPECT_TRUE(torch::equal(t, b.tensors.at(name))) << name;
  auto last_loss = [](const fs::path& log) {
    std::ifstream in(log);
    double loss = -1;
    for (std::string line; std::getline(in, line);) {
      auto j = nlohmann::json::parse(line);
      if (j.contains("loss") && j["step"] == 12) loss = j["loss"];
    }
    return loss;
  };
  EXPECT_GT(last_loss(root / "straight" / "log.jsonl"), 0);
  EXPECT_EQ(last_loss(root / "straight" / "log.jsonl"), last_loss(root / "interrupted" / "log.jsonl"));
  // A second run into the same folder without --resume is refused, naming the fix.
  o.resume = false;
  EXPECT_NE(message_of([&] { train_tokenizer(cfg, o); }).find("--resume"), std::string::npos);
}

TEST(TokenizerTraining, InitFineTunesFromAModelFolder) {
  REQUIRE_WEBXR_ASSETS();
  auto root = temp_dir("init");
  auto cfg = short_run_config(6);
  std::ostringstream quiet;
  auto o = toy_training(root, &quiet);
  o.out_dir = (root / "source").string();
  train_tokenizer(cfg, o);
  // The fine-tune asks for another width and seed: the sizes come from the source folder, and
  // with a vanishing learning rate the weights stay the source's, not a fresh initialisation's.
  auto tune = cfg;
  tune.model.width = 48;
  tune.train.lr = 1e-12;
  tune.train.seed = 7;
  o.init_dir = (root / "source").string();
  o.out_dir = (root / "tuned").string();
  train_tokenizer(tune, o);
  EXPECT_EQ(load_config(o.out_dir).model.width, cfg.model.width);
  auto src = io::load_safetensors((root / "source" / "model.safetensors").string()).tensors;
  auto tuned = io::load_safetensors((root / "tuned" / "model.safetensors").string()).tensors;
  EXPECT_TRUE(torch::equal(tuned.at("feature_mean"), src.at("feature_mean")));
  EXPECT_TRUE(torch::equal(tuned.at("feature_std"), src.at("feature_std")));
  torch::manual_seed(7);
  auto fresh = io::module_tensors(*HoiVqVae(cfg.model));
  int compared = 0;
  for (const auto& [name, t] : src) {
    if (name.find("weight") == std::string::npos || name.find("codebook") != std::string::npos) continue;
    EXPECT_TRUE(torch::allclose(tuned.at(name), t, 0, 1e-6)) << name;
    if (!torch::allclose(fresh.at(name), t, 0, 1e-3)) ++compared;
  }
  EXPECT_GT(compared, 5);  // the check above would have caught a fresh initialisation
  // --init and --resume together are refused; an --init folder that is no model folder is named.
  o.resume = true;
  EXPECT_NE(message_of([&] { train_tokenizer(tune, o); }).find("pass one of them"), std::string::npos);
  o.resume = false;
  o.init_dir = (root / "data").string();
  o.out_dir = (root / "bad").string();
  EXPECT_NE(message_of([&] { train_tokenizer(tune, o); }).find("config.json"), std::string::npos);
}

TEST(TokenizerTraining, FreezeKeepsTheTokensAndTrainsTheDecoders) {
  REQUIRE_WEBXR_ASSETS();
  auto root = temp_dir("freeze");
  auto cfg = short_run_config(6);
  std::ostringstream quiet;
  auto o = toy_training(root, &quiet);
  o.out_dir = (root / "source").string();
  train_tokenizer(cfg, o);
  const auto src = io::load_safetensors((root / "source" / "model.safetensors").string()).tensors;
  auto tuned_with = [&](const std::string& part) {
    auto tune = cfg;
    tune.train.freeze = part;
    tune.train.lr = 1e-2;
    tune.loss.articulation_weight = 50;
    o.init_dir = (root / "source").string();
    o.out_dir = (root / part).string();
    train_tokenizer(tune, o);
    return io::load_safetensors((root / part / "model.safetensors").string()).tensors;
  };
  auto starts = [](const std::string& name, std::initializer_list<const char*> prefixes) {
    for (const char* p : prefixes)
      if (name.rfind(p, 0) == 0) return true;
    return false;
  };
  const auto hand_side = {"pointnet.",     "cond_hand.",          "handedness.",
                          "hand_encoder.", "phase_hand_encoder.", "hand_codebook."};
  const auto object_side = {"cond_object.", "object_encoder.", "phase_object_encoder.", "object_codebook."};
  const auto decoders = {"object_decoder.", "hand_decoder.", "object_motion_encoder.", "proj_"};
  // "encoders": every encoder and codebook (EMA statistics included) stays, the decoders learn.
  auto enc = tuned_with("encoders");
  int kept = 0, moved = 0;
  for (const auto& [name, t] : src) {
    if (starts(name, hand_side) || starts(name, object_side)) {
      EXPECT_TRUE(torch::equal(enc.at(name), t)) << name;
      ++kept;
    } else if (starts(name, decoders) && !torch::equal(enc.at(name), t)) {
      ++moved;
    }
  }
  EXPECT_GT(kept, 10);
  EXPECT_GT(moved, 5);
  // ... so every sequence keeps its token ids.
  auto ds = data::Dataset::open(o.data_dir, {"box", "sphere"});
  auto seq = ds.load("train_0");
  auto before = Tokenizer::load((root / "source").string()), after = Tokenizer::load((root / "encoders").string());
  EXPECT_TRUE(torch::equal(before.encode(seq), after.encode(seq)));
  EXPECT_FALSE(torch::allclose(before.reconstruct(seq).frames, after.reconstruct(seq).frames));
  // "hands": the hand side stays, the object encoder learns.
  auto hands = tuned_with("hands");
  bool object_moved = false;
  for (const auto& [name, t] : src) {
    if (starts(name, hand_side)) EXPECT_TRUE(torch::equal(hands.at(name), t)) << name;
    if (name.rfind("object_encoder.", 0) == 0 && !torch::equal(hands.at(name), t)) object_moved = true;
  }
  EXPECT_TRUE(object_moved);
  EXPECT_EQ(load_config((root / "hands").string()).train.freeze, "hands");
  // Freezing needs trained weights to keep, and a part the variant has.
  auto fresh = cfg;
  fresh.train.freeze = "encoders";
  o.init_dir.clear();
  o.out_dir = (root / "fresh").string();
  EXPECT_NE(message_of([&] { train_tokenizer(fresh, o); }).find("--init"), std::string::npos);
  auto j = to_json(cfg);
  j["train"]["freeze"] = "wrists";
  EXPECT_NE(message_of([&] { config_from_json(j, "c.json"); }).find("train.freeze"), std::string::npos);
}

TEST(TokenizerTraining, TinyModelOverfitsAHandfulOfSequences) {
  REQUIRE_WEBXR_ASSETS();
  auto root = temp_dir("overfit");
  write_toy_dataset(root / "data", 4, 1, 32);
  auto cfg = tiny_config();
  cfg.train.steps = 300;
  cfg.train.val_every = 300;
  cfg.train.save_every = 300;
  cfg.train.log_every = 20;
  cfg.loss.mask_prob = 0;
  cfg.loss.penetration = cfg.loss.contact = cfg.loss.region = 0;  // the plain VQ-VAE must fit on its own
  std::ostringstream quiet;
  TrainOptions o;
  o.data_dir = (root / "data").string();
  o.out_dir = (root / "model").string();
  o.log = &quiet;
  o.workers = 1;
  train_tokenizer(cfg, o);
  std::vector<double> recon;
  std::ifstream in(root / "model" / "log.jsonl");
  for (std::string line; std::getline(in, line);) {
    auto j = nlohmann::json::parse(line);
    if (j.contains("recon")) recon.push_back(j["recon"]);
  }
  ASSERT_GE(recon.size(), 10u);
  EXPECT_LT(recon.back(), 0.25 * recon.front()) << "first " << recon.front() << " last " << recon.back();
  // The trained model reconstructs a training sequence far better than a fresh one.
  auto tok = Tokenizer::load(o.out_dir);
  auto ds = data::Dataset::open(o.data_dir, {"box", "sphere"});
  auto seq = ds.load("train_0");
  Tokenizer fresh(cfg, HoiVqVae(cfg.model));
  auto err = [&](const Tokenizer& t) { return (t.reconstruct(seq).frames - seq.frames).abs().mean().item<double>(); };
  EXPECT_LT(err(tok), 0.5 * err(fresh));
}

// ---- token text and corpora ----------------------------------------------------------------------

TEST(TokenText, RoundTripAndMalformedStreams) {
  auto ids = torch::tensor({{12, 507, 3}, {0, 1, 511}}, torch::kLong);
  const auto text = hoi_text(ids);
  EXPECT_EQ(text, "<hoi> <hand_12> <hand_507> <obj_3> <hand_0> <hand_1> <obj_511> </hoi>");
  EXPECT_TRUE(torch::equal(parse_hoi_text(text, 512, 512), ids));
  auto err = [](const std::string& s) { return message_of([&] { parse_hoi_text(s, 512, 512); }); };
  EXPECT_NE(err("").find("empty"), std::string::npos);
  EXPECT_NE(err("<hand_1> <hand_2> <obj_3> </hoi>").find("start with <hoi>"), std::string::npos);
  EXPECT_NE(err("<hoi> <hand_1> <hand_2> <obj_3>").find("no closing </hoi>"), std::string::npos);
  EXPECT_NE(err("<hoi> <hand_1> <obj_2> <obj_3> </hoi>").find("expected a <hand_N> token"), std::string::npos);
  EXPECT_NE(err("<hoi> <hand_1> <hand_2> <obj_512> </hoi>").find("outside the codebook"), std::string::npos);
  EXPECT_NE(err("<hoi> <hand_1> <hand_2> </hoi>").find("ends inside a window"), std::string::npos);
  EXPECT_NE(err("<hoi> </hoi>").find("no window"), std::string::npos);
  EXPECT_NE(err("<hoi> <hand_x> <hand_2> <obj_1> </hoi>").find("not a number"), std::string::npos);
  EXPECT_NE(err("<hoi> <hand_1> <hand_2> <obj_1> </hoi> <hand_3>").find("nothing may follow"), std::string::npos);
}

TEST(TokenCorpus, EncodeSaveLoadDecode) {
  auto root = temp_dir("corpus");
  write_toy_dataset(root / "data", 3, 2, 30);
  auto cfg = tiny_config();
  auto model = live_model(cfg, 6);
  Tokenizer tok(cfg, model);
  auto ds = data::Dataset::open((root / "data").string(), {"box", "sphere"});
  auto c = encode_dataset(tok, ds, "", "toy", 1);
  ASSERT_EQ(c.size(), 5u);
  save_corpus((root / "tokens").string(), c);
  auto back = load_corpus((root / "tokens").string());
  ASSERT_EQ(back.size(), 5u);
  for (size_t i = 0; i < c.size(); ++i) {
    EXPECT_TRUE(torch::equal(back.ids[i], c.ids[i]));
    EXPECT_EQ(back.infos[i].id, c.infos[i].id);
    EXPECT_EQ(back.ids[i].size(0), (c.infos[i].n_frames + 3) / 4);
  }
  std::ifstream jl(root / "tokens" / "tokens.jsonl");
  std::string first;
  std::getline(jl, first);
  auto j = nlohmann::json::parse(first);
  EXPECT_TRUE(torch::equal(parse_hoi_text(j["tokens"], 32, 32), c.ids[0]));
  decode_corpus(tok, back, (root / "decoded").string(), 1);
  auto dec = data::Dataset::open((root / "decoded").string(), {"box", "sphere"});
  ASSERT_EQ(dec.sequences().size(), 5u);
  auto s0 = dec.load(c.infos[0].id);
  EXPECT_TRUE(torch::allclose(s0.frames, tok.decode(c.ids[0], c.infos[0].object, c.infos[0].n_frames).frames));
  // A corrupted corpus is refused with its file named.
  auto tpath = (root / "tokens" / "tokens.safetensors").string();
  auto bytes = hoi::read_file(tpath);
  { std::ofstream(tpath, std::ios::binary) << bytes.substr(0, bytes.size() - 7); }
  EXPECT_NE(message_of([&] { load_corpus((root / "tokens").string()); }).find("tokens.safetensors"), std::string::npos);
}

// ---- schedule pieces and reconstruction metrics ----------------------------------------------------

TEST(TokenizerTraining, FeatureWeightsAndGeometryRamp) {
  LossConfig l;
  auto w = feature_weights(l);
  EXPECT_NEAR(w.mean().item<float>(), 1.0f, 1e-5);
  EXPECT_NEAR((w[96] / w[10]).item<float>(), static_cast<float>(l.translation_weight), 1e-4);   // left translation
  EXPECT_NEAR((w[205] / w[10]).item<float>(), static_cast<float>(l.translation_weight), 1e-4);  // object translation
  EXPECT_NEAR((w[99] / w[10]).item<float>(), static_cast<float>(l.root_weight), 1e-4);          // right wrist rotation
  EXPECT_NEAR((w[199] / w[10]).item<float>(), static_cast<float>(l.root_weight), 1e-4);         // object rotation
  // A wrist weight of its own moves the wrists only.
  l.wrist_weight = 25;
  auto ww = feature_weights(l);
  EXPECT_NEAR(ww.mean().item<float>(), 1.0f, 1e-5);
  EXPECT_NEAR((ww[0] / ww[10]).item<float>(), 25.f, 1e-3);    // left wrist rotation
  EXPECT_NEAR((ww[104] / ww[10]).item<float>(), 25.f, 1e-3);  // right wrist rotation
  EXPECT_NEAR((ww[199] / ww[10]).item<float>(), static_cast<float>(l.root_weight), 1e-4);
  EXPECT_NEAR((ww[96] / ww[10]).item<float>(), static_cast<float>(l.translation_weight), 1e-4);
  // So does the articulation's: the angle alone, not the object's rotation beside it.
  l.articulation_weight = 200;
  auto wa = feature_weights(l);
  EXPECT_NEAR(wa.mean().item<float>(), 1.0f, 1e-5);
  EXPECT_NEAR((wa[198] / wa[10]).item<float>(), 200.f, 1e-2);
  EXPECT_NEAR((wa[199] / wa[10]).item<float>(), static_cast<float>(l.root_weight), 1e-4);
  auto c = preset("small");
  c.train.steps = 1000;
  EXPECT_EQ(geometry_scale(c, 0), 0.0);
  EXPECT_EQ(geometry_scale(c, 299), 0.0);
  EXPECT_NEAR(geometry_scale(c, 400), 0.5, 1e-9);
  EXPECT_EQ(geometry_scale(c, 999), 1.0);
}

TEST(TokenizerTraining, FrameSamplingDrawsSequencesByLength) {
  // Two objects; sequence i is filled with the value i so a window says where it came from.
  SplitData split;
  const std::vector<int64_t> lengths = {8, 72, 16, 48};
  for (size_t i = 0; i < lengths.size(); ++i) {
    split.frames.push_back(torch::full({lengths[i], 208}, static_cast<float>(i)));
    split.object_index.push_back(static_cast<int>(i % 2));
  }
  split.by_object = {{0, 2}, {1, 3}};
  auto shares = [&](bool by_length) {
    std::vector<double> n(lengths.size(), 0.0);
    std::mt19937_64 rng(11);
    const int batches = 500, batch = 8;
    for (int k = 0; k < batches; ++k) {
      auto b = sample_batch(split, batch, 16, rng, 2, by_length);
      EXPECT_EQ(b.frames.sizes(), (std::vector<int64_t>{batch, 16, 208}));
      for (int w = 0; w < batch; ++w) {
        const int s = static_cast<int>(b.frames[w][0][0].item<float>());
        EXPECT_EQ(b.object_index[static_cast<size_t>(w)], s % 2);
        EXPECT_EQ(b.object_index[static_cast<size_t>(w)],
                  b.object_index[static_cast<size_t>(w / 4 * 4)]);  // blocks share an object
        n[static_cast<size_t>(s)] += 1.0 / (batches * batch);
      }
    }
    return n;
  };
  const auto uniform = shares(false), by_length = shares(true);
  const double total = 8 + 72 + 16 + 48;
  for (size_t i = 0; i < lengths.size(); ++i) {
    EXPECT_NEAR(uniform[i], 0.25, 0.03) << "sequence " << i;
    EXPECT_NEAR(by_length[i], static_cast<double>(lengths[i]) / total, 0.03) << "sequence " << i;
  }
  // The config names the choice and rejects anything else.
  auto cfg = tiny_config();
  EXPECT_EQ(cfg.train.sampling, "sequence");
  cfg.train.sampling = "frame";
  EXPECT_EQ(config_from_json(to_json(cfg), "test").train.sampling, "frame");
  auto j = to_json(cfg);
  j["train"]["sampling"] = "frames";
  EXPECT_NE(message_of([&] { config_from_json(j, "cfg.json"); }).find("train.sampling"), std::string::npos);
}

namespace {
// A training split of 3 toy sequences written under temp_dir(name), and one batch of 4 windows
// of 32 frames from it with their object points: what a loss test feeds LossComputer.
struct LossFixture {
  SplitData split;
  Batch batch;
  torch::Tensor points;
};
LossFixture loss_fixture(const std::string& name) {
  auto root = temp_dir(name);
  write_toy_dataset(root / "data", 3, 1, 32);
  objects::ObjectLibrary library;
  auto ds = data::Dataset::open((root / "data").string(), {"box", "sphere"});
  LossFixture f;
  f.split = load_split(ds, "train", library, 1);
  std::mt19937_64 rng(3);
  f.batch = sample_batch(f.split, 4, 32, rng, 2);
  f.points = batch_points(object_point_table(f.split.objects, tiny_config().model.points), f.batch);
  return f;
}
}  // namespace

TEST(TokenizerTraining, KeypointTermAddsItsWeightedErrorToTheLoss) {
  REQUIRE_WEBXR_ASSETS();
  auto [split, batch, points] = loss_fixture("keypoint");
  auto cfg = tiny_config();
  auto model = live_model(cfg, 8);
  model->eval();
  // With the geometric terms off (geo_scale 0), the loss differs by exactly keypoint * error.
  StepStats off, on;
  const double base = LossComputer(cfg, split.objects).compute(model, batch, points, false, off, 0.0).item<double>();
  EXPECT_EQ(off.keypoint, 0.0);
  cfg.loss.keypoint = 0.5;
  const double with = LossComputer(cfg, split.objects).compute(model, batch, points, false, on, 0.0).item<double>();
  EXPECT_GT(on.keypoint, 0.1);  // an untrained model's hands are centimetres off
  EXPECT_NEAR(with - base, 0.5 * on.keypoint, 1e-4 * std::max(1.0, with));
  EXPECT_EQ(on.penetration, 0.0);  // the geometric terms stay off
}

TEST(TokenizerTraining, ArticulationReconSquaresTheAngleColumnAlone) {
  REQUIRE_WEBXR_ASSETS();
  auto [split, batch, points] = loss_fixture("artrecon");
  auto cfg = tiny_config();
  cfg.loss.articulation_weight = 40;
  auto model = live_model(cfg, 8);
  model->eval();
  torch::NoGradGuard ng;
  auto x = model->normalize(batch.frames);
  auto e = model->forward(x, points).recon - x;  // deterministic in eval mode
  const auto w = feature_weights(cfg.loss);
  auto expected = [&](bool squared) {
    auto err = e.abs().clone();
    if (squared) err.select(2, data::layout::kObject).copy_(e.select(2, data::layout::kObject).pow(2));
    return (err * w).mean().item<double>();
  };
  StepStats l1, l2;
  LossComputer(cfg, split.objects).compute(model, batch, points, false, l1, 0.0);
  cfg.loss.articulation_recon = "l2";
  LossComputer(cfg, split.objects).compute(model, batch, points, false, l2, 0.0);
  EXPECT_NEAR(l1.recon, expected(false), 1e-5);
  EXPECT_NEAR(l2.recon, expected(true), 1e-5);
  EXPECT_GT(std::abs(l2.recon - l1.recon), 1e-4);  // an untrained decoder misses the angle
  auto j = to_json(cfg);
  j["loss"]["articulation_recon"] = "cubic";
  EXPECT_NE(message_of([&] { config_from_json(j, "c.json"); }).find("loss.articulation_recon"), std::string::npos);
}

TEST(TokenizerEval, ReconstructionMetricsOnAToySplit) {
  REQUIRE_WEBXR_ASSETS();
  auto root = temp_dir("eval");
  write_toy_dataset(root / "data", 2, 3, 30);
  auto cfg = tiny_config();
  auto model = live_model(cfg, 7);
  Tokenizer tok(cfg, model);
  auto ds = data::Dataset::open((root / "data").string(), {"box", "sphere"});
  ReconEvalOptions o;
  o.iv_frames = 6;
  o.workers = 1;
  std::vector<data::HoiSequence> recon;
  const auto scores = evaluate_reconstruction(tok, ds, o, &recon);
  auto j = scores.to_json();  // the typed result and its JSON agree
  EXPECT_EQ(scores.sequences, 3);
  EXPECT_EQ(j["hand_mpjpe_mm"].get<double>(), scores.hand_mpjpe_mm);
  ASSERT_TRUE(scores.iv_ratio.has_value() || scores.iv_cm3[1] == 0);
  EXPECT_EQ(scores.translation_by_state.size(), 3u);
  EXPECT_EQ(j["sequences"], 3);
  // The reconstructions handed back are the split's, in order.
  ASSERT_EQ(recon.size(), 3u);
  auto infos = ds.split("test");
  for (size_t i = 0; i < infos.size(); ++i)
    EXPECT_TRUE(torch::allclose(recon[i].frames, tok.reconstruct(ds.load(infos[i].id)).frames)) << infos[i].id;
  EXPECT_EQ(j["frames"].get<double>(), 36 + 39 + 42);
  for (const char* k : {"hand_mpjpe_mm", "hand_mpjpe_root_relative_mm", "hand_translation_mm", "object_translation_mm",
                        "object_rotation_deg", "contact_agreement"}) {
    ASSERT_TRUE(j[k].is_number()) << k;
    EXPECT_TRUE(std::isfinite(j[k].get<double>())) << k;
    EXPECT_GE(j[k].get<double>(), 0) << k;
  }
  EXPECT_GT(j["hand_mpjpe_mm"].get<double>(), 0);  // an untrained model does not reconstruct
  EXPECT_GT(j["hand_mpjpe_root_relative_mm"].get<double>(), 0);
  // Keypoint 0 is the wrist, which the translation moves: per keypoint, the root-relative error is
  // at most the world error plus the wrist's.
  EXPECT_LE(j["hand_mpjpe_root_relative_mm"].get<double>(),
            j["hand_mpjpe_mm"].get<double>() + j["hand_translation_mm"].get<double>() + 1e-6);
  EXPECT_LE(j["contact_agreement"].get<double>(), 1.0);
  EXPECT_TRUE(j["articulation_deg"].is_number());  // the box (ARCTIC's) is articulated
  // The wrist error split by state covers every hand-frame once and averages back to the whole.
  const auto& by = j["hand_translation_by_state"];
  EXPECT_NEAR(by["held"]["share"].get<double>(), 3 * 15 / (2.0 * (36 + 39 + 42)), 1e-12);
  double share = 0, mm = 0;
  for (const char* k : {"held", "free_still", "free_moving"}) {
    share += by[k]["share"].get<double>();
    if (by[k]["share"].get<double>() > 0) mm += by[k]["share"].get<double>() * by[k]["mm"].get<double>();
  }
  EXPECT_NEAR(share, 1.0, 1e-12);
  EXPECT_NEAR(mm, j["hand_translation_mm"].get<double>(), 1e-3);
  // The same by action: the left hand lifts where it holds, every other hand-frame is "none".
  const auto& act = j["hand_translation_by_action"];
  ASSERT_EQ(act.size(), 2u);
  EXPECT_NEAR(act["lift"]["share"].get<double>(), by["held"]["share"].get<double>(), 1e-12);
  EXPECT_NEAR(act["lift"]["mm"].get<double>(), by["held"]["mm"].get<double>(), 1e-6);
  EXPECT_NEAR(act["lift"]["share"].get<double>() * act["lift"]["mm"].get<double>() +
                  act["none"]["share"].get<double>() * act["none"]["mm"].get<double>(),
              j["hand_translation_mm"].get<double>(), 1e-3);
  ASSERT_EQ(j["codebooks"].size(), 2u);
  for (const auto& b : j["codebooks"]) {
    EXPECT_GE(b["used"].get<int>(), 1);
    EXPECT_LE(b["usage"].get<double>(), 1.0);
    EXPECT_GE(b["perplexity"].get<double>(), 1.0 - 1e-9);
    EXPECT_LE(b["perplexity"].get<double>(), b["used"].get<double>() + 1e-6);
  }
  EXPECT_NE(message_of([&] {
              ReconEvalOptions bad;
              bad.split = "val";
              evaluate_reconstruction(tok, ds, bad);
            }).find("no sequences in split 'val'"),
            std::string::npos);
}

// ---- code search ---------------------------------------------------------------------------------

// A live tiny model, its tokenizer and a 30-frame toy sequence with a box, as the search reads it.
struct SearchToy {
  TokenizerConfig cfg;
  HoiVqVae model;
  Tokenizer tok;
  data::HoiSequence seq;
  torch::Tensor frames, x, points;
  explicit SearchToy(Variant v, int64_t frames_long = 30)
      : cfg(tiny_config(v)),
        model(live_model(cfg, 11)),
        tok(cfg, model),  // Tokenizer sets eval mode
        seq(toy_sequence(frames_long, 0.4, "box")) {
    frames = pad_frames(seq.frames, 4);
    x = model->normalize(frames).unsqueeze(0);
    points = tok.object_points("box").unsqueeze(0);
  }
};

TEST(CodeSearch, LowersTheDecodedErrorAndReportsItExactly) {
  REQUIRE_WEBXR_ASSETS();
  for (auto v : {Variant::decomposed, Variant::joint}) {
    SearchToy toy(v);
    auto& cfg = toy.cfg;
    auto& model = toy.model;
    auto& tok = toy.tok;
    auto& seq = toy.seq;
    auto& frames = toy.frames;
    auto& x = toy.x;
    auto& points = toy.points;
    objects::ObjectLibrary lib;
    HandSubset hands[2];
    for (int s = 0; s < 2; ++s)
      hands[s] = make_hand_subset(*hand::load_hand_model("webxr", static_cast<hand::Side>(s)), 16);
    // The objective with object_weight 0 is the mean keypoint error of both hands (mm): measured
    // here independently of the search.
    auto mpjpe = [&](const torch::Tensor& ids) {
      torch::NoGradGuard ng;
      auto dec = model->denormalize(model->decode(ids.unsqueeze(0), points)).squeeze(0);
      const auto pd = split_frames(dec), pt = split_frames(frames);
      auto pr = hand::pose_both_hands(hands, pd.hand_rot, pd.hand_trans).keypoints;
      auto gt = hand::pose_both_hands(hands, pt.hand_rot, pt.hand_trans).keypoints;
      return (pr - gt).norm(2, 2).mean().item<double>() * 1000.0;
    };
    SearchOptions o;
    o.object_weight = 0;
    o.candidates = 8;
    SearchReport r0, r2;
    auto nearest = search_codes(*model, x, points, frames, *lib.get("box"), hands, o, &r0);  // sweeps 0
    EXPECT_TRUE(torch::equal(nearest, model->encode(x, points).squeeze(0))) << to_string(v);
    EXPECT_NEAR(r0.error_before_mm, mpjpe(nearest), 1e-3);
    EXPECT_EQ(r0.swaps, 0);
    o.sweeps = 2;
    auto found = search_codes(*model, x, points, frames, *lib.get("box"), hands, o, &r2);
    ASSERT_EQ(found.sizes(), nearest.sizes());
    EXPECT_GT(r2.swaps, 0) << to_string(v);
    EXPECT_LT(r2.error_after_mm, r2.error_before_mm) << to_string(v);
    EXPECT_NEAR(r2.error_after_mm, mpjpe(found), 1e-3) << to_string(v);
    EXPECT_LT(found.max().item<int64_t>(), cfg.model.hand_codes);
    // Its time profile: each pass over a stream decodes every window's K candidates over the
    // whole sequence, and the measurement's parts lie inside the measurement.
    EXPECT_EQ(r0.decodes, 0);
    ASSERT_GT(r2.decodes, 0);
    EXPECT_EQ(r2.decodes % found.size(0), 0);
    // (a hand token's candidates are decoded on the frames they reach, at most the whole sequence)
    EXPECT_LE(r2.decoded_frames, r2.decodes * o.candidates * found.size(0) * cfg.model.frames_per_code());
    EXPECT_GE(r2.decoded_frames,
              r2.decodes * o.candidates *
                  std::min<int64_t>(found.size(0) * cfg.model.frames_per_code(), cfg.model.frames_per_code() + 1));
    EXPECT_GT(r2.decode_seconds, 0);
    EXPECT_GT(r2.pose_seconds, 0);
    EXPECT_LE(r2.pose_seconds + r2.volume_seconds, r2.measure_seconds);
    // Through the tokenizer: encode searches once set, reports when asked, and the ids decode as before.
    tok.set_search(o);
    SearchReport r3;
    auto ids = tok.encode(seq, &r3);
    EXPECT_EQ(r3.swaps, r2.swaps) << to_string(v);
    EXPECT_TRUE(torch::equal(ids, found)) << to_string(v);
    EXPECT_EQ(tok.decode(ids, "box", 30).frames.size(0), 30);
  }
}

// token_reach_frames bounds where a token moves the decode: outside the bound every frame decodes
// bit for bit as before, and the bound is tight to within one window.
TEST(CodeSearch, TokenReachBoundsTheFramesATokenMoves) {
  for (auto v : {Variant::decomposed, Variant::joint, Variant::separate}) {
    auto cfg = tiny_config(v);
    auto model = live_model(cfg, 5);
    model->eval();
    const int64_t W = 24, fpc = cfg.model.frames_per_code(), T = W * fpc;
    auto points = torch::rand({1, cfg.model.points, 3}) * 0.1;
    torch::manual_seed(3);
    auto codes = torch::randint(0, 32, {1, W, model->num_streams()}, torch::kLong);  // tiny: 32 codes a book
    auto base = model->decode(codes, points);
    for (int s = 0; s < model->num_streams(); ++s) {
      const int64_t reach = model->token_reach_frames(s);
      if (reach < 0) {
        EXPECT_TRUE(v == Variant::decomposed && s == 2);
        continue;
      }
      const int64_t t = W / 2, lo = t * fpc - reach, hi = (t + 1) * fpc + reach;
      ASSERT_GT(lo, 0);
      ASSERT_LT(hi, T);
      auto moved = codes.clone();
      moved[0][t][s] = (codes[0][t][s].item<int64_t>() + 17) % 32;
      auto changed = (model->decode(moved, points) - base).abs().amax({0, 2}) > 0;  // [T]
      EXPECT_FALSE(changed.narrow(0, 0, lo).any().item<bool>()) << to_string(v) << " stream " << s;
      EXPECT_FALSE(changed.narrow(0, hi, T - hi).any().item<bool>()) << to_string(v) << " stream " << s;
      auto idx = changed.nonzero().view({-1});
      ASSERT_GT(idx.numel(), 0);
      EXPECT_LT(idx.min().item<int64_t>(), lo + fpc) << to_string(v) << " stream " << s;
      EXPECT_GE(idx.max().item<int64_t>(), hi - fpc) << to_string(v) << " stream " << s;
    }
  }
}

// The search's cone decode of a hand token's candidates gives decode()'s numbers on the frames the
// token reaches: in the middle of a long sequence, at both ends, with and without code phases and
// object-frame hands.
TEST(CodeSearch, HandCandidatesOnTheConeDecodeAsTheWholeSequence) {
  for (int variant = 0; variant < 3; ++variant) {
    auto cfg = tiny_config();
    cfg.model.code_phases = variant == 1 ? 4 : 0;
    cfg.model.object_frame_hands = variant == 2;
    auto model = live_model(cfg, 6);
    model->eval();
    const int64_t W = 24, fpc = cfg.model.frames_per_code(), K = 5;
    auto points = torch::rand({1, cfg.model.points, 3}) * 0.1;
    torch::manual_seed(8 + variant);
    auto codes = torch::randint(0, 32, {1, W, 3}, torch::kLong);
    auto motion = model->decode(codes, points).narrow(2, 198, 10).contiguous();
    auto trace = model->hand_trace(codes, points, motion);
    for (int s = 0; s < 2; ++s)
      for (int64_t t : {int64_t{0}, W / 2, W - 1}) {
        auto cand = torch::randint(0, 32, {K}, torch::kLong);
        int64_t f0 = -1, f1 = -1;
        auto cone = model->decode_hand_candidates(trace, s, t, cand, &f0, &f1);
        const int64_t reach = model->token_reach_frames(s);
        EXPECT_EQ(f0, std::max<int64_t>(0, t * fpc - reach));
        EXPECT_EQ(f1, std::min<int64_t>(W * fpc, (t + 1) * fpc + reach));
        auto batch = codes.repeat({K, 1, 1});
        batch.select(1, t).select(1, s).copy_(cand);
        auto whole = model->decode(batch, points, {}, motion).narrow(1, f0, f1 - f0);
        ASSERT_EQ(cone.sizes(), whole.sizes());
        EXPECT_LT((cone - whole).abs().max().item<double>(), 1e-5) << "variant " << variant << " s " << s << " t " << t;
      }
    EXPECT_NE(message_of([&] {
                model->decode_hand_candidates(trace, 2, 0, torch::zeros({1}, torch::kLong), nullptr, nullptr);
              }).find("hand stream 0 or 1"),
              std::string::npos);
  }
  auto joint = live_model(tiny_config(Variant::joint), 6);
  EXPECT_NE(
      message_of([&] {
        joint->hand_trace(torch::zeros({1, 4, 1}, torch::kLong), torch::rand({1, 64, 3}), torch::zeros({1, 16, 10}));
      }).find("decomposed"),
      std::string::npos);
}

// Judging hand tokens on the frames they reach picks the same codes as measuring every frame.
TEST(CodeSearch, LocalMeasurementChoosesAsTheWholeSequenceDoes) {
  REQUIRE_WEBXR_ASSETS();
  SearchToy toy(Variant::decomposed, 80);
  auto& cfg = toy.cfg;
  auto& model = toy.model;
  auto& frames = toy.frames;
  auto& x = toy.x;
  auto& points = toy.points;
  objects::ObjectLibrary lib;
  HandSubset hands[2];
  for (int s = 0; s < 2; ++s)
    hands[s] = make_hand_subset(*hand::load_hand_model("webxr", static_cast<hand::Side>(s)), 32);
  ASSERT_LT(2 * model->token_reach_frames(0) + cfg.model.frames_per_code(), frames.size(0))
      << "the toy must be longer than a hand token's reach for this test";
  SearchOptions o;
  o.sweeps = 1;
  o.candidates = 4;
  o.penetration_weight = 10;
  SearchReport local, whole;
  auto a = search_codes(*model, x, points, frames, *lib.get("box"), hands, o, &local);
  o.local = false;
  auto b = search_codes(*model, x, points, frames, *lib.get("box"), hands, o, &whole);
  EXPECT_TRUE(torch::equal(a, b));
  EXPECT_GT(local.swaps, 0);
  EXPECT_EQ(local.swaps, whole.swaps);
  EXPECT_NEAR(local.error_after_mm, whole.error_after_mm, 1e-4);
  EXPECT_NEAR(local.volume_after_cm3, whole.volume_after_cm3, 1e-6);
}

TEST(CodeSearch, PenetrationWeightTradesKeypointsForVolume) {
  REQUIRE_WEBXR_ASSETS();
  SearchToy toy(Variant::decomposed);
  auto& cfg = toy.cfg;
  auto& model = toy.model;
  auto& tok = toy.tok;
  auto& seq = toy.seq;
  auto& frames = toy.frames;
  auto& x = toy.x;
  auto& points = toy.points;
  objects::ObjectLibrary lib;
  const auto& box = *lib.get("box");
  HandSubset hands[2];
  const int V = Tokenizer::kSearchVertices;
  for (int s = 0; s < 2; ++s)
    hands[s] = make_hand_subset(*hand::load_hand_model("webxr", static_cast<hand::Side>(s)), V);
  // The penetration part, measured independently over every hand-frame: the mean of the summed
  // depth of the V vertices inside the decoded object times the patch each stands for (cm³).
  const double hand_area_cm2 = hands[0].vertex_area_m2 * V * 1e4;
  EXPECT_GT(hand_area_cm2, 150);  // an adult hand's skin: ~400 cm² (both sides, fingers included)
  EXPECT_LT(hand_area_cm2, 800);
  auto volume = [&](const torch::Tensor& ids) {
    torch::NoGradGuard ng;
    auto dec = model->denormalize(model->decode(ids.unsqueeze(0), points)).squeeze(0);
    auto p = split_frames(dec);
    auto v = hand::pose_both_hands(hands, p.hand_rot, p.hand_trans).vertices;
    auto d = (-box.sdf(v, p.angle, p.rot, p.trans)).clamp_min(0).view({dec.size(0), 2, -1}).sum(2);
    return d.mean().item<double>() * hands[0].vertex_area_m2 * 1e6;
  };
  SearchOptions o;
  o.sweeps = 2;
  o.candidates = 8;
  SearchReport r0, r1;
  auto plain = search_codes(*model, x, points, frames, box, hands, o, &r0);
  EXPECT_EQ(r0.volume_before_cm3, 0);  // not measured without a weight
  o.penetration_weight = 1000;
  auto deep = search_codes(*model, x, points, frames, box, hands, o, &r1);
  const auto nearest = model->encode(x, points).squeeze(0);
  ASSERT_GT(volume(nearest), 0.05) << "the toy's nearest codes must put a hand inside the box for this test";
  EXPECT_NEAR(r1.volume_before_cm3, volume(nearest), 1e-4);
  EXPECT_NEAR(r1.volume_after_cm3, volume(deep), 1e-4);
  EXPECT_LT(r1.volume_after_cm3, r1.volume_before_cm3);
  EXPECT_LT(volume(deep), volume(plain));
  EXPECT_LT(r1.error_after_mm, r1.error_before_mm);
  // Querying every vertex of every hand-frame (no culling) measures the same volumes and so
  // chooses the same codes.
  o.cull_vertices = false;
  SearchReport r2;
  EXPECT_TRUE(torch::equal(search_codes(*model, x, points, frames, box, hands, o, &r2), deep));
  EXPECT_NEAR(r2.volume_before_cm3, r1.volume_before_cm3, 1e-6);
  EXPECT_NEAR(r2.volume_after_cm3, r1.volume_after_cm3, 1e-6);
  EXPECT_EQ(r2.swaps, r1.swaps);
  o.cull_vertices = true;
  // Through the tokenizer, which then poses hands with vertices.
  tok.set_search(o);
  EXPECT_TRUE(torch::equal(tok.encode(seq), deep));
  o.penetration_weight = -1;
  EXPECT_NE(message_of([&] { tok.set_search(o); }).find("penetration weight"), std::string::npos);
  EXPECT_NE(message_of([&] { search_codes(*model, x, points, frames, box, hands, o); }).find("penetration_weight"),
            std::string::npos);
}

TEST(CodeSearch, GivenObjectMotionDecodesAsTheObjectCodes) {
  auto cfg = tiny_config();
  auto model = live_model(cfg, 4);
  model->eval();
  auto ids = torch::randint(0, cfg.model.hand_codes, {2, 5, 3}, torch::kLong);
  auto points = torch::rand({2, 64, 3}) * 0.1;
  auto full = model->decode(ids, points);
  auto motion = full.narrow(2, 198, 10).contiguous();
  EXPECT_TRUE(torch::allclose(model->decode(ids, points, {}, motion), full, 1e-5, 1e-6));
  EXPECT_NE(message_of([&] { model->decode(ids, points, {}, motion.narrow(1, 0, 8)); }).find("T, 10]"),
            std::string::npos);
  // One object's points and one motion serve every row, as their copies would.
  auto one = points.narrow(0, 0, 1);
  auto rows = model->decode(ids, one.expand({2, -1, -1}));
  EXPECT_TRUE(torch::allclose(model->decode(ids, one), rows, 1e-5, 1e-6));
  auto m0 = rows.narrow(0, 0, 1).narrow(2, 198, 10).contiguous();
  auto same = ids.clone();
  same.select(2, 2).copy_(ids.select(2, 2)[0]);  // both rows with row 0's object codes
  EXPECT_TRUE(torch::allclose(model->decode(same, one, {}, m0), model->decode(same, one), 1e-5, 1e-6));
  EXPECT_NE(message_of([&] { model->decode(ids, torch::rand({3, 64, 3})); }).find("[1, P, 3]"), std::string::npos);
}

TEST(Tokenizer, ModelFolderSetsTheEncodeSearch) {
  REQUIRE_WEBXR_ASSETS();
  auto cfg = tiny_config();
  EXPECT_EQ(Tokenizer(cfg, HoiVqVae(cfg.model)).search().sweeps, 0);  // nearest codes unless the folder says so
  cfg.encode.search_sweeps = 2;
  cfg.encode.search_candidates = 5;
  auto back = config_from_json(to_json(cfg), "test");
  EXPECT_EQ(back.encode.search_sweeps, 2);
  EXPECT_EQ(back.encode.search_candidates, 5);
  Tokenizer tok(back, HoiVqVae(back.model));
  EXPECT_EQ(tok.search().sweeps, 2);
  EXPECT_EQ(tok.search().candidates, 5);
  SearchOptions bad;
  bad.candidates = 0;
  EXPECT_NE(message_of([&] { tok.set_search(bad); }).find("candidates > 0"), std::string::npos);
  cfg.encode.search_penetration = 2.5;
  EXPECT_EQ(Tokenizer(config_from_json(to_json(cfg), "test"), HoiVqVae(cfg.model)).search().penetration_weight, 2.5);
  auto j = to_json(cfg);
  j["encode"]["search_sweeps"] = -1;
  EXPECT_NE(message_of([&] { config_from_json(j, "cfg.json"); }).find("encode.search_sweeps"), std::string::npos);
  j["encode"] = {{"search_penetration", -1}};
  EXPECT_NE(message_of([&] { config_from_json(j, "cfg.json"); }).find("encode.search_penetration"), std::string::npos);
  j["encode"] = {{"sweeps", 3}};
  EXPECT_NE(message_of([&] { config_from_json(j, "cfg.json"); }).find("unknown key 'sweeps'"), std::string::npos);
}

// ---- several processes (c10d Gloo on loopback) ----------------------------------------------

namespace {
// Random masking draws differ between one process and two by design.
TokenizerConfig distributed_config(int batch) {
  auto cfg = short_run_config(6);
  cfg.loss.mask_prob = 0;
  cfg.train.batch = batch;
  cfg.train.save_every = 3;
  return cfg;
}
}  // namespace

TEST(TokenizerTrainingWorker, TwoRanks) {
  const auto scenario = test_support::dist_scenario();
  if (scenario != "tokenizer" && scenario != "tokenizer-resume")
    GTEST_SKIP() << "run by TokenizerTrainingDistributed.*";
  std::ostringstream quiet;
  TrainOptions o;
  o.data_dir = std::getenv("HOIGPT_TEST_DATA");
  o.out_dir = std::getenv("HOIGPT_TEST_OUT");
  o.workers = 1;
  o.log = &quiet;
  o.resume = scenario == "tokenizer-resume";
  o.comm = dist::connect(dist::read_environment());
  train_tokenizer(distributed_config(4), o);  // per rank: 2 x 4 = the one process's 8
}

TEST(TokenizerTrainingDistributed, TwoRanksOfFourMatchOneProcessOfEight) {
  REQUIRE_WEBXR_ASSETS();
  if (!dist::gloo_available()) GTEST_SKIP() << "this LibTorch has no c10d Gloo";
  auto root = temp_dir("dist");
  std::ostringstream quiet;
  auto o = toy_training(root, &quiet);
  o.out_dir = (root / "one").string();
  train_tokenizer(distributed_config(8), o);
  auto compare = [&](const std::string& other) {
    auto a = io::load_safetensors((root / "one" / "model.safetensors").string());
    auto b = io::load_safetensors((root / other / "model.safetensors").string());
    ASSERT_EQ(a.tensors.size(), b.tensors.size());
    double worst = 0, worst_codebook = 0;
    for (const auto& [name, t] : a.tensors) {
      if (!t.is_floating_point()) continue;
      const double d = (t - b.tensors.at(name)).abs().max().item<double>();
      worst = std::max(worst, d);
      if (name.find("codebook") != std::string::npos) worst_codebook = std::max(worst_codebook, d);
    }
    EXPECT_LT(worst, 1e-4) << other << ": largest weight difference between one process and two";
    EXPECT_LT(worst_codebook, 1e-4) << other << ": codebooks";
  };
  const std::map<std::string, std::string> env{{"HOIGPT_TEST_DATA", o.data_dir},
                                               {"HOIGPT_TEST_OUT", (root / "two").string()}};
  EXPECT_EQ(test_support::run_ranks(2, "TokenizerTrainingWorker.TwoRanks", "tokenizer", env), (std::vector<int>{0, 0}));
  compare("two");
  // A run one process saved at step 3 continues on two.
  o.out_dir = (root / "resumed").string();
  o.stop_after = 3;
  train_tokenizer(distributed_config(8), o);
  auto env2 = env;
  env2["HOIGPT_TEST_OUT"] = o.out_dir;
  EXPECT_EQ(test_support::run_ranks(2, "TokenizerTrainingWorker.TwoRanks", "tokenizer-resume", env2),
            (std::vector<int>{0, 0}));
  compare("resumed");
}
