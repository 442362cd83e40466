// The text–HOI evaluator: caption words and <unk>, batch-independent embeddings, save/load,
// clear errors for corrupt folders and bad frames, and training on a toy set whose captions name
// distinct motions (the loss falls, R-Precision beats chance, --resume continues exactly).
#include <gtest/gtest.h>
#include <torch/torch.h>

#include <filesystem>
#include <fstream>

#include "dist_support.h"
#include "hoi/core/files.h"
#include "hoi/data/dataset.h"
#include "hoi/dist/communicator.h"
#include "hoi/dist/environment.h"
#include "hoi/eval/evaluator.h"
#include "hoi/eval/evaluator_train.h"
#include "hoi/io/safetensors.h"
#include "hoi/viz/train_plots.h"
#include "test_support.h"

namespace fs = std::filesystem;
using namespace hoi;
using namespace hoi::eval;
using test_support::message_of;

namespace {

fs::path temp_dir(const std::string& name) {
  auto d = fs::temp_directory_path() / ("hoigpt_test_eval_evaluator_" + name + "_" + std::to_string(::getpid()));
  fs::remove_all(d);
  fs::create_directories(d);
  return d;
}

torch::Tensor rot_z(const torch::Tensor& a) {  // [T] -> [T,3,3]
  auto c = a.cos(), s = a.sin(), z = torch::zeros_like(a), o = torch::ones_like(a);
  return torch::stack({torch::stack({c, -s, z}, 1), torch::stack({s, c, z}, 1), torch::stack({z, z, o}, 1)}, 1);
}

// Eight motion classes: class c moves the left (c even) or right (c odd) hand along x, y or z, or
// twists its wrist (c / 2); the other hand rests. Phase, amplitude and length vary per sequence.
const char* kHand[2] = {"left", "right"};
const char* kMove[4][2] = {{"slides sideways", "moves from side to side"},
                           {"pushes forward", "moves back and forth"},
                           {"lifts up and down", "bobs up and down"},
                           {"twists the wrist", "turns the wrist"}};

data::HoiSequence class_sequence(int c, int64_t T, double phase, double amp) {
  auto t = torch::arange(T, torch::kFloat32) / 20.0f;
  auto w = (t * 4.0f + static_cast<float>(phase)).sin() * static_cast<float>(amp);  // [T]
  const int side = c % 2, move = c / 2;
  torch::Tensor rot[2], trans[2];
  for (int s = 0; s < 2; ++s) {
    rot[s] = torch::eye(3).expand({T, 16, 3, 3}).clone();
    trans[s] = torch::stack({torch::full({T}, s == 0 ? -0.2f : 0.2f), torch::zeros({T}), torch::full({T}, 0.1f)}, 1);
  }
  if (move < 3)
    trans[side].select(1, move).add_(0.08f * w);
  else
    rot[side].select(1, 0).copy_(rot_z(1.2f * w));
  return data::HoiSequence::from_components(rot[0], trans[0], rot[1], trans[1], torch::zeros({T}),
                                            rot_z(torch::zeros({T})), torch::zeros({T, 3}), "box", 20.0);
}

std::vector<std::string> class_captions(int c) {
  const std::string h = kHand[c % 2];
  return {"The " + h + " hand " + kMove[c / 2][0] + ".", "The " + h + " hand " + kMove[c / 2][1] + "."};
}

// `train` + `test` sequences cycling through the eight classes, lengths 24..63 frames.
void write_class_dataset(const fs::path& dir, int train, int test) {
  data::DatasetWriter w(dir.string());
  for (int i = 0; i < train + test; ++i) {
    data::SequenceInfo info;
    info.id = (i < train ? "train_" : "test_") + std::to_string(i);
    info.split = i < train ? "train" : "test";
    info.captions = class_captions(i % 8);
    w.add(info, class_sequence(i % 8, 24 + (i * 7) % 40, 0.37 * i, 0.6 + 0.4 * ((i * 3) % 5) / 4.0));
  }
  w.finish();
}

EvaluatorConfig tiny_model() {
  EvaluatorConfig c;
  c.word_dim = 16;
  c.text_hidden = 24;
  c.motion_channels = 32;
  c.motion_hidden = 32;
  c.embed_dim = 32;
  return c;
}

EvaluatorTrainConfig toy_training(int steps) {
  EvaluatorTrainConfig t;
  t.steps = steps;
  t.batch = 16;
  t.lr = 3e-3;
  t.warmup = 10;
  t.log_every = 10;
  t.val_every = steps;
  t.save_every = steps;
  return t;
}

// An untrained evaluator over the toy captions' vocabulary.
Evaluator random_evaluator(uint64_t seed) {
  std::vector<std::string> caps;
  for (int c = 0; c < 8; ++c)
    for (auto& s : class_captions(c)) caps.push_back(s);
  auto vocab = Vocabulary::from_captions(caps);
  auto cfg = tiny_model();
  cfg.vocab = vocab.size();
  torch::manual_seed(seed);
  EvaluatorNet net(cfg);
  torch::NoGradGuard ng;
  net->motion_mean.copy_(torch::randn({208}) * 0.1);
  net->motion_std.copy_(torch::rand({208}) + 0.5);
  return Evaluator(cfg, vocab, net);
}

std::vector<torch::Tensor> some_motions() {
  return {class_sequence(0, 40, 0.1, 1.0).frames, class_sequence(3, 25, 0.5, 0.8).frames,
          class_sequence(6, 63, 0.9, 0.7).frames, class_sequence(7, 3, 0.2, 1.0).frames};
}

}  // namespace

