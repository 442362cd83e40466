// HoiSequence -> render::MeshSequence: frame and vertex counts, part tracks, and posed parts that
// match Object::posed_meshes.
#include <gtest/gtest.h>
#include <tiny_gltf.h>
#include <torch/torch.h>

#include <algorithm>

#include "hoi/geometry/rotation.h"
#include "hoi/measure/contact.h"
#include "hoi/objects/library.h"
#include "hoi/render/glb_writer.h"
#include "hoi/render/png.h"
#include "hoi/viz/sequence_view.h"
#include "hoi/viz/train_plots.h"
#include "test_support.h"

using namespace hoi;
using hoi::test_support::message_of;
using hoi::test_support::webxr;

namespace {

// T frames of the box (articulated): the lid opening, the box turning about z and sliding along
// x, both hands in their rest pose beside it.
data::HoiSequence box_sequence(int64_t T) {
  auto eye = torch::eye(3).expand({T, 16, 3, 3}).clone();
  auto s = torch::linspace(0, 1, T);                                                     // [T]
  auto turn = torch::stack({torch::zeros({T}), torch::zeros({T}), 0.8f * s}, 1);         // [T,3] axis-angle
  auto obj_t = torch::stack({0.2f * s, torch::zeros({T}), torch::full({T}, 0.05f)}, 1);  // [T,3]
  auto lt = torch::tensor({-0.2f, 0.0f, 0.1f}).repeat({T, 1});
  auto rt = torch::tensor({0.3f, 0.0f, 0.1f}).repeat({T, 1});
  return data::HoiSequence::from_components(eye, lt, eye, rt, 1.2f * s, geometry::axis_angle_to_matrix(turn), obj_t,
                                            "box");
}

}  // namespace

TEST(SequenceView, TracksFramesAndParts) {
  REQUIRE_WEBXR_ASSETS();
  objects::ObjectLibrary lib;
  auto box = lib.get("box");
  const auto& left = webxr(hand::Side::kLeft);
  const auto& right = webxr(hand::Side::kRight);
  auto seq = box_sequence(5);
  auto m = viz::sequence_meshes(seq, left, right, *box);
  EXPECT_EQ(render::validate(m, "test"), 5);
  EXPECT_FLOAT_EQ(m.fps, 20.0f);
  ASSERT_EQ(m.hands.size(), 2u);
  EXPECT_EQ(m.hands[0].name, "left_hand");
  EXPECT_EQ(m.hands[1].name, "right_hand");
  EXPECT_TRUE(m.hands[0].color == render::colors::left_hand);
  for (int s = 0; s < 2; ++s) {
    const auto& model = s == 0 ? left : right;
    EXPECT_EQ(m.hands[s].frames.size(), 5u);
    EXPECT_EQ(int64_t(m.hands[s].frames[3].size()), model.num_vertices());
    EXPECT_EQ(int64_t(m.hands[s].faces.size()), model.num_faces());
  }
  ASSERT_EQ(m.parts.size(), 2u);
  EXPECT_EQ(m.parts[0].name, "bottom");
  EXPECT_EQ(m.parts[1].name, "top");
  EXPECT_TRUE(m.parts[1].color == render::colors::object_top);
  EXPECT_EQ(m.parts[0].poses.size(), 5u);
  EXPECT_EQ(m.parts[1].mesh.vertices.size(), box->parts()[1].mesh.vertices.size());

  // Hand vertices are pose_sequence's world vertices.
  auto posed = measure::pose_sequence(seq, left, right);
  auto v = posed.vertices[1][2][7];
  EXPECT_NEAR(m.hands[1].frames[2][7].x, v[0].item<float>(), 1e-6);
  EXPECT_NEAR(m.hands[1].frames[2][7].z, v[2].item<float>(), 1e-6);

  // The .glb reads back with a node per hand and part under a root, their meshes and one animation.
  const auto glb = render::encode_glb(m);
  tinygltf::TinyGLTF loader;
  tinygltf::Model g;
  std::string err, warn;
  ASSERT_TRUE(loader.LoadBinaryFromMemory(&g, &err, &warn, glb.data(), static_cast<unsigned int>(glb.size()))) << err;
  EXPECT_EQ(g.nodes.size(), 5u);
  EXPECT_EQ(g.meshes.size(), 4u);
  ASSERT_EQ(g.animations.size(), 1u);
  EXPECT_FALSE(g.animations[0].channels.empty());
  std::vector<std::string> names;
  for (const auto& n : g.nodes) names.push_back(n.name);
  for (const char* want : {"left_hand", "right_hand", "bottom", "top"})
    EXPECT_NE(std::find(names.begin(), names.end(), want), names.end()) << want;
}

