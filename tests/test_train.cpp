// The training-run layer: starting, refusing and resuming run folders, checkpoints that carry
// the weights and the step, the log up to the resumed step, and the checkpoint hook.
#include <gtest/gtest.h>
#include <torch/torch.h>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <sstream>

#include "hoi/core/adamw.h"
#include "hoi/core/dropout.h"
#include "hoi/core/error.h"
#include "hoi/io/module_tensors.h"
#include "hoi/io/safetensors.h"
#include "hoi/train/run.h"
#include "test_support.h"

namespace fs = std::filesystem;
using namespace hoi;
using namespace hoi::test_support;

namespace {

// A two-parameter module that AdamW can step.
struct TinyImpl : torch::nn::Module {
  TinyImpl() {
    w = register_parameter("w", torch::ones({2, 3}));
    b = register_parameter("b", torch::zeros({3}));
  }
  torch::Tensor w, b;
};
TORCH_MODULE(Tiny);

void one_step(Tiny& m, AdamW& adam) {
  m->zero_grad();
  (m->w.sum() * 2 + m->b.pow(2).sum() + m->b.sum()).backward();
  adam.step(0.1, 0.01);
}

}  // namespace

TEST(TrainRun, NewRunsRefuseAnOccupiedFolderAndResumesAnEmptyOne) {
  auto dir = scratch_dir("train", "refuse");
  EXPECT_NE(message_of([&] { train::Run("x train", dir.string(), true); }).find("holds no train_state.safetensors"),
            std::string::npos);
  train::Run run("x train", dir.string(), false);
  Tiny m;
  AdamW adam(*m);
  one_step(m, adam);
  std::ostringstream log;
  run.checkpoint(1, adam, io::module_tensors(*m), {}, log);
  const auto msg = message_of([&] { train::Run("x train", dir.string(), false, "choose another --out"); });
  EXPECT_NE(msg.find("x train: '" + dir.string() + "' already holds a training run"), std::string::npos) << msg;
  EXPECT_NE(msg.find("pass --resume"), std::string::npos) << msg;
  EXPECT_NE(msg.find("choose another --out"), std::string::npos) << msg;
  EXPECT_NE(message_of([&] { train::Run("x train", "", false); }).find("--out"), std::string::npos);
}

TEST(TrainRun, ACheckpointResumesTheMomentsWeightsAndLogOfItsStep) {
  auto dir = scratch_dir("train", "resume");
  Tiny straight;
  AdamW straight_adam(*straight);
  Tiny m;
  AdamW adam(*m);
  std::ostringstream log;
  {
    train::Run run("x train", dir.string(), false);
    for (int64_t step = 1; step <= 3; ++step) {
      one_step(m, adam);
      run.add({{"step", step}, {"loss", 1.0 / static_cast<double>(step)}});
    }
    run.checkpoint(3, adam, io::module_tensors(*m), {{"note", "kept"}}, log);
    // Lines of steps after the checkpoint are in log.jsonl only if a later checkpoint wrote them;
    // append one by hand, as a run stopped between its log and its checkpoint would leave it.
    std::ofstream(run.log_path(), std::ios::app) << nlohmann::json{{"step", 4}, {"loss", 0.2}}.dump() << "\n";
  }
  for (int i = 0; i < 3; ++i) one_step(straight, straight_adam);

  train::Run again("x train", dir.string(), true);
  Tiny r;
  AdamW radam(*r);
  auto saved = again.resume(radam);
  EXPECT_EQ(saved.step, 3);
  EXPECT_EQ(radam.steps(), 3);
  EXPECT_EQ(saved.metadata.at("step"), "3");
  EXPECT_EQ(saved.metadata.at("note"), "kept");
  io::load_module_tensors(*r, saved.weights, again.state_path());
  EXPECT_TRUE(torch::equal(r->w, m->w));
  EXPECT_TRUE(torch::equal(r->b, m->b));
  ASSERT_EQ(again.lines().size(), 3u);  // step 4's line belongs to a step the resume redoes
  EXPECT_EQ(again.lines().back()["step"], 3);
  // The resumed optimizer steps as the uninterrupted one does.
  one_step(r, radam);
  one_step(straight, straight_adam);
  EXPECT_TRUE(torch::allclose(r->w, straight->w, 0, 0));
  EXPECT_TRUE(torch::allclose(r->b, straight->b, 0, 0));
}

