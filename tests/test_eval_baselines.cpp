// The text->HOI and captioning baselines that need more than a copy: the mean motion of an
// object's training sequences, and the caption of the training sequence nearest in the
// evaluator's motion space.
#include <gtest/gtest.h>
#include <torch/torch.h>

#include <filesystem>
#include <fstream>

#include "hoi/eval/evaluator.h"
#include "hoi/eval/protocol.h"
#include "hoi/io/safetensors.h"
#include "test_support.h"

namespace fs = std::filesystem;
using namespace hoi;
using test_support::message_of;

namespace {

torch::Tensor rot_z(const torch::Tensor& a) {  // [T] -> [T,3,3]
  auto c = a.cos(), s = a.sin(), z = torch::zeros_like(a), o = torch::ones_like(a);
  return torch::stack({torch::stack({c, -s, z}, 1), torch::stack({s, c, z}, 1), torch::stack({z, z, o}, 1)}, 1);
}

// Hands resting at x = ±hx, the object still, its lid at `lid`; the left wrist turned by `turn`.
data::HoiSequence still(int64_t T, float hx, float lid, float turn, const std::string& object) {
  auto hand = [&](float a) {
    auto r = torch::eye(3).expand({T, 16, 3, 3}).clone();
    r.select(1, 0).copy_(rot_z(torch::full({T}, a)));
    return r;
  };
  auto at = [&](float x) { return torch::tensor({x, 0.0f, 0.1f}).expand({T, 3}).clone(); };
  return data::HoiSequence::from_components(hand(turn), at(-hx), hand(0), at(hx), torch::full({T}, lid),
                                            torch::eye(3).expand({T, 3, 3}), torch::zeros({T, 3}), object, 20.0);
}

data::Dataset write(const fs::path& dir,
                    const std::vector<std::tuple<std::string, std::string, data::HoiSequence>>& seqs) {
  data::DatasetWriter w(dir.string());
  for (const auto& [id, caption, s] : seqs) {
    data::SequenceInfo info;
    info.id = id;
    info.split = id.rfind("test", 0) == 0 ? "test" : "train";
    info.captions = {caption};
    w.add(info, s);
  }
  w.finish();
  return data::Dataset::open(dir.string(), {"box", "mug"});
}

}  // namespace

TEST(Baselines, MeanMotionAveragesTheObjectsTrainingSequencesAtTheTestLength) {
  const auto dir = test_support::scratch_dir("baselines", "mean");
  auto ds = write(dir / "data", {{"train_000000", "a", still(20, 0.1f, 0.2f, 0.0f, "box")},
                                 {"train_000001", "b", still(40, 0.3f, 0.6f, 1.0f, "box")},
                                 {"train_000002", "c", still(30, 0.9f, 1.5f, 0.0f, "mug")},
                                 {"test_000000", "d", still(30, 0.5f, 0.0f, 0.0f, "box")}});
  eval::write_motion_baseline(ds, "mean", 0, (dir / "gen").string());
  auto gen = data::Dataset::open((dir / "gen").string(), {"box", "mug"});
  auto m = gen.load("test_000000");
  ASSERT_EQ(m.n_frames(), 30);
  EXPECT_EQ(m.object, "box");
  // The box's two sequences only: x = ±0.2, lid 0.4.
  EXPECT_NEAR(m.hand_translation(hand::Side::kRight).select(1, 0).mean().item<float>(), 0.2f, 1e-5);
  EXPECT_NEAR(m.hand_translation(hand::Side::kLeft).select(1, 0).mean().item<float>(), -0.2f, 1e-5);
  EXPECT_NEAR(m.object_articulation().mean().item<float>(), 0.4f, 1e-5);
  // The mean of two wrist turns (0 and 1 rad about z) is again a rotation, half way between.
  auto R = m.hand_rotations(hand::Side::kLeft).select(1, 0)[0];
  EXPECT_LT((torch::matmul(R, R.t()) - torch::eye(3)).abs().max().item<float>(), 1e-5);
  EXPECT_NEAR(std::atan2(R[1][0].item<float>(), R[0][0].item<float>()), 0.5f, 1e-4);
  auto lonely = write(dir / "lonely", {{"train_000000", "a", still(20, 0.1f, 0.2f, 0.0f, "box")},
                                       {"test_000000", "d", still(30, 0.5f, 0.0f, 0.0f, "mug")}});
  EXPECT_NE(message_of([&] {
              eval::write_motion_baseline(lonely, "mean", 0, (dir / "gen2").string());
            }).find("no training sequence of 'mug'"),
            std::string::npos);
  fs::remove_all(dir);
}

TEST(Baselines, NearestCaptionIsTheCaptionOfTheClosestTrainingMotion) {
  const auto dir = test_support::scratch_dir("baselines", "nearest");
  auto ds = write(dir / "data", {{"train_000000", "The right hand lifts the box.", still(24, 0.1f, 0.0f, 0.0f, "box")},
                                 {"train_000001", "Both hands open the box.", still(24, 0.4f, 1.2f, 0.7f, "box")},
                                 {"test_000000", "unused", still(24, 0.4f, 1.2f, 0.7f, "box")}});
  eval::EvaluatorConfig cfg;
  cfg.word_dim = 16, cfg.text_hidden = 24, cfg.motion_channels = 32, cfg.motion_hidden = 32, cfg.embed_dim = 32;
  auto vocab = eval::Vocabulary::from_captions({"The right hand lifts the box.", "Both hands open the box."});
  cfg.vocab = vocab.size();
  torch::manual_seed(1);
  eval::EvaluatorNet net(cfg);
  eval::Evaluator ev(cfg, vocab, net);
  const auto out = (dir / "caps.jsonl").string();
  eval::write_text_baseline(ds, "nearest", out, "test", 0, &ev);
  auto text = eval::load_generated_text(out);
  ASSERT_EQ(text.size(), 1u);
  EXPECT_EQ(text[0].text, "Both hands open the box.");  // the test motion is a copy of train_000001's
  EXPECT_NE(message_of([&] { eval::write_text_baseline(ds, "nearest", out); }).find("needs an evaluator"),
            std::string::npos);
  fs::remove_all(dir);
}