TEST(EvaluatorText, CaptionWordsSplitPunctuationAndLowerCase) {
  EXPECT_EQ(caption_words("The Right hand, then it's UP!"),
            (std::vector<std::string>{"the", "right", "hand", ",", "then", "it's", "up", "!"}));
  EXPECT_EQ(caption_words("  lift it 3 times. "), (std::vector<std::string>{"lift", "it", "3", "times", "."}));
  EXPECT_TRUE(caption_words(" \t ").empty());
}

TEST(EvaluatorText, VocabularyIsSortedAndUnknownWordsAreUnk) {
  auto v = Vocabulary::from_captions({"The hand lifts the mug.", "A hand grasps it."});
  EXPECT_EQ(v.words(),
            (std::vector<std::string>{"<pad>", "<unk>", ".", "a", "grasps", "hand", "it", "lifts", "mug", "the"}));
  EXPECT_EQ(v.id("zebra"), Vocabulary::kUnk);
  auto ids = v.encode("The hand juggles the teapot.");
  EXPECT_EQ(ids, (std::vector<int64_t>{v.id("the"), v.id("hand"), Vocabulary::kUnk, v.id("the"), Vocabulary::kUnk,
                                       v.id(".")}));
  EXPECT_NE(message_of([&] { v.encode("   "); }).find("has no words"), std::string::npos);
  // An unknown word reads exactly as <unk> does.
  auto ev = random_evaluator(3);
  auto a = ev.embed_texts({"The left hand zorbles sideways."});
  auto b = ev.embed_texts({"The left hand quaffs sideways."});
  EXPECT_TRUE(torch::equal(a, b));
}

TEST(Evaluator, EmbeddingsAreUnitLengthAndIndependentOfTheBatch) {
  auto ev = random_evaluator(1);
  auto motions = some_motions();
  auto all = ev.embed_motions(motions);
  ASSERT_EQ(all.sizes(), (std::vector<int64_t>{4, 32}));
  EXPECT_TRUE(torch::allclose(all.norm(2, 1), torch::ones({4}), 1e-5, 1e-5));
  for (size_t i = 0; i < motions.size(); ++i) {
    auto alone = ev.embed_motions({motions[i]});
    EXPECT_TRUE(torch::allclose(alone[0], all[static_cast<int64_t>(i)], 1e-5, 1e-5)) << "motion " << i;
  }
  // A motion followed by frames past its end would read them: different lengths, different codes.
  EXPECT_FALSE(torch::allclose(ev.embed_motions({motions[2].narrow(0, 0, 40)})[0], all[2], 1e-3, 1e-3));
  std::vector<std::string> texts{"The left hand slides sideways.", "The right hand twists the wrist.", "A hand."};
  auto t = ev.embed_texts(texts);
  ASSERT_EQ(t.sizes(), (std::vector<int64_t>{3, 32}));
  for (size_t i = 0; i < texts.size(); ++i)
    EXPECT_TRUE(torch::allclose(ev.embed_texts({texts[i]})[0], t[static_cast<int64_t>(i)], 1e-5, 1e-5)) << texts[i];
}