TEST(SequenceView, PosedPartsMatchPosedMeshes) {
  REQUIRE_WEBXR_ASSETS();
  objects::ObjectLibrary lib;
  auto box = lib.get("box");
  auto seq = box_sequence(4);
  auto m = viz::sequence_meshes(seq, webxr(hand::Side::kLeft), webxr(hand::Side::kRight), *box);
  const int t = 3;
  auto R = seq.object_rotation()[t];
  auto pos = seq.object_translation()[t] + seq.origin;
  geometry::Mat3f Rm;
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j) Rm.m[i][j] = R[i][j].item<float>();
  auto want = box->posed_meshes(seq.object_articulation()[t].item<float>(), Rm,
                                {pos[0].item<float>(), pos[1].item<float>(), pos[2].item<float>()});
  auto scene = render::frame_scene(m, t);
  ASSERT_EQ(scene.meshes.size(), 4u);  // two hands, then bottom and top
  for (int k = 0; k < 2; ++k) {
    const auto& got = scene.meshes[2 + k].mesh;
    ASSERT_EQ(got.vertices.size(), want[k].vertices.size());
    float err = 0;
    for (size_t i = 0; i < got.vertices.size(); ++i) {
      auto d = got.vertices[i] - want[k].vertices[i];
      err = std::max({err, std::abs(d.x), std::abs(d.y), std::abs(d.z)});
    }
    EXPECT_LT(err, 1e-5f) << "part " << k;
  }
}

TEST(SequenceView, WrongObjectNamed) {
  REQUIRE_WEBXR_ASSETS();
  objects::ObjectLibrary lib;
  auto msg = message_of([&] {
    viz::sequence_meshes(box_sequence(2), webxr(hand::Side::kLeft), webxr(hand::Side::kRight), *lib.get("cube"));
  });
  EXPECT_NE(msg.find("of object 'box' but object 'cube'"), std::string::npos) << msg;
}

// ---- loss plots of the trainers' logs ------------------------------------------------------

TEST(TrainPlots, TheHooksDrawLossPngFromTheLogAndNothingBeforeTheFirstLoss) {
  auto dir = hoi::test_support::scratch_dir("viz", "plots");
  const auto png = dir / "loss.png";
  std::vector<nlohmann::json> lines{{{"step", 5}, {"val_recon", 0.3}}};
  viz::tokenizer_loss_plot()(dir.string(), lines);
  EXPECT_FALSE(std::filesystem::exists(png));  // validation alone: no training loss yet
  for (int s = 10; s <= 50; s += 10)
    lines.push_back({{"step", s}, {"loss", 1.0 / s}, {"recon", 0.5 / s}, {"val_loss_t2hoi", 2.0}, {"val_top3", 0.5}});
  lines.push_back({{"step", 50}, {"val_recon", 0.02}, {"val_loss_hoi2t", 1.0}});
  for (const auto& hook : {viz::tokenizer_loss_plot(), viz::evaluator_loss_plot(), viz::lm_loss_plot()}) {
    std::filesystem::remove(png);
    hook(dir.string(), lines);
    ASSERT_TRUE(std::filesystem::exists(png));
    if (!render::have_libpng()) continue;
    auto image = render::read_png(png.string());
    EXPECT_EQ(image.width, 640);
    EXPECT_EQ(image.height, 400);
  }
}

TEST(TrainPlots, ACurveWithoutPointsIsLeftOutAndUnwritableFilesAreErrors) {
  auto dir = hoi::test_support::scratch_dir("viz", "plot_errors");
  std::vector<nlohmann::json> lines{{{"step", 1}, {"loss", 2.0}}, {{"step", 2}, {"loss", 1.0}}};
  render::PlotOptions o;
  viz::write_log_plot((dir / "a.png").string(), lines, {{"loss", "train"}, {"val_loss", "val"}}, o);
  EXPECT_TRUE(std::filesystem::exists(dir / "a.png"));
  std::filesystem::create_directories(dir / "taken.png");  // a folder where the file should go
  EXPECT_NE(message_of([&] {
              viz::write_log_plot((dir / "taken.png").string(), lines, {{"loss", "train"}}, o);
            }).find("taken.png"),
            std::string::npos);
}
