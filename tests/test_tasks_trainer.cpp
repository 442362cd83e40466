// The LM trainer on a hand-made corpus of random codes: model folders from a preset, a Hugging
// Face folder and a stage-1 folder; the loss falls in both stages; --resume continues exactly and
// refuses a changed batch; option checks; R-Precision through an (untrained) evaluator; two
// processes of batch 4 train what one of batch 8 does, and resume its checkpoint.
#include <gtest/gtest.h>
#include <torch/torch.h>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <numeric>
#include <random>
#include <sstream>

#include "dist_support.h"
#include "hoi/core/files.h"
#include "hoi/dist/communicator.h"
#include "hoi/dist/environment.h"
#include "hoi/eval/evaluator.h"
#include "hoi/io/safetensors.h"
#include "hoi/lm/hf_checkpoint.h"
#include "hoi/lm/text_tokenizer.h"
#include "hoi/tasks/model_folder.h"
#include "hoi/tasks/trainer.h"
#include "hoi/tokenizer/tokenizer.h"
#include "hoi/viz/train_plots.h"
#include "test_support.h"

namespace fs = std::filesystem;
using namespace hoi;
using namespace hoi::tasks;
using test_support::message_of;

namespace {

constexpr int64_t kHandCodes = 16, kObjectCodes = 8;

fs::path temp_dir(const std::string& name) { return test_support::scratch_dir("tasks_trainer", name); }

const char* const kCaptions[] = {"The right hand picks up the box.", "Both hands turn the box over.",
                                 "The left hand pushes the box away.", "The right hand taps the box twice.",
                                 "The left hand lifts the box and puts it down."};

// `n` sequences of random codes, 6–10 windows, with the pieces sliced as corpus.h defines them.
TaskCorpus fake_corpus(int n, uint64_t seed, const std::string& split) {
  std::mt19937_64 rng(seed);
  TaskCorpus c;
  c.tokenizer = "tokenizer";
  c.hand_codes = kHandCodes;
  c.object_codes = kObjectCodes;
  for (int i = 0; i < n; ++i) {
    const int64_t W = 6 + static_cast<int64_t>(rng() % 5);
    auto codes = torch::zeros({W, 3}, torch::kLong);
    auto a = codes.accessor<int64_t, 2>();
    for (int64_t w = 0; w < W; ++w) {
      a[w][0] = static_cast<int64_t>(rng() % kHandCodes);
      a[w][1] = static_cast<int64_t>(rng() % kHandCodes);
      a[w][2] = static_cast<int64_t>(rng() % kObjectCodes);
    }
    TaskSequence s;
    s.info.id = split + "_" + std::to_string(i);
    s.info.split = split;
    s.info.object = "box";
    s.info.n_frames = 4 * W - static_cast<int64_t>(rng() % 3);
    s.info.captions = {kCaptions[i % 5], kCaptions[(i + 2) % 5]};
    s.codes = codes;
    s.prefix = codes.narrow(0, 0, prediction_windows(W)).clone();
    const auto [first, second] = interpolation_windows(W);
    s.head = codes.narrow(0, 0, first).clone();
    s.tail = codes.narrow(0, second, W - second).clone();
    c.sequences.push_back(s);
  }
  return c;
}

// A tiny HOI tokenizer folder (untrained weights) with the fake corpus's code counts.
fs::path tokenizer_folder() {
  static const fs::path dir = [] {
    auto d = temp_dir("tokenizer");
    auto cfg = tokenizer::preset("tiny");
    cfg.model.hand_codes = kHandCodes;
    cfg.model.object_codes = kObjectCodes;
    torch::manual_seed(3);
    tokenizer::save_model_folder(d.string(), cfg, tokenizer::HoiVqVae(cfg.model));
    return d;
  }();
  return dir;
}

const TaskCorpus& train_corpus() {
  static const TaskCorpus c = fake_corpus(4, 1, "train");
  return c;
}
const TaskCorpus& val_corpus() {
  static const TaskCorpus c = fake_corpus(4, 2, "val");
  return c;
}

// A model folder prepared once from the tiny preset; each test trains a copy.
fs::path prepared_copy(const std::string& name) {
  static const fs::path source = [] {
    auto d = temp_dir("prepared") / "model";
    prepare_model_folder(d.string(), tokenizer_folder().string(), "tiny", train_corpus(), 150, 5);
    return d;
  }();
  auto d = temp_dir(name) / "model";
  fs::copy(source, d, fs::copy_options::recursive);
  return d;
}

// Quiet, short options for the tiny model.
LmTrainOptions short_options(const std::string& stage, int64_t steps, std::ostream& log) {
  LmTrainOptions o;
  o.stage = stage;
  o.steps = steps;
  o.batch = 8;
  o.lr = 3e-3;
  o.warmup = 5;
  o.log_every = 10;
  o.val_every = steps;
  o.save_every = steps;
  o.val_examples = 4;
  o.val_rprecision = 0;
  o.log = &log;
  return o;
}

// Whether two model folders' LM weights are bit for bit the same (each tensor reported).
void expect_same_weights(const fs::path& a_dir, const fs::path& b_dir) {
  auto a = io::load_safetensors((a_dir / "lm" / "model.safetensors").string());
  auto b = io::load_safetensors((b_dir / "lm" / "model.safetensors").string());
  ASSERT_EQ(a.tensors.size(), b.tensors.size());
  for (const auto& [name, t] : a.tensors) EXPECT_TRUE(torch::equal(t, b.at(name))) << name;
}

std::vector<nlohmann::json> log_lines(const fs::path& dir) {
  std::vector<nlohmann::json> lines;
  std::ifstream in(dir / "log.jsonl");
  for (std::string l; std::getline(in, l);) lines.push_back(nlohmann::json::parse(l));
  return lines;
}

nlohmann::json read_config(const fs::path& dir) {
  return nlohmann::json::parse(hoi::read_file((dir / "config.json").string()));
}

}  // namespace