TEST(Evaluator, SaveLoadGivesIdenticalEmbeddings) {
  auto dir = temp_dir("saveload");
  auto ev = random_evaluator(2);
  ev.save(dir.string());
  auto back = Evaluator::load(dir.string());
  EXPECT_EQ(back.vocab().words(), ev.vocab().words());
  auto motions = some_motions();
  EXPECT_TRUE(torch::equal(back.embed_motions(motions), ev.embed_motions(motions)));
  std::vector<std::string> texts{"The right hand bobs up and down.", "The left hand pushes forward."};
  EXPECT_TRUE(torch::equal(back.embed_texts(texts), ev.embed_texts(texts)));
  fs::remove_all(dir);
}

TEST(Evaluator, CorruptFoldersAreClearErrors) {
  auto dir = temp_dir("corrupt");
  const auto model = (dir / "model.safetensors").string(), cfg = (dir / "config.json").string();
  auto ev = random_evaluator(4);
  EXPECT_NE(message_of([&] { Evaluator::load((dir / "none").string()); }).find("is not a model folder"),
            std::string::npos);
  EXPECT_NE(message_of([&] { Evaluator::load(dir.string()); }).find("needs config.json and model.safetensors"),
            std::string::npos);

  ev.save(dir.string());
  const std::string bytes = hoi::read_file(model);
  hoi::write_file_atomic(model, bytes.substr(0, bytes.size() / 2));  // truncated
  auto m = message_of([&] { Evaluator::load(dir.string()); });
  EXPECT_NE(m.find("model.safetensors"), std::string::npos) << m;

  ev.save(dir.string());
  hoi::write_file_atomic(cfg, "{\"format\": \"hoigpt-evaluator-1\", \"model\": ");
  EXPECT_NE(message_of([&] { Evaluator::load(dir.string()); }).find("not valid JSON"), std::string::npos);

  ev.save(dir.string());
  hoi::write_file_atomic(cfg, "{\"format\": \"hoigpt-tokenizer-1\", \"model\": {}}");
  EXPECT_NE(message_of([&] { Evaluator::load(dir.string()); }).find("not an evaluator config"), std::string::npos);

  ev.save(dir.string());
  auto j = nlohmann::json::parse(hoi::read_file(cfg));
  j["model"]["text_hidden"] = 48;  // weights of another size
  hoi::write_file_atomic(cfg, j.dump());
  m = message_of([&] { Evaluator::load(dir.string()); });
  EXPECT_NE(m.find("has shape"), std::string::npos) << m;
  j["model"]["text_hidden"] = 24;
  j["model"]["layers"] = 2;
  hoi::write_file_atomic(cfg, j.dump());
  EXPECT_NE(message_of([&] { Evaluator::load(dir.string()); }).find("unknown evaluator model key 'layers'"),
            std::string::npos);

  ev.save(dir.string());
  auto file = io::load_safetensors(model);
  file.tensors["motion.out.weight"][0][0] = std::nanf("");
  io::save_safetensors(model, file.tensors, file.metadata);
  m = message_of([&] { Evaluator::load(dir.string()); });
  EXPECT_NE(m.find("'motion.out.weight' holds NaN"), std::string::npos) << m;

  auto meta = file.metadata;
  meta.erase("vocab");
  io::save_safetensors(model, net_tensors(ev.net()), meta);
  EXPECT_NE(message_of([&] { Evaluator::load(dir.string()); }).find("metadata 'vocab'"), std::string::npos);
  fs::remove_all(dir);
}