TEST(TrainRun, AStepMismatchInTheCheckpointIsReported) {
  auto dir = scratch_dir("train", "mismatch");
  Tiny m;
  AdamW adam(*m);
  one_step(m, adam);
  auto state = adam.state();
  io::save_safetensors((dir / "train_state.safetensors").string(), state, {{"step", "7"}});
  train::Run run("x train", dir.string(), true);
  AdamW other(*m);
  const auto msg = message_of([&] { run.resume(other); });
  EXPECT_NE(msg.find("step 7"), std::string::npos) << msg;
  EXPECT_NE(msg.find("cannot be resumed exactly"), std::string::npos) << msg;
}

TEST(TrainRun, TheHookRunsAfterEachCheckpointAndItsErrorsDoNotStopTraining) {
  auto dir = scratch_dir("train", "hook");
  train::Run run("x train", dir.string(), false);
  Tiny m;
  AdamW adam(*m);
  std::vector<size_t> seen;
  run.hook = [&](const std::string& out, const std::vector<nlohmann::json>& lines) {
    EXPECT_EQ(out, dir.string());
    EXPECT_TRUE(fs::exists(fs::path(out) / "log.jsonl"));  // written before the hook runs
    seen.push_back(lines.size());
    if (lines.size() == 2) throw Error("no room for loss.png");
  };
  std::ostringstream log;
  run.checkpoint(0, adam, io::module_tensors(*m), {}, log);  // a starting state: no log lines, no hook
  run.add({{"step", 1}});
  run.checkpoint(1, adam, io::module_tensors(*m), {}, log);
  run.add({{"step", 2}});
  EXPECT_NO_THROW(run.checkpoint(2, adam, io::module_tensors(*m), {}, log));
  EXPECT_EQ(seen, (std::vector<size_t>{1, 2}));
  EXPECT_NE(log.str().find("x train: the checkpoint hook failed at step 2 (no room for loss.png)"), std::string::npos)
      << log.str();
}

TEST(TrainRun, ReadLogKeepsTheLinesUpToAStepAndSkipsBrokenOnes) {
  auto dir = scratch_dir("train", "log");
  const auto path = (dir / "log.jsonl").string();
  EXPECT_TRUE(train::read_log(path, 10).empty());
  std::ofstream(path) << "{\"step\": 1}\n\nnot json\n{\"step\": 5, \"loss\": 2}\n{\"step\": 6}\n[1, 2]\n";
  auto lines = train::read_log(path, 5);
  ASSERT_EQ(lines.size(), 2u);
  EXPECT_EQ(lines[1]["loss"], 2);
}

TEST(TrainRun, DueOnEveryNthAndTheLastStep) {
  EXPECT_TRUE(train::due(10, 5, 12));
  EXPECT_FALSE(train::due(11, 5, 12));
  EXPECT_TRUE(train::due(12, 5, 12));
  EXPECT_FALSE(train::due(3, 0, 12));
  EXPECT_NE(train::step_seed(0, 5, 17), train::step_seed(0, 5, 29));
  EXPECT_NE(train::step_seed(0, 5, 17), train::step_seed(0, 6, 17));
  EXPECT_EQ(train::step_seed(2, 3, 17), 2 * 1000003ull + 3 * 7919ull + 17);  // the trainers' seeds as before
}