// ---- model folders --------------------------------------------------------------------------

TEST(PrepareModelFolder, FromPresetTrainsTheTextTokenizerAndAddsTheHoiTokens) {
  auto dir = prepared_copy("preset");
  for (const char* f : {"config.json", "templates.json", "tokenizer/config.json", "tokenizer/model.safetensors",
                        "lm/config.json", "lm/model.safetensors", "lm/spiece.model"})
    EXPECT_TRUE(fs::exists(dir / f)) << f;
  EXPECT_FALSE(fs::exists(dir / "spm_input.txt"));
  EXPECT_EQ(read_config(dir)["format"], "hoigpt-model-1");
  EXPECT_EQ(read_config(dir)["lm_start"], "tiny");
  auto text = lm::TextTokenizer::load((dir / "lm").string());
  EXPECT_EQ(text.sp_size(), 150);
  EXPECT_EQ(lm::load_t5_config((dir / "lm").string()).vocab_size, text.size());
  for (const auto& t : hoi_token_names(kHandCodes, kObjectCodes)) EXPECT_TRUE(text.token_id(t).has_value()) << t;
  // The templates' words were learned too: their letters ('G', '-') are not unknown.
  for (auto id : text.encode("Generate a hand-object interaction", false)) EXPECT_NE(id, text.unk_id());
  // So were the lengths the length templates fill in: every digit is a piece.
  for (auto id : text.encode("in 0.1 2.3 4.5 6.7 8.9 seconds, 1234567890 frames", false)) EXPECT_NE(id, text.unk_id());

  auto msg = message_of(
      [&] { prepare_model_folder(dir.string(), tokenizer_folder().string(), "tiny", train_corpus(), 150, 5); });
  EXPECT_NE(msg.find("already exists"), std::string::npos) << msg;
}