TEST(Evaluator, BadFramesAreClearErrors) {
  auto ev = random_evaluator(5);
  auto m = message_of([&] { ev.embed_motions({torch::zeros({10, 208}), torch::zeros({10, 207})}); });
  EXPECT_NE(m.find("motion 1 has 207 values per frame, expected 208"), std::string::npos) << m;
  auto bad = torch::zeros({10, 208});
  bad[4][7] = std::nanf("");
  EXPECT_NE(message_of([&] { ev.embed_motions({bad}); }).find("motion 0 holds NaN or Inf"), std::string::npos);
  EXPECT_NE(message_of([&] { ev.embed_motions({torch::zeros({208})}); }).find("must be a [T, 208] tensor"),
            std::string::npos);
}

TEST(EvaluatorTraining, ToyClassesLearnedAndResumeIsExact) {
  auto root = temp_dir("train");
  const auto data_dir = (root / "data").string();
  write_class_dataset(data_dir, 64, 64);
  std::ostringstream quiet;
  EvaluatorTrainOptions o;
  o.data_dir = data_dir;
  o.out_dir = (root / "full").string();
  o.workers = 1;
  o.log = &quiet;
  o.on_checkpoint = viz::evaluator_loss_plot();  // what the CLI passes
  auto r = train_evaluator(tiny_model(), toy_training(120), o);
  EXPECT_EQ(r.steps, 120);
  EXPECT_EQ(r.split, "test");
  // ln 16 = 2.77 for a uniform guess over the batch; a learned space is far below it.
  EXPECT_GT(r.first_loss, 2.0);
  EXPECT_LT(r.last_loss, 0.6 * r.first_loss);
  // Batches of 32 over 8 classes: a perfect model still ties with the ~3 other sequences of a
  // class (top-1 ~ 1/4, top-3 ~ 3/4); chance is 1/32 and 3/32.
  ASSERT_EQ(r.validation.batches, 2);
  EXPECT_GT(r.validation.top[0], 3.0 / 32);
  EXPECT_GT(r.validation.top[2], 0.4);
  EXPECT_LE(r.validation.top[0], r.validation.top[1]);
  EXPECT_LE(r.validation.top[1], r.validation.top[2]);
  for (const char* f : {"config.json", "model.safetensors", "train_state.safetensors", "log.jsonl", "loss.png"})
    EXPECT_TRUE(fs::exists(root / "full" / f)) << f;

  // Read back: each test caption lies nearer its own class's motions than the others'.
  auto ev = Evaluator::load(o.out_dir);
  auto data = data::Dataset::open(data_dir, {"box"});
  std::vector<torch::Tensor> frames;
  std::vector<std::string> texts;
  std::vector<int64_t> cls;
  for (const auto& info : data.split("test")) {
    frames.push_back(data.load(info.id).frames);
    texts.push_back(info.captions[1]);
    cls.push_back(std::stoi(info.id.substr(5)) % 8);
  }
  auto d = torch::cdist(ev.embed_texts(texts), ev.embed_motions(frames));  // [64, 64]
  auto nearest = d.argmin(1);
  int right = 0;
  for (int64_t i = 0; i < d.size(0); ++i)
    right += cls[static_cast<size_t>(nearest[i].item<int64_t>())] == cls[static_cast<size_t>(i)];
  EXPECT_GT(right, 32) << "captions whose nearest motion is of their class, of 64 (chance 8)";

  // Twenty steps at once, or ten and ten more with --resume: the same weights.
  EvaluatorTrainOptions a = o, b = o;
  a.out_dir = (root / "a").string();
  b.out_dir = (root / "b").string();
  train_evaluator(tiny_model(), toy_training(20), a);
  b.stop_after = 10;
  train_evaluator(tiny_model(), toy_training(20), b);
  EXPECT_NE(message_of([&] { train_evaluator(tiny_model(), toy_training(20), b); }).find("pass --resume"),
            std::string::npos);
  b.stop_after = 0;
  b.resume = true;
  auto rb = train_evaluator(tiny_model(), toy_training(20), b);
  EXPECT_EQ(rb.steps, 20);
  auto wa = io::load_safetensors(a.out_dir + "/model.safetensors"),
       wb = io::load_safetensors(b.out_dir + "/model.safetensors");
  ASSERT_EQ(wa.tensors.size(), wb.tensors.size());
  for (const auto& [k, t] : wa.tensors) EXPECT_TRUE(torch::equal(t, wb.tensors.at(k))) << k;

  auto c = o;
  c.out_dir = (root / "c").string();
  c.resume = true;
  EXPECT_NE(message_of([&] { train_evaluator(tiny_model(), toy_training(20), c); }).find("holds no train_state"),
            std::string::npos);
  fs::remove_all(root);
}