TEST(TrainRun, LossTermChecksNameTheTermAndTheStep) {
  EXPECT_NO_THROW(train::check_loss_terms("t", 3, {{"recon", 0.5}, {"loss", 1.0}}));
  const auto nan = message_of([] {
    train::check_loss_terms("tokenizer train", 7, {{"recon", 0.5}, {"contact", std::nan("")}, {"loss", 1.0}});
  });
  EXPECT_NE(nan.find("tokenizer train: the loss term 'contact' became NaN at step 7"), std::string::npos) << nan;
  EXPECT_NE(nan.find("--resume"), std::string::npos) << nan;
  const auto inf = message_of([] { train::check_loss_terms("t", 2, {{"loss", -INFINITY}}); });
  EXPECT_NE(inf.find("'loss' became -inf at step 2"), std::string::npos) << inf;
}

// ---- dropout --------------------------------------------------------------------------------

TEST(Dropout, ZeroesTheRateAndScalesTheRest) {
  torch::manual_seed(3);
  const auto x = torch::ones({100003});  // not a multiple of the four lanes of a hash
  const auto y = hoi::dropout(x, 0.1, true);
  const auto zero = (y == 0);
  EXPECT_TRUE(torch::logical_or(zero, torch::isclose(y, torch::full_like(y, 1 / 0.9))).all().item<bool>());
  const double dropped = zero.to(torch::kDouble).mean().item<double>();
  EXPECT_NEAR(dropped, 0.1, 0.005);  // 5 standard deviations of the share
  EXPECT_NEAR(y.mean().item<double>(), 1.0, 0.01);
  // Neighbours (the lanes of one hash, and across hashes) are independent: both dropped at p².
  const auto both = torch::logical_and(zero.narrow(0, 0, 100002), zero.narrow(0, 1, 100002));
  EXPECT_NEAR(both.to(torch::kDouble).mean().item<double>(), 0.01, 0.003);
  // The element past the last whole hash is drawn too: over 200 draws at p = 0.5 it is 0 or 2,
  // each about half the time.
  int tail_dropped = 0;
  for (int r = 0; r < 200; ++r) {
    const double last = hoi::dropout(torch::ones({5}), 0.5, true)[4].item<double>();
    ASSERT_TRUE(last == 0 || last == 2) << last;
    tail_dropped += last == 0;
  }
  EXPECT_GT(tail_dropped, 60);
  EXPECT_LT(tail_dropped, 140);
}

TEST(Dropout, OffInEvaluationAndAtTheEnds) {
  const auto x = torch::randn({4, 5});
  EXPECT_TRUE(hoi::dropout(x, 0.3, false).is_same(x));
  EXPECT_TRUE(hoi::dropout(x, 0.0, true).is_same(x));
  EXPECT_EQ(hoi::dropout(x, 1.0, true).abs().sum().item<double>(), 0);
  EXPECT_NE(message_of([&] { hoi::dropout(x, 1.5, true); }).find("rate must lie in [0, 1]"), std::string::npos);
}

TEST(Dropout, ReproducibleFromTorchsSeedAndFreshOnEachCall) {
  const auto x = torch::ones({64, 33}).t();  // not contiguous
  torch::manual_seed(5);
  const auto a = hoi::dropout(x, 0.25, true);
  const auto a2 = hoi::dropout(x, 0.25, true);
  torch::manual_seed(5);
  const auto b = hoi::dropout(x, 0.25, true);
  EXPECT_TRUE(torch::equal(a, b));
  EXPECT_FALSE(torch::equal(a, a2));
  EXPECT_EQ(a.sizes(), x.sizes());
}

TEST(Dropout, TheGradientIsTheMask) {
  torch::manual_seed(7);
  const auto x = (torch::rand({300}) + 0.5).requires_grad_(true);
  const auto y = hoi::dropout(x, 0.2, true);
  y.sum().backward();
  EXPECT_TRUE(torch::allclose(x.grad(), y.detach() / x.detach()));
}