// --code-embeddings codebook: the code rows follow the tokenizer's codebook geometry (rows of codes
// whose code vectors are close are close), the text rows are those of the random start, and the
// flag is refused for a start that is not a preset.
TEST(PrepareModelFolder, CodeRowsFromTheCodebooks) {
  const auto root = temp_dir("codebook_rows");
  fs::remove_all(root);
  // A tokenizer whose codebooks hold distinct vectors (a trained one's do; the untrained folder's are zero).
  const auto tok = root / "tokenizer";
  {
    auto cfg = tokenizer::preset("tiny");
    cfg.model.hand_codes = kHandCodes;
    cfg.model.object_codes = kObjectCodes;
    torch::manual_seed(4);
    tokenizer::HoiVqVae model(cfg.model);
    torch::NoGradGuard no_grad;
    for (auto& b : model->named_buffers())
      if (b.key().find("codebook.codebook") != std::string::npos) b.value().normal_();
    tokenizer::save_model_folder(tok.string(), cfg, model);
  }
  const auto untrained = message_of([&] {
    prepare_model_folder((root / "untrained").string(), tokenizer_folder().string(), "tiny", train_corpus(), 150, 5,
                         true);
  });
  EXPECT_NE(untrained.find("untrained tokenizer"), std::string::npos) << untrained;
  prepare_model_folder((root / "random").string(), tok.string(), "tiny", train_corpus(), 150, 5);
  prepare_model_folder((root / "codebook").string(), tok.string(), "tiny", train_corpus(), 150, 5, true);
  EXPECT_EQ(read_config(root / "codebook")["code_embeddings"], "codebook");
  auto random = lm::load_t5((root / "random" / "lm").string());
  auto mapped = lm::load_t5((root / "codebook" / "lm").string());
  const auto vocab = *lm::TextTokenizer::load((root / "codebook" / "lm").string()).hoi_vocab();
  const auto r = random->shared->weight.detach(), m = mapped->shared->weight.detach();
  EXPECT_TRUE(torch::equal(r.narrow(0, 0, vocab.hand_first), m.narrow(0, 0, vocab.hand_first)));
  const auto file = io::load_safetensors((tok / "model.safetensors").string());
  for (const auto& [name, first, count] :
       {std::tuple{"hand_codebook.codebook", vocab.hand_first, vocab.hand_count},
        std::tuple{"object_codebook.codebook", vocab.object_first, vocab.object_count}}) {
    const auto book = file.at(name).to(torch::kFloat);
    const auto rows = m.narrow(0, first, count);
    // Pairwise distances of the rows against those of the code vectors: correlated for the codebook start,
    // not for the random one.
    auto corr = [&](const torch::Tensor& e) {
      const auto pairs = torch::ones({book.size(0), book.size(0)}).triu(1).to(torch::kBool);  // each pair once
      const auto a = torch::cdist(book, book).masked_select(pairs), b = torch::cdist(e, e).masked_select(pairs);
      const auto ac = a - a.mean(), bc = b - b.mean();
      return ((ac * bc).sum() / (ac.norm() * bc.norm())).item<double>();
    };
    EXPECT_GT(corr(rows), 0.6) << name;
    EXPECT_LT(std::abs(corr(r.narrow(0, first, count))), 0.4) << name;
    // The rows keep the scale of the random start.
    EXPECT_NEAR(rows.norm(2, 1).mean().item<double>(), r.narrow(0, first, count).norm(2, 1).mean().item<double>(),
                0.2 * r.narrow(0, first, count).norm(2, 1).mean().item<double>())
        << name;
  }
  const auto msg = message_of([&] {
    prepare_model_folder((root / "bad").string(), tok.string(), (root / "random").string(), train_corpus(), 150, 5,
                         true);
  });
  EXPECT_NE(msg.find("--code-embeddings"), std::string::npos) << msg;
  EXPECT_FALSE(fs::exists(root / "bad"));
}

TEST(PrepareModelFolder, FromHuggingFaceFolderAndFromStageOneFolder) {
  auto root = temp_dir("hf");
  // A Hugging Face style folder: a text tokenizer without HOI tokens, an LM with 4 spare rows.
  {
    std::ofstream f(root / "captions.txt");
    for (int r = 0; r < 4; ++r)
      for (const char* c : kCaptions) f << c << "\n";
  }
  lm::train_sentencepiece((root / "captions.txt").string(), 40, (root / "hf").string(), 10, 1);
  auto hf_text = lm::TextTokenizer::load((root / "hf").string());
  auto cfg = lm::t5_preset("tiny");
  cfg.vocab_size = hf_text.size() + 4;
  lm::T5Model hf(cfg);
  hf->reset_parameters(2);
  lm::save_t5(*hf, (root / "hf").string());

  prepare_model_folder((root / "from_hf").string(), tokenizer_folder().string(), (root / "hf").string(), train_corpus(),
                       0, 0);
  auto text = lm::TextTokenizer::load((root / "from_hf" / "lm").string());
  EXPECT_EQ(text.size(), hf_text.size() + 3 + kHandCodes + kObjectCodes);
  auto lm = lm::load_t5((root / "from_hf" / "lm").string());
  EXPECT_EQ(lm->config().vocab_size, text.size());
  // The pretrained rows are kept.
  EXPECT_TRUE(
      torch::equal(lm->shared->weight.narrow(0, 0, hf_text.size()), hf->shared->weight.narrow(0, 0, hf_text.size())));

  // Stage 2 from a stage-1 folder: its lm/ is copied unchanged.
  prepare_model_folder((root / "stage2").string(), tokenizer_folder().string(), (root / "from_hf").string(),
                       train_corpus(), 0, 0);
  auto copied = lm::load_t5((root / "stage2" / "lm").string());
  EXPECT_TRUE(torch::equal(copied->shared->weight, lm->shared->weight));
  EXPECT_EQ(lm::TextTokenizer::load((root / "stage2" / "lm").string()).size(), text.size());
  EXPECT_DOUBLE_EQ(copied->config().dropout_rate, cfg.dropout_rate);

  // --dropout sets the copy's rate, and only that: the weights are the start's.
  ASSERT_GT(cfg.dropout_rate, 0);
  prepare_model_folder((root / "nodrop").string(), tokenizer_folder().string(), (root / "from_hf").string(),
                       train_corpus(), 0, 0, false, 0.0);
  auto nodrop = lm::load_t5((root / "nodrop" / "lm").string());
  EXPECT_DOUBLE_EQ(nodrop->config().dropout_rate, 0.0);
  EXPECT_DOUBLE_EQ(read_config(root / "nodrop")["lm_dropout"].get<double>(), 0.0);
  EXPECT_TRUE(torch::equal(nodrop->shared->weight, lm->shared->weight));

  // A corpus of other code counts than the tokenizer is refused, and leaves no folder behind.
  auto other = train_corpus();
  other.hand_codes = 32;
  auto msg = message_of([&] {
    prepare_model_folder((root / "bad").string(), tokenizer_folder().string(), (root / "from_hf").string(), other, 0,
                         0);
  });
  EXPECT_NE(msg.find("the corpus 32 and 8"), std::string::npos) << msg;
  EXPECT_FALSE(fs::exists(root / "bad"));
  msg = message_of([&] {
    prepare_model_folder((root / "bad").string(), tokenizer_folder().string(), (root / "nowhere").string(),
                         train_corpus(), 0, 0);
  });
  EXPECT_NE(msg.find("neither a preset"), std::string::npos) << msg;
  EXPECT_FALSE(fs::exists(root / "bad"));
  EXPECT_FALSE(fs::exists(root / "bad.partial"));
}