// ---- several processes (c10d Gloo on loopback) ----------------------------------------------

namespace {
// Dropout masks differ between one process and two by design.
EvaluatorConfig tiny_model_without_dropout() {
  auto c = tiny_model();
  c.dropout = 0;
  return c;
}
}  // namespace

TEST(EvaluatorTrainingWorker, TwoRanks) {
  if (test_support::dist_scenario() != "evaluator") GTEST_SKIP() << "run by EvaluatorTrainingDistributed.*";
  std::ostringstream quiet;
  EvaluatorTrainOptions o;
  o.data_dir = std::getenv("HOIGPT_TEST_DATA");
  o.out_dir = std::getenv("HOIGPT_TEST_OUT");
  o.workers = 1;
  o.log = &quiet;
  o.comm = dist::connect(dist::read_environment());
  auto t = toy_training(8);
  t.batch = 8;  // per rank: 2 x 8 = the one process's 16
  train_evaluator(tiny_model_without_dropout(), t, o);
}

TEST(EvaluatorTrainingDistributed, TwoRanksOfEightMatchOneProcessOfSixteen) {
  if (!dist::gloo_available()) GTEST_SKIP() << "this LibTorch has no c10d Gloo";
  auto root = temp_dir("dist");
  const auto data_dir = (root / "data").string();
  write_class_dataset(data_dir, 64, 64);
  std::ostringstream quiet;
  EvaluatorTrainOptions o;
  o.data_dir = data_dir;
  o.out_dir = (root / "one").string();
  o.workers = 1;
  o.log = &quiet;
  train_evaluator(tiny_model_without_dropout(), toy_training(8), o);
  const auto two = (root / "two").string();
  EXPECT_EQ(test_support::run_ranks(2, "EvaluatorTrainingWorker.TwoRanks", "evaluator",
                                    {{"HOIGPT_TEST_DATA", data_dir}, {"HOIGPT_TEST_OUT", two}}),
            (std::vector<int>{0, 0}));
  auto wa = io::load_safetensors(o.out_dir + "/model.safetensors");
  auto wb = io::load_safetensors(two + "/model.safetensors");
  ASSERT_EQ(wa.tensors.size(), wb.tensors.size());
  double worst = 0;
  for (const auto& [name, t] : wa.tensors)
    if (t.is_floating_point()) worst = std::max(worst, (t - wb.at(name)).abs().max().item<double>());
  EXPECT_LT(worst, 2e-5) << "largest weight difference between one process and two";
  // The folder records the job's batch of 16.
  EXPECT_EQ(nlohmann::json::parse(read_file(two + "/config.json"))["train"]["batch"], 16);
  // Two processes again: the same weights bit for bit.
  const auto again = (root / "two_again").string();
  EXPECT_EQ(test_support::run_ranks(2, "EvaluatorTrainingWorker.TwoRanks", "evaluator",
                                    {{"HOIGPT_TEST_DATA", data_dir}, {"HOIGPT_TEST_OUT", again}}),
            (std::vector<int>{0, 0}));
  auto wc = io::load_safetensors(again + "/model.safetensors");
  for (const auto& [name, t] : wb.tensors) EXPECT_TRUE(torch::equal(t, wc.at(name))) << name;
}