// ---- training -------------------------------------------------------------------------------

TEST(TrainLm, LossFallsInBothStages) {
  for (const std::string stage : {"pretrain", "instruct"}) {
    auto dir = prepared_copy("falls_" + stage);
    std::ostringstream log;
    auto o = short_options(stage, 60, log);
    o.on_checkpoint = viz::lm_loss_plot();  // what the CLI passes
    auto r = train_lm(dir.string(), train_corpus(), val_corpus(), o, false);
    EXPECT_EQ(r.steps, 60);
    auto lines = log_lines(dir);
    ASSERT_GE(lines.size(), 2u);
    const double first = lines.front()["loss"].get<double>();
    EXPECT_LT(r.last_loss, 0.6 * first) << stage << ": " << first << " -> " << r.last_loss;
    // Every kind of the stage's mixture is logged, in training and in validation.
    for (const auto& [kind, w] : o.resolved_mixture().weights) {
      EXPECT_TRUE(lines.front().contains("loss_" + kind_name(kind))) << kind_name(kind);
      EXPECT_TRUE(r.last_validation.contains("val_loss_" + kind_name(kind))) << kind_name(kind);
      // The input gap: the loss with another example's input, less the true loss.
      ASSERT_TRUE(r.last_validation.contains("val_gap_" + kind_name(kind))) << kind_name(kind);
      EXPECT_TRUE(std::isfinite(r.last_validation["val_gap_" + kind_name(kind)].get<double>()));
    }
    EXPECT_TRUE(r.last_validation.contains("val_loss"));
    EXPECT_TRUE(fs::exists(dir / "loss.png"));
    EXPECT_TRUE(fs::exists(dir / "train_state.safetensors"));
    auto config = read_config(dir);
    EXPECT_EQ(config["stage"], stage);
    EXPECT_EQ(config["steps"], 60);
    EXPECT_EQ(config["lm_start"], "tiny");  // prepare's keys are kept
    EXPECT_NE(log.str().find("tok/s"), std::string::npos);
  }
}

TEST(TrainLm, ResumeContinuesExactly) {
  auto straight = prepared_copy("straight"), stopped = prepared_copy("stopped");
  std::ostringstream log;
  auto o = short_options("instruct", 12, log);
  o.val_every = 4;
  o.save_every = 5;
  train_lm(straight.string(), train_corpus(), val_corpus(), o, false);
  auto first = o;
  first.stop_after = 6;
  EXPECT_EQ(train_lm(stopped.string(), train_corpus(), val_corpus(), first, false).steps, 6);
  EXPECT_EQ(train_lm(stopped.string(), train_corpus(), val_corpus(), o, true).steps, 12);

  expect_same_weights(straight, stopped);
  auto sa = io::load_safetensors((straight / "train_state.safetensors").string());
  auto sb = io::load_safetensors((stopped / "train_state.safetensors").string());
  for (const auto& [name, t] : sa.tensors) EXPECT_TRUE(torch::equal(t, sb.at(name))) << name;
  // The log holds each step once: the resumed run drops nothing and repeats nothing.
  std::vector<int64_t> steps_a, steps_b;
  for (const auto& l : log_lines(straight)) steps_a.push_back(l["step"].get<int64_t>());
  for (const auto& l : log_lines(stopped)) steps_b.push_back(l["step"].get<int64_t>());
  EXPECT_EQ(steps_a, steps_b);
}

TEST(TrainLm, TheInputGapRisesWhenTheModelReadsItsInput) {
  // Captioning the training sequences themselves: each sequence's codes pick its captions, so a
  // model that has learned them loses more with another sequence's motion in its prompt than with
  // its own (the gap measures what is read through the encoder).
  auto dir = prepared_copy("gap");
  std::ostringstream log;
  auto o = short_options("instruct", 200, log);
  o.mixture.weights = {{ExampleKind::kHoiToText, 1.0}};
  o.val_examples = 8;
  o.val_every = 10;
  train_lm(dir.string(), train_corpus(), train_corpus(), o, false);
  std::vector<double> gaps;
  for (const auto& l : log_lines(dir))
    if (l.contains("val_gap_hoi2t")) gaps.push_back(l["val_gap_hoi2t"].get<double>());
  ASSERT_EQ(gaps.size(), 20u);
  // The gap opens as the captions are learnt; it settles lower once the decoder also reads the
  // stream it is handed (the target holds it), but stays well above where it started.
  const double peak = *std::max_element(gaps.begin(), gaps.end());
  EXPECT_GT(peak, 0.08);
  EXPECT_GT(peak, 3 * gaps.front()) << gaps.front() << " -> " << peak;
  // Settled: the mean of the last five validations (one alone swings by a fifth).
  const double settled = std::accumulate(gaps.end() - 5, gaps.end(), 0.0) / 5;
  EXPECT_GT(settled, 1.25 * gaps.front()) << gaps.front() << " -> " << settled;
}

TEST(TrainLm, GivenPositionsAreFedButNotScored) {
  // A hand-generation example's object tokens are given: the loss is the mean cross-entropy of
  // the other positions, with the decoder fed the whole target (computed here from its logits).
  auto dir = prepared_copy("given");
  auto model = lm::load_t5((dir / "lm").string());
  model->eval();
  auto text = lm::TextTokenizer::load((dir / "lm").string());
  ExampleMaker maker(text, PromptTemplates::builtin(), {}, kHandCodes, kObjectCodes);
  std::mt19937_64 rng(3);
  auto e = maker.make(ExampleKind::kHandGen, train_corpus().sequences[0], rng);
  const auto other = maker.make(ExampleKind::kTextToHoi, train_corpus().sequences[1], rng);
  ASSERT_EQ(e.given.size(), e.target.size());
  const auto T = static_cast<int64_t>(e.target.size());
  auto ids = torch::tensor(e.input).unsqueeze(0);
  auto target = torch::tensor(e.target).unsqueeze(0);
  torch::NoGradGuard ng;
  auto logp = torch::log_softmax(model->forward(ids, torch::ones_like(ids), lm::shift_right(target, 0, 0))[0], -1);
  double scored = 0, all = 0;
  int n = 0;
  for (int64_t i = 0; i < T; ++i) {
    const double nll = -logp[i][e.target[static_cast<size_t>(i)]].item<double>();
    all += nll;
    if (!e.given[static_cast<size_t>(i)]) {
      scored += nll;
      ++n;
    }
  }
  ASSERT_LT(n, T);
  auto every = e;
  every.given.clear();
  // Alone, beside a shorter example of another task (padding), and with every position scored.
  const auto got = scored_losses(*model, {e, other, every}, 3);
  ASSERT_EQ(got.size(), 3u);
  EXPECT_NEAR(got[0], scored / n, 1e-4);
  EXPECT_NEAR(got[2], all / static_cast<double>(T), 1e-4);
  EXPECT_GT(std::abs(got[0] - got[2]), 1e-4);
  EXPECT_NEAR(scored_losses(*model, {e}, 1)[0], got[0], 1e-5);
  auto bad = e;
  bad.given.pop_back();
  EXPECT_NE(message_of([&] { scored_losses(*model, {bad}); }).find("given flags"), std::string::npos);
}

TEST(TrainLm, TaskBatchesHoldOneTaskEach) {
  // With one log line per step, a line's per-task losses name the tasks of that step's batch.
  auto kinds_per_line = [](const fs::path& dir) {
    std::vector<size_t> n;
    for (const auto& l : log_lines(dir)) {
      if (!l.contains("loss")) continue;
      size_t k = 0;
      for (auto it = l.begin(); it != l.end(); ++it) k += it.key().rfind("loss_", 0) == 0;
      n.push_back(k);
    }
    return n;
  };
  std::ostringstream log;
  auto o = short_options("instruct", 6, log);
  o.log_every = 1;
  auto mixed = prepared_copy("mixed_batches"), single = prepared_copy("task_batches");
  train_lm(mixed.string(), train_corpus(), val_corpus(), o, false);
  o.task_batches = true;
  train_lm(single.string(), train_corpus(), val_corpus(), o, false);
  auto m = kinds_per_line(mixed), t = kinds_per_line(single);
  ASSERT_EQ(t.size(), 6u);
  for (size_t k : t) EXPECT_EQ(k, 1u);
  EXPECT_GT(*std::max_element(m.begin(), m.end()), 1u);
}

TEST(TrainLm, ExampleMeanLossAndDecoderNoiseResumeExactly) {
  // Both draw from the step's seed (the noise from torch's generator), so a resumed run repeats
  // the uninterrupted one bit for bit; and they change what is learned.
  auto straight = prepared_copy("noise_straight"), stopped = prepared_copy("noise_stopped"),
       plain = prepared_copy("noise_plain");
  std::ostringstream log;
  auto o = short_options("instruct", 8, log);
  o.save_every = 4;
  o.loss_per = "example";
  o.decoder_noise = 0.5;
  train_lm(straight.string(), train_corpus(), val_corpus(), o, false);
  auto first = o;
  first.stop_after = 3;
  train_lm(stopped.string(), train_corpus(), val_corpus(), first, false);
  train_lm(stopped.string(), train_corpus(), val_corpus(), o, true);
  train_lm(plain.string(), train_corpus(), val_corpus(), short_options("instruct", 8, log), false);
  expect_same_weights(straight, stopped);
  auto a = io::load_safetensors((straight / "lm" / "model.safetensors").string());
  auto c = io::load_safetensors((plain / "lm" / "model.safetensors").string());
  bool differs = false;
  for (const auto& [name, t] : a.tensors) differs = differs || !torch::equal(t, c.at(name));
  EXPECT_TRUE(differs) << "--loss-per example and --decoder-noise changed nothing";
}

TEST(TrainLm, ResumeRefusesAChangedBatchStageOrSeed) {
  auto dir = prepared_copy("changed");
  std::ostringstream log;
  auto o = short_options("instruct", 8, log);
  o.stop_after = 2;
  train_lm(dir.string(), train_corpus(), val_corpus(), o, false);
  o.stop_after = 0;
  auto other = o;
  other.batch = 4;
  auto msg = message_of([&] { train_lm(dir.string(), train_corpus(), val_corpus(), other, true); });
  EXPECT_NE(msg.find("--batch 8"), std::string::npos) << msg;
  other = o;
  other.stage = "pretrain";
  msg = message_of([&] { train_lm(dir.string(), train_corpus(), val_corpus(), other, true); });
  EXPECT_NE(msg.find("--stage"), std::string::npos) << msg;
  other = o;
  other.seed = 9;
  msg = message_of([&] { train_lm(dir.string(), train_corpus(), val_corpus(), other, true); });
  EXPECT_NE(msg.find("--seed"), std::string::npos) << msg;
  // A new run in a folder that holds one, and a resume of a folder that holds none.
  msg = message_of([&] { train_lm(dir.string(), train_corpus(), val_corpus(), o, false); });
  EXPECT_NE(msg.find("--resume"), std::string::npos) << msg;
  auto fresh = prepared_copy("fresh");
  msg = message_of([&] { train_lm(fresh.string(), train_corpus(), val_corpus(), o, true); });
  EXPECT_NE(msg.find("no train_state"), std::string::npos) << msg;
  // A run saved before an option existed ran with its default: resuming with the default is no
  // change, and is not reported as one.
  const auto state_path = (dir / "train_state.safetensors").string();
  auto state = io::load_safetensors(state_path);
  auto saved_options = nlohmann::json::parse(state.metadata.at("options"));
  saved_options.erase("decoder_noise");
  state.metadata["options"] = saved_options.dump();
  io::save_safetensors(state_path, state.tensors, state.metadata);
  log.str("");
  other = o;
  other.stop_after = 1;
  EXPECT_EQ(train_lm(dir.string(), train_corpus(), val_corpus(), other, true).steps, 3);
  EXPECT_EQ(log.str().find("changed from"), std::string::npos) << log.str();
  // A changed learning rate is allowed and reported.
  other = o;
  other.lr = 1e-3;
  EXPECT_EQ(train_lm(dir.string(), train_corpus(), val_corpus(), other, true).steps, 8);
  EXPECT_NE(log.str().find("--lr changed"), std::string::npos);
}

TEST(TrainLm, RPrecisionThroughTheEvaluator) {
  auto dir = prepared_copy("rprecision");
  auto ev_dir = temp_dir("evaluator");
  eval::EvaluatorConfig ec;
  ec.word_dim = ec.text_hidden = ec.motion_channels = ec.motion_hidden = 8;
  ec.embed_dim = 8;
  std::vector<std::string> captions(std::begin(kCaptions), std::end(kCaptions));
  auto vocab = eval::Vocabulary::from_captions(captions);
  ec.vocab = vocab.size();
  torch::manual_seed(4);
  eval::Evaluator(ec, vocab, eval::EvaluatorNet(ec)).save(ev_dir.string());

  std::ostringstream log;
  auto o = short_options("instruct", 4, log);
  o.evaluator = ev_dir.string();
  o.val_rprecision = 4;
  auto r = train_lm(dir.string(), train_corpus(), val_corpus(), o, false);
  for (const char* k : {"val_rprecision_top1", "val_rprecision_top2", "val_rprecision_top3"}) {
    ASSERT_TRUE(r.last_validation.contains(k)) << r.last_validation.dump();
    const double v = r.last_validation[k].get<double>();
    EXPECT_GE(v, 0.0);
    EXPECT_LE(v, 1.0);
  }
  EXPECT_LE(r.last_validation["val_rprecision_top1"].get<double>(),
            r.last_validation["val_rprecision_top3"].get<double>());
}

// ---- options and errors ---------------------------------------------------------------------

TEST(LmTrainOptions, ValidationNamesTheFlag) {
  auto bad = [](const std::function<void(LmTrainOptions&)>& edit) {
    LmTrainOptions o;
    edit(o);
    return message_of([&] { o.validate(); });
  };
  EXPECT_EQ(bad([](LmTrainOptions&) {}), "");
  EXPECT_NE(bad([](LmTrainOptions& o) { o.stage = "finetune"; }).find("--stage"), std::string::npos);
  EXPECT_NE(bad([](LmTrainOptions& o) { o.steps = 0; }).find("--steps"), std::string::npos);
  EXPECT_NE(bad([](LmTrainOptions& o) { o.batch = 0; }).find("--batch"), std::string::npos);
  EXPECT_NE(bad([](LmTrainOptions& o) { o.lr = 0; }).find("--lr"), std::string::npos);
  EXPECT_NE(bad([](LmTrainOptions& o) { o.warmup = -1; }).find("--warmup"), std::string::npos);
  EXPECT_NE(bad([](LmTrainOptions& o) { o.min_lr_ratio = 1.5; }).find("--min-lr-ratio"), std::string::npos);
  EXPECT_NE(bad([](LmTrainOptions& o) { o.clip = -1; }).find("--clip"), std::string::npos);
  EXPECT_NE(bad([](LmTrainOptions& o) { o.weight_decay = -0.1; }).find("--weight-decay"), std::string::npos);
  EXPECT_NE(bad([](LmTrainOptions& o) { o.save_every = 0; }).find("--save-every"), std::string::npos);
  EXPECT_NE(bad([](LmTrainOptions& o) { o.val_examples = -1; }).find("--val-examples"), std::string::npos);
  EXPECT_NE(bad([](LmTrainOptions& o) { o.examples.length_prob = 2; }).find("--length-prob"), std::string::npos);
  EXPECT_NE(bad([](LmTrainOptions& o) { o.examples.null_prompt_prob = -0.1; }).find("--null-prompt-prob"),
            std::string::npos);
  EXPECT_NE(bad([](LmTrainOptions& o) {
              o.mixture.weights = {{ExampleKind::kTextToHoi, 0}};
            }).find("--mixture"),
            std::string::npos);
  EXPECT_NE(bad([](LmTrainOptions& o) { o.examples.spans.noise_density = 1.5; }), "");
  EXPECT_NE(bad([](LmTrainOptions& o) { o.loss_per = "sequence"; }).find("--loss-per"), std::string::npos);
  EXPECT_NE(bad([](LmTrainOptions& o) { o.decoder_noise = 1; }).find("--decoder-noise"), std::string::npos);
  EXPECT_NE(bad([](LmTrainOptions& o) { o.decoder_noise = -0.1; }).find("--decoder-noise"), std::string::npos);
}

TEST(LmTrainOptions, JsonRoundTrip) {
  LmTrainOptions o;
  o.stage = "pretrain";
  o.steps = 77;
  o.lr = 1e-4;
  o.seed = 12;
  o.examples.held_out_templates = true;
  o.examples.spans.mean_span = 2.5;
  o.examples.null_prompt_prob = 0.1;
  o.evaluator = "evaluator";
  o.loss_per = "example";
  o.decoder_noise = 0.25;
  o.task_batches = true;
  auto back = LmTrainOptions::from_json(o.to_json(), "options.json");
  EXPECT_EQ(back.to_json(), o.to_json());
  EXPECT_DOUBLE_EQ(back.examples.null_prompt_prob, 0.1);
  EXPECT_EQ(back.mixture.to_json_text(), Mixture::pretrain().to_json_text());
  auto msg = message_of([] { LmTrainOptions::from_json({{"steps", 10}, {"bogus", 1}}, "options.json"); });
  EXPECT_NE(msg.find("options.json"), std::string::npos) << msg;
  EXPECT_NE(msg.find("bogus"), std::string::npos) << msg;
  msg = message_of([] { LmTrainOptions::from_json({{"batch", "eight"}}, "options.json"); });
  EXPECT_NE(msg.find("'batch'"), std::string::npos) << msg;
  msg = message_of([] { LmTrainOptions::from_json({{"batch", 0}}, "options.json"); });
  EXPECT_NE(msg.find("--batch"), std::string::npos) << msg;
}

TEST(TrainLm, EmptyCorpusOrUnpreparedFolderIsAnError) {
  auto dir = prepared_copy("empty");
  std::ostringstream log;
  auto o = short_options("instruct", 4, log);
  TaskCorpus empty;
  empty.hand_codes = kHandCodes;
  empty.object_codes = kObjectCodes;
  auto msg = message_of([&] { train_lm(dir.string(), empty, val_corpus(), o, false); });
  EXPECT_NE(msg.find("training corpus is empty"), std::string::npos) << msg;
  msg = message_of([&] { train_lm(dir.string(), train_corpus(), empty, o, false); });
  EXPECT_NE(msg.find("validation corpus is empty"), std::string::npos) << msg;
  msg = message_of([&] {
    prepare_model_folder((temp_dir("empty_prepare") / "m").string(), tokenizer_folder().string(), "tiny", empty, 150,
                         0);
  });
  EXPECT_NE(msg.find("training corpus is empty"), std::string::npos) << msg;
  msg = message_of([&] { train_lm(temp_dir("unprepared").string(), train_corpus(), val_corpus(), o, false); });
  EXPECT_NE(msg.find("not a prepared model folder"), std::string::npos) << msg;
}

// ---- several processes (c10d Gloo on loopback) ----------------------------------------------

namespace {

// A prepared copy without dropout: dropout masks differ between one process and two by design.
fs::path prepared_copy_without_dropout(const std::string& name) {
  auto d = prepared_copy(name);
  const auto cfg_path = d / "lm" / "config.json";
  auto j = nlohmann::json::parse(hoi::read_file(cfg_path.string()));
  j["dropout_rate"] = 0.0;
  hoi::write_file_atomic(cfg_path.string(), j.dump(2));
  return d;
}

void expect_close_weights(const fs::path& a_dir, const fs::path& b_dir, double atol) {
  auto a = io::load_safetensors((a_dir / "lm" / "model.safetensors").string());
  auto b = io::load_safetensors((b_dir / "lm" / "model.safetensors").string());
  ASSERT_EQ(a.tensors.size(), b.tensors.size());
  double worst = 0;
  for (const auto& [name, t] : a.tensors) worst = std::max(worst, (t - b.at(name)).abs().max().item<double>());
  EXPECT_LT(worst, atol) << "largest weight difference between one process and two";
}

}  // namespace

TEST(TrainLmWorker, TwoRanks) {
  const auto scenario = test_support::dist_scenario();
  if (scenario != "lm" && scenario != "lm-resume") GTEST_SKIP() << "run by TrainLmDistributed.*";
  std::ostringstream log;
  auto o = short_options("instruct", 6, log);
  o.batch = 4;  // per rank: 2 x 4 = the one process's 8
  o.save_every = 3;
  o.comm = dist::connect(dist::read_environment());
  train_lm(std::getenv("HOIGPT_TEST_OUT"), train_corpus(), val_corpus(), o, scenario == "lm-resume");
}

TEST(TrainLmDistributed, TwoRanksOfFourMatchOneProcessOfEight) {
  if (!dist::gloo_available()) GTEST_SKIP() << "this LibTorch has no c10d Gloo";
  auto one = prepared_copy_without_dropout("dist_one"), two = prepared_copy_without_dropout("dist_two"),
       resumed = prepared_copy_without_dropout("dist_resumed");
  std::ostringstream log;
  auto o = short_options("instruct", 6, log);
  o.save_every = 3;
  train_lm(one.string(), train_corpus(), val_corpus(), o, false);
  EXPECT_EQ(test_support::run_ranks(2, "TrainLmWorker.TwoRanks", "lm", {{"HOIGPT_TEST_OUT", two.string()}}),
            (std::vector<int>{0, 0}));
  expect_close_weights(one, two, 2e-5);
  // The log's losses are the whole batch's.
  const auto a = log_lines(one), b = log_lines(two);
  ASSERT_EQ(a.size(), b.size());
  EXPECT_NEAR(a.front()["loss"].get<double>(), b.front()["loss"].get<double>(), 1e-4);
  // A run saved by one process at step 3 continues on two.
  auto first = o;
  first.stop_after = 3;
  train_lm(resumed.string(), train_corpus(), val_corpus(), first, false);
  EXPECT_EQ(test_support::run_ranks(2, "TrainLmWorker.TwoRanks", "lm-resume", {{"HOIGPT_TEST_OUT", resumed.string()}}),
            (std::vector<int>{0, 0}));
  expect_close_weights(one, resumed, 2e-5);
  // Three processes of 4 are not the run's 8 examples per step.
  o.batch = 4;
  o.comm = dist::local();
  EXPECT_NE(message_of([&] {
              train_lm(resumed.string(), train_corpus(), val_corpus(), o, true);
            }).find("8 examples per step (--batch times the processes), not 4"),
            std::string::npos);
}
