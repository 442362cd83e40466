// The tasks layer: the token contract's streams, the corpus pieces (no leak of hidden frames into
// the given tokens), every task's example, the constraints (window counts, kept windows, given
// object tokens) on a random model, a tiny model that learns text <-> HOI pairs, and the model
// folder's and the requests' errors.
#include <gtest/gtest.h>
#include <torch/torch.h>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <random>

#include "hoi/core/error.h"
#include "hoi/core/files.h"
#include "hoi/core/hoi_tokens.h"
#include "hoi/core/json_file.h"
#include "hoi/io/safetensors.h"
#include "hoi/lm/hf_checkpoint.h"
#include "hoi/lm/text_tokenizer.h"
#include "hoi/tasks/corpus.h"
#include "hoi/tasks/examples.h"
#include "hoi/tasks/hoigpt.h"
#include "hoi/tasks/model_folder.h"
#include "hoi/tasks/scaling.h"
#include "hoi/tasks/trainer.h"
#include "hoi/tokenizer/tokenizer.h"
#include "test_support.h"
#include "toy_sequences.h"

namespace fs = std::filesystem;
using namespace hoi;
using namespace hoi::tasks;
using test_support::message_of;

namespace {

fs::path temp_dir(const std::string& name) { return test_support::scratch_dir("tasks", name); }

// Both hands circling near the object, which bobs.
data::HoiSequence toy_sequence(int64_t T, double phase, const std::string& object = "box") {
  return hoi::test_support::toy_sequence(T, phase, object);
}

// A random tiny tokenizer whose codebooks a few training-mode passes brought to life.
std::shared_ptr<tokenizer::Tokenizer> tiny_tokenizer() {
  auto cfg = tokenizer::preset("tiny");
  torch::manual_seed(3);
  tokenizer::HoiVqVae model(cfg.model);
  model->train();
  for (int i = 0; i < 3; ++i) model->forward(torch::randn({4, 32, 208}), torch::rand({4, 64, 3}) * 0.1);
  model->eval();
  return std::make_shared<tokenizer::Tokenizer>(cfg, model);
}

const std::vector<std::string> kCaptions = {"The right hand picks up the box.", "Both hands turn the box over.",
                                            "The left hand pushes the box away.", "The right hand taps the box twice."};

// A text tokenizer trained on the captions and the templates' words, with the HOI tokens.
std::shared_ptr<lm::TextTokenizer> tiny_text(const fs::path& dir, int64_t hand, int64_t object) {
  fs::create_directories(dir);
  const auto file = dir / "text.txt";
  {
    std::ofstream f(file);
    for (int r = 0; r < 3; ++r)
      for (const auto& c : kCaptions) f << c << "\n";
    for (const auto& list : PromptTemplates::list_names())
      for (const auto& t : PromptTemplates::builtin().all(list)) f << t << "\n";
  }
  lm::train_sentencepiece(file.string(), 300, (dir / "spm").string(), 100, 0);
  auto text = std::make_shared<lm::TextTokenizer>(lm::TextTokenizer::load((dir / "spm").string()));
  text->add_tokens(hoi_token_names(hand, object));
  return text;
}

struct Tiny {
  std::shared_ptr<tokenizer::Tokenizer> tok;
  std::shared_ptr<lm::TextTokenizer> text;
  lm::T5Model lm{nullptr};
};

Tiny tiny_parts(const fs::path& dir) {
  Tiny t;
  t.tok = tiny_tokenizer();
  const auto& m = t.tok->config().model;
  t.text = tiny_text(dir, m.hand_codes, m.object_codes);
  auto c = lm::t5_preset("tiny");
  c.vocab_size = t.text->size();
  c.dropout_rate = 0;
  t.lm = lm::T5Model(c);
  t.lm->reset_parameters(5);
  t.lm->eval();
  return t;
}

// The tiny parts written as a model folder at `dir` (tokenizer/, lm/, config.json with `extra`).
void write_model_folder(Tiny& t, const fs::path& dir, const nlohmann::json& extra = nlohmann::json::object()) {
  tokenizer::save_model_folder((dir / "tokenizer").string(), t.tok->config(), t.tok->model());
  lm::save_t5(*t.lm, (dir / "lm").string());
  t.text->save((dir / "lm").string());
  HoiGpt::write_config(dir.string(), PromptTemplates::builtin(), extra);
}

HoiGpt tiny_model(const fs::path& dir) {
  auto t = tiny_parts(dir);
  return HoiGpt::from_parts(dir.string(), t.tok, t.lm, t.text, PromptTemplates::builtin());
}

TaskSequence task_sequence(const tokenizer::Tokenizer& tok, int64_t T, double phase, int caption = 0) {
  data::SequenceInfo info;
  info.id = "seq_" + std::to_string(T) + "_" + std::to_string(caption);
  info.split = "train";
  info.object = "box";
  info.n_frames = T;
  info.captions = {kCaptions[caption % kCaptions.size()]};
  return encode_task_sequence(tok, info, toy_sequence(T, phase));
}

}  // namespace

// ---- the token contract ---------------------------------------------------------------------

TEST(HoiTokens, StreamAndCodesRoundTripAndMasks) {
  HoiVocab v;
  v.open = 10, v.close = 11, v.mask = 12, v.hand_first = 20, v.hand_count = 8, v.object_first = 40, v.object_count = 4,
  v.eos = 1;
  auto codes = torch::tensor({{1, 7, 3}, {0, 2, 0}}, torch::kLong);
  auto ids = v.stream(codes);
  EXPECT_EQ(ids, (std::vector<int64_t>{10, 21, 27, 43, 20, 22, 40, 11}));
  EXPECT_EQ(hoi_stream_error(ids, v, HoiMode::kHoiOnly, true), "");
  EXPECT_TRUE(torch::equal(v.codes(ids), codes));
  auto masked = torch::tensor({{-1, -1, 3}, {-1, -1, -1}}, torch::kLong);
  EXPECT_EQ(v.stream(masked), (std::vector<int64_t>{10, 12, 12, 43, 12, 12, 12, 11}));
  EXPECT_EQ(hoi_text(masked), "<hoi> <hoi_mask> <hoi_mask> <obj_3> <hoi_mask> <hoi_mask> <hoi_mask> </hoi>");
  EXPECT_NE(message_of([&] { v.codes({10, 43, 21, 22, 11}); }).find("not a hand code"), std::string::npos);
  EXPECT_NE(message_of([&] { v.codes({10, 21, 22, 11}); }).find("whole windows"), std::string::npos);
  EXPECT_NE(message_of([&] {
              v.stream(torch::tensor({{8, 0, 0}}, torch::kLong));
            }).find("outside the codebook"),
            std::string::npos);
  EXPECT_EQ(hoi_token_names(2, 1),
            (std::vector<std::string>{"<hoi>", "</hoi>", "<hoi_mask>", "<hand_0>", "<hand_1>", "<obj_0>"}));
}

// ---- the corpus -----------------------------------------------------------------------------

TEST(TaskCorpus, SplitPointsInWindows) {
  EXPECT_EQ(prediction_windows(2), 1);
  EXPECT_EQ(prediction_windows(10), 2);
  EXPECT_EQ(prediction_windows(49), 10);
  EXPECT_EQ(interpolation_windows(3), (std::pair<int64_t, int64_t>{1, 2}));
  EXPECT_EQ(interpolation_windows(8), (std::pair<int64_t, int64_t>{2, 6}));
  EXPECT_EQ(interpolation_windows(49), (std::pair<int64_t, int64_t>{12, 37}));
  EXPECT_NE(message_of([] { interpolation_windows(2); }).find("at least 3 windows"), std::string::npos);
}

TEST(TaskCorpus, GivenTokensDoNotSeeTheHiddenFrames) {
  auto tok = tiny_tokenizer();
  data::SequenceInfo info;
  info.id = "a";
  info.object = "box";
  info.n_frames = 40;
  auto seq = toy_sequence(40, 0.3);
  auto other = seq;
  other.frames = seq.frames.clone();
  other.frames.narrow(0, 8, 32).add_(torch::randn({32, 208}) * 0.5);  // the hidden 80% replaced
  auto a = encode_task_sequence(*tok, info, seq), b = encode_task_sequence(*tok, info, other);
  ASSERT_EQ(a.prefix.size(0), prediction_windows(10));
  EXPECT_TRUE(torch::equal(a.prefix, b.prefix));  // identical whether or not the hidden frames exist
  EXPECT_TRUE(torch::equal(a.prefix, tok->encode(slice_frames(seq, 0, 8))));
  // Interpolation's given ends are encoded alone too.
  const auto [first, second] = interpolation_windows(10);
  auto c = encode_task_sequence(*tok, info, seq);
  auto hidden = seq;
  hidden.frames = seq.frames.clone();
  hidden.frames.narrow(0, first * 4, (second - first) * 4).add_(torch::randn({(second - first) * 4, 208}) * 0.5);
  auto d = encode_task_sequence(*tok, info, hidden);
  EXPECT_TRUE(torch::equal(c.head, d.head));
  EXPECT_TRUE(torch::equal(c.tail, d.tail));
}

TEST(TaskCorpus, SaveLoadRoundTripAndCorruptFiles) {
  auto tok = tiny_tokenizer();
  const auto dir = temp_dir("corpus");
  TaskCorpus c;
  c.tokenizer = "tok";
  c.tokenizer_digest = "0123";
  c.hand_codes = tok->config().model.hand_codes;
  c.object_codes = tok->config().model.object_codes;
  for (int i = 0; i < 3; ++i) c.sequences.push_back(task_sequence(*tok, 24 + 9 * i, 0.2 * i, i));
  save_task_corpus(dir.string(), "train", c);
  auto back = load_task_corpus(dir.string(), "train");
  ASSERT_EQ(back.size(), 3u);
  EXPECT_EQ(back.tokenizer_digest, "0123");
  for (size_t i = 0; i < 3; ++i) {
    EXPECT_TRUE(torch::equal(back.sequences[i].codes, c.sequences[i].codes.to(torch::kLong)));
    EXPECT_TRUE(torch::equal(back.sequences[i].tail, c.sequences[i].tail.to(torch::kLong)));
    EXPECT_EQ(back.sequences[i].info.captions, c.sequences[i].info.captions);
  }
  EXPECT_NE(message_of([&] { load_task_corpus(dir.string(), "test"); }).find("has no split 'test'"), std::string::npos);
  const auto path = dir / "train.safetensors";
  auto bytes = hoi::read_file(path.string());
  hoi::write_file_atomic(path.string(), bytes.substr(0, bytes.size() / 2));
  EXPECT_NE(message_of([&] { load_task_corpus(dir.string(), "train"); }), "");
  save_task_corpus(dir.string(), "train", c);
  std::ofstream(dir / "train.jsonl", std::ios::app) << data::to_json(c.sequences[0].info).dump() << "\n";
  EXPECT_NE(message_of([&] { load_task_corpus(dir.string(), "train"); }).find("offsets"), std::string::npos);
}

// A cached corpus is reused only for the same tokenizer weights and the same sequences: a data
// set synthesised again (other manifest lines) or another tokenizer rebuilds it.
TEST(TaskCorpus, CacheIsRebuiltForOtherDataOrWeights) {
  auto tok = tiny_tokenizer();
  const auto root = temp_dir("cache");
  const auto tok_dir = root / "tok";
  tokenizer::save_model_folder(tok_dir.string(), tok->config(), tok->model());
  auto write_data = [&](int frames) {
    const auto ds_dir = root / "data";
    fs::remove_all(ds_dir);
    data::DatasetWriter w(ds_dir.string());
    for (int i = 0; i < 2; ++i) {
      data::SequenceInfo info;
      info.id = "test_00000" + std::to_string(i);
      info.split = "test";
      info.captions = {kCaptions[i]};
      w.add(info, toy_sequence(frames + 8 * i, 0.3 * i));
    }
    w.finish();
    return data::Dataset::open(ds_dir.string(), {"box"});
  };
  const auto cache = (root / "corpus").string();
  auto ds = write_data(32);
  auto first = cached_task_corpus(cache, "test", *tok, tok_dir.string(), ds, 1);
  ASSERT_EQ(first.size(), 2u);
  EXPECT_EQ(first.sequences[0].info.n_frames, 32);
  auto again = cached_task_corpus(cache, "test", *tok, tok_dir.string(), ds, 1);  // reused
  EXPECT_TRUE(torch::equal(again.sequences[1].codes, first.sequences[1].codes));
  ds = write_data(40);  // the same ids, other sequences
  auto rebuilt = cached_task_corpus(cache, "test", *tok, tok_dir.string(), ds, 1);
  EXPECT_EQ(rebuilt.sequences[0].info.n_frames, 40);
  EXPECT_EQ(load_task_corpus(cache, "test").sequences[0].info.n_frames, 40);  // and saved
  hoi::write_file_atomic((tok_dir / "config.json").string(), hoi::read_file((tok_dir / "config.json").string()) + "\n");
  auto other = cached_task_corpus(cache, "test", *tok, tok_dir.string(), ds, 1);
  EXPECT_EQ(other.tokenizer_digest, tokenizer_digest(tok_dir.string()));
  EXPECT_EQ(load_task_corpus(cache, "test").tokenizer_digest, tokenizer_digest(tok_dir.string()));
}

// ---- examples -------------------------------------------------------------------------------

TEST(Examples, EveryTaskHasItsInputAndTarget) {
  const auto dir = temp_dir("examples");
  auto t = tiny_parts(dir);
  const auto& mc = t.tok->config().model;
  ExampleMaker ex(*t.text, PromptTemplates::builtin(), {}, mc.hand_codes, mc.object_codes);
  const auto& v = ex.vocab();
  auto s = task_sequence(*t.tok, 40, 0.1);
  const int64_t W = s.windows(), P = prediction_windows(W);
  const auto [first, second] = interpolation_windows(W);
  std::mt19937_64 rng(1);
  auto count = [](const std::vector<int64_t>& ids, int64_t id) { return std::count(ids.begin(), ids.end(), id); };
  auto with_eos = [&](std::vector<int64_t> ids) {
    ids.push_back(v.eos);
    return ids;
  };
  for (int rep = 0; rep < 5; ++rep) {
    auto e = ex.make(ExampleKind::kTextToHoi, s, rng);
    EXPECT_EQ(e.target, with_eos(v.stream(s.codes)));
    EXPECT_EQ(count(e.input, v.open), 0);
    EXPECT_TRUE(e.given.empty());
    // Captioning: the stream (given), then the caption.
    e = ex.make(ExampleKind::kHoiToText, s, rng);
    auto stream_then_caption = v.stream(s.codes);
    const auto caption = t.text->encode(kCaptions[0]);
    stream_then_caption.insert(stream_then_caption.end(), caption.begin(), caption.end());
    EXPECT_EQ(e.target, stream_then_caption);
    EXPECT_EQ(count(e.input, v.open), 1);
    ASSERT_EQ(e.given.size(), e.target.size());
    for (size_t i = 0; i < e.given.size(); ++i) EXPECT_EQ(e.given[i], i < v.stream(s.codes).size()) << i;
    // Prediction: the prompt holds the first P windows, the target the whole stream with those
    // windows (encoded alone) given: fed to the decoder at positions 1 … 3P, not scored.
    e = ex.make(ExampleKind::kPredict, s, rng);
    EXPECT_EQ(count(e.input, v.open), 1);
    EXPECT_EQ(e.target, with_eos(v.stream(torch::cat({s.prefix.to(torch::kLong), s.codes.narrow(0, P, W - P)}, 0))));
    EXPECT_EQ(hoi_stream_error(std::vector<int64_t>(e.target.begin(), e.target.end() - 1), v, HoiMode::kHoiOnly, true),
              "");
    ASSERT_EQ(e.given.size(), e.target.size());
    for (size_t i = 0; i < e.given.size(); ++i) EXPECT_EQ(e.given[i], i >= 1 && i <= static_cast<size_t>(3 * P)) << i;
    e = ex.make(ExampleKind::kInterpolate, s, rng);
    EXPECT_EQ(count(e.input, v.mask), 3 * (second - first));
    auto target = v.codes(std::vector<int64_t>(e.target.begin(), e.target.end() - 1));
    EXPECT_TRUE(torch::equal(target.narrow(0, 0, first), s.head.to(torch::kLong)));
    EXPECT_TRUE(torch::equal(target.narrow(0, second, W - second), s.tail.to(torch::kLong)));
    EXPECT_TRUE(torch::equal(target.narrow(0, first, second - first),
                             s.codes.narrow(0, first, second - first).to(torch::kLong)));
    ASSERT_EQ(e.given.size(), e.target.size());
    for (size_t i = 0; i < e.given.size(); ++i) {
      const int64_t t = (static_cast<int64_t>(i) - 1) / 3;  // the window of stream position i
      const bool in_window = i >= 1 && i <= static_cast<size_t>(3 * W);
      EXPECT_EQ(e.given[i], in_window && (t < first || t >= second)) << i;
    }
    e = ex.make(ExampleKind::kHandGen, s, rng);
    EXPECT_EQ(count(e.input, v.mask), 2 * W);
    EXPECT_EQ(e.target, with_eos(v.stream(s.codes)));
    ASSERT_EQ(e.given.size(), e.target.size());
    for (size_t i = 0; i < e.given.size(); ++i)  // the object tokens are given, the hands scored
      EXPECT_EQ(e.given[i], i >= 1 && i <= static_cast<size_t>(3 * W) && (i - 1) % 3 == 2) << i;
    for (auto k : {ExampleKind::kSpanText, ExampleKind::kSpanHoi, ExampleKind::kSpanPair}) {
      e = ex.make(k, s, rng);
      EXPECT_EQ(e.input.back(), v.eos);
      EXPECT_EQ(e.target.back(), v.eos);
      const auto sentinel = t.text->extra_id(0);
      EXPECT_EQ(e.target.front(), sentinel);
      EXPECT_GE(count(e.input, sentinel), 1);
    }
  }
  // The held-out fifth of the templates gives other prompts.
  ExampleOptions held;
  held.held_out_templates = true;
  ExampleMaker hx(*t.text, PromptTemplates::builtin(), held, mc.hand_codes, mc.object_codes);
  const auto seen = ex.templates_of("hoi2t"), unseen = hx.templates_of("hoi2t");
  for (const auto& u : unseen) EXPECT_EQ(std::count(seen.begin(), seen.end(), u), 0);
  EXPECT_EQ(unseen.size() * 5, PromptTemplates::builtin().all("hoi2t").size() / 5 * 5);
  // With null_prompt_prob the text -> HOI prompt is sometimes the null prompt (the empty text),
  // the target unchanged; with it 0 no prompt is empty.
  ExampleOptions nulls;
  nulls.null_prompt_prob = 0.5;
  ExampleMaker nx(*t.text, PromptTemplates::builtin(), nulls, mc.hand_codes, mc.object_codes);
  EXPECT_EQ(nx.null_prompt(), std::vector<int64_t>{v.eos});
  int null_prompts = 0;
  for (int rep = 0; rep < 200; ++rep) {
    auto e = nx.make(ExampleKind::kTextToHoi, s, rng);
    EXPECT_EQ(e.target, with_eos(v.stream(s.codes)));
    null_prompts += e.input == nx.null_prompt();
    EXPECT_NE(ex.make(ExampleKind::kTextToHoi, s, rng).input, ex.null_prompt());
  }
  EXPECT_GT(null_prompts, 70);
  EXPECT_LT(null_prompts, 130);
  nulls.null_prompt_prob = 1.5;
  EXPECT_NE(message_of([&] {
              ExampleMaker(*t.text, PromptTemplates::builtin(), nulls, mc.hand_codes, mc.object_codes);
            }).find("null_prompt_prob"),
            std::string::npos);
  // A text tokenizer of other code counts is refused.
  EXPECT_NE(message_of([&] {
              ExampleMaker(*t.text, PromptTemplates::builtin(), {}, mc.hand_codes + 1, mc.object_codes);
            }).find("pair the LM with the tokenizer"),
            std::string::npos);
}

TEST(Examples, MixtureDrawsItsWeightsAndRejectsBadOnes) {
  auto m = Mixture::from_json_text(R"({"t2hoi": 3, "hoi2t": 1, "predict": 0})", "--mixture");
  std::mt19937_64 rng(0);
  int t2hoi = 0;
  for (int i = 0; i < 4000; ++i) {
    auto k = m.draw(rng);
    EXPECT_NE(k, ExampleKind::kPredict);
    t2hoi += k == ExampleKind::kTextToHoi;
  }
  EXPECT_NEAR(t2hoi / 4000.0, 0.75, 0.03);
  EXPECT_NE(message_of([] { Mixture::from_json_text(R"({"dance": 1})", "x"); }).find("span_text"), std::string::npos);
  EXPECT_NE(message_of([] { Mixture::from_json_text(R"({"t2hoi": 0})", "x"); }).find("positive"), std::string::npos);
  EXPECT_NE(message_of([] { Mixture::from_json_text(R"({"t2hoi": -1})", "x"); }).find(">= 0"), std::string::npos);
}

// ---- constraints on a random model ----------------------------------------------------------

TEST(HoiGptTasks, ConstraintsHoldOnARandomModel) {
  const auto dir = temp_dir("constraints");
  auto model = tiny_model(dir);
  const auto& v = model.examples().vocab();
  auto a = task_sequence(model.tokenizer(), 40, 0.1), b = task_sequence(model.tokenizer(), 29, 0.7, 1);
  TaskOptions o;
  o.samples = 2;
  o.seed = 4;
  // Interpolation keeps the given windows exactly; the output has every window.
  auto interp = model.complete_codes(Task::kInterpolate, {&a, &b}, o);
  for (int i = 0; i < 2; ++i) {
    const auto& s = i ? b : a;
    const auto [first, second] = interpolation_windows(s.windows());
    ASSERT_EQ(interp[i].size(), 2u);
    for (const auto& c : interp[i]) {
      ASSERT_EQ(c.size(0), s.windows());
      EXPECT_TRUE(torch::equal(c.narrow(0, 0, first), s.head.to(torch::kLong)));
      EXPECT_TRUE(torch::equal(c.narrow(0, second, s.windows() - second), s.tail.to(torch::kLong)));
    }
  }
  // Object-conditioned hands carry exactly the given object tokens.
  auto hands = model.complete_codes(Task::kHandGen, {&a, &b}, o);
  for (int i = 0; i < 2; ++i)
    for (const auto& c : hands[i])
      EXPECT_TRUE(torch::equal(c.select(1, 2), (i ? b : a).codes.select(1, 2).to(torch::kLong)));
  // Prediction: the given windows, then the rest up to the sequence's length.
  auto pred = model.complete_codes(Task::kPredict, {&a}, o);
  for (const auto& c : pred[0]) {
    ASSERT_EQ(c.size(0), a.windows());
    EXPECT_TRUE(torch::equal(c.narrow(0, 0, a.prefix.size(0)), a.prefix.to(torch::kLong)));
  }
  // Text -> HOI at a requested window count, greedy and beam search.
  for (int beams : {1, 3}) {
    TaskOptions g;
    g.num_beams = beams;
    auto codes = model.generate_codes(model.text_prompt("The right hand picks up the box.", "box", 1.4, g), 7, g);
    ASSERT_EQ(codes.size(), 1u);
    EXPECT_EQ(codes[0].size(0), 7);
  }
  // Decoded sequences have the requested length.
  T2HoiRequest r;
  r.text = "Grab the box with your left hand.";
  r.seconds = 2.1;
  TaskOptions guided;  // guided against the null prompt, sampled twice: the same grammar and length
  guided.guidance = 2.5;
  guided.samples = 2;
  auto guided_seqs = model.generate(r, guided);
  ASSERT_EQ(guided_seqs.size(), 2u);
  for (const auto& g : guided_seqs) EXPECT_EQ(g.n_frames(), 42);
  auto seqs = model.generate(r);
  ASSERT_EQ(seqs.size(), 1u);
  EXPECT_EQ(seqs[0].n_frames(), 42);
  EXPECT_EQ(seqs[0].object, "box");
  EXPECT_EQ(hoi_stream_error(v.stream(model.tokenizer().encode(seqs[0])), v, HoiMode::kHoiOnly, true), "");
  // Captions follow the given stream (forced into the decoder), hold no HOI token and at least
  // one word, greedy, sampled and by beam search.
  auto caps = model.caption(seqs[0]);
  ASSERT_EQ(caps.size(), 1u);
  EXPECT_EQ(caps[0].find("<hoi"), std::string::npos);
  EXPECT_FALSE(caps[0].empty());
  TaskOptions sampled;
  sampled.samples = 2;
  sampled.do_sample = true;
  TaskOptions beams;
  beams.num_beams = 3;
  for (const auto& o : {sampled, beams}) {
    auto more = model.caption(seqs[0], o);
    ASSERT_EQ(more.size(), static_cast<size_t>(o.samples));
    for (const auto& c : more) {
      EXPECT_EQ(c.find("<hoi"), std::string::npos);
      EXPECT_EQ(c.find("hand_"), std::string::npos);
      EXPECT_FALSE(c.empty());
    }
  }
}

TEST(HoiGptTasks, RerankingKeepsTheCandidateTheCaptionerFindsLikeliest) {
  const auto dir = temp_dir("rerank");
  auto model = tiny_model(dir);
  const std::string sentence = "The right hand picks up the box.";
  TaskOptions draw;
  draw.do_sample = true;
  draw.seed = 5;
  draw.rerank = 1;
  draw.samples = 4;
  const HoiGpt::StreamRequest request{model.text_prompt(sentence, "box", 1.4, draw), {7, {}}, sentence, "box"};
  const auto candidates = model.generate_streams({request}, draw).front();
  ASSERT_EQ(candidates.size(), 4u);
  bool differ = false;  // the choice below is a real one
  for (const auto& c : candidates) differ = differ || !torch::equal(c, candidates[0]);
  EXPECT_TRUE(differ);
  const auto score = model.caption_log_likelihood(candidates, "box", sentence);
  ASSERT_EQ(score.size(), 4u);
  for (double x : score) EXPECT_TRUE(std::isfinite(x) && x < 0) << x;
  // The score is the LM's own teacher-forced loss over stream + caption less that over the stream
  // alone (the decoder is causal), each times its token count.
  {
    const auto& ex = model.examples();
    PromptFields f;
    f.object = ex.display_name("box");
    f.frames = candidates[1].size(0) * model.tokenizer().frames_per_code();
    f.seconds = f.frames / 20.0;
    f.motion = hoi_text(candidates[1]);
    const auto prompt = ex.prompt(ex.templates_of("hoi2t").front(), f);
    auto labels = ex.vocab().stream(candidates[1]);
    const auto stream_length = static_cast<int64_t>(labels.size());
    const auto words = model.text().encode(sentence, true);
    labels.insert(labels.end(), words.begin(), words.end());
    auto lab = torch::tensor(labels, torch::kLong).unsqueeze(0);
    auto ids = torch::tensor(prompt, torch::kLong).unsqueeze(0);
    torch::NoGradGuard no_grad;
    const double whole = model.lm().loss(ids, torch::ones_like(ids), lab).item<double>() * lab.size(1);
    const double stream = model.lm().loss(ids, torch::ones_like(ids), lab.narrow(1, 0, stream_length)).item<double>() *
                          static_cast<double>(stream_length);
    EXPECT_NEAR(stream - whole, score[1], 1e-3 * std::abs(score[1]));
  }
  // rerank 4: the best of the four the same draw gives; rerank 2 with two samples: the best of each pair.
  TaskOptions best = draw;
  best.samples = 1;
  best.rerank = 4;
  const auto top = std::max_element(score.begin(), score.end()) - score.begin();
  const auto one = model.generate_streams({request}, best).front();
  ASSERT_EQ(one.size(), 1u);
  EXPECT_TRUE(torch::equal(one[0], candidates[static_cast<size_t>(top)]));
  best.samples = 2;
  best.rerank = 2;
  const auto two = model.generate_streams({request}, best).front();
  ASSERT_EQ(two.size(), 2u);
  for (int k = 0; k < 2; ++k)
    EXPECT_TRUE(
        torch::equal(two[static_cast<size_t>(k)], candidates[2 * k + (score[2 * k + 1] > score[2 * k] ? 1 : 0)]));
  // A sentence the model generates for: the reranked sequence has the requested length.
  T2HoiRequest r;
  r.text = sentence;
  r.seconds = 1.4;
  TaskOptions four;
  four.rerank = 4;
  auto seqs = model.generate(r, four);
  ASSERT_EQ(seqs.size(), 1u);
  EXPECT_EQ(seqs[0].n_frames(), 28);
  // Reranking is for text -> HOI and sampled candidates only.
  TaskOptions beams = four;
  beams.num_beams = 2;
  EXPECT_NE(message_of([&] { model.generate(r, beams); }).find("cannot be combined with beams"), std::string::npos);
  auto s = task_sequence(model.tokenizer(), 40, 0.1);
  EXPECT_NE(message_of([&] {
              model.complete_codes(Task::kPredict, {&s}, four);
            }).find("--rerank applies to text -> HOI only"),
            std::string::npos);
  EXPECT_NE(message_of([&] { model.caption_codes({&s}, beams); }).find("cannot be combined with beams"),
            std::string::npos);
  EXPECT_NE(message_of([&] { model.caption_log_likelihood(candidates, "box", " "); }).find("the sentence is empty"),
            std::string::npos);
}

TEST(HoiGptTasks, CaptionRerankingKeepsTheCaptionUnderWhichTheMotionIsLikeliest) {
  const auto dir = temp_dir("caption_rerank");
  auto model = tiny_model(dir);
  auto s = task_sequence(model.tokenizer(), 40, 0.1);
  TaskOptions draw;
  draw.do_sample = true;
  draw.seed = 3;
  draw.samples = 3;
  const auto candidates = model.caption_codes({&s}, draw).front();
  ASSERT_EQ(candidates.size(), 3u);
  EXPECT_FALSE(candidates[0] == candidates[1] && candidates[1] == candidates[2]);  // a real choice
  const auto score = model.motion_log_likelihood(s.codes, s.info.object, candidates);
  ASSERT_EQ(score.size(), 3u);
  // The score is the LM's teacher-forced text -> HOI loss of the stream (eos included) times its length.
  {
    const auto& ex = model.examples();
    PromptFields f;
    f.caption = candidates[2];
    f.object = ex.display_name(s.info.object);
    auto target = ex.vocab().stream(s.codes);
    target.push_back(ex.vocab().eos);
    auto ids = torch::tensor(ex.prompt(ex.templates_of("t2hoi").front(), f), torch::kLong).unsqueeze(0);
    auto lab = torch::tensor(target, torch::kLong).unsqueeze(0);
    torch::NoGradGuard no_grad;
    const double loss = model.lm().loss(ids, torch::ones_like(ids), lab).item<double>();
    EXPECT_NEAR(-loss * static_cast<double>(target.size()), score[2], 1e-3 * std::abs(score[2]));
  }
  TaskOptions best = draw;
  best.samples = 1;
  best.rerank = 3;
  const auto one = model.caption_codes({&s}, best).front();
  ASSERT_EQ(one.size(), 1u);
  EXPECT_EQ(one[0], candidates[static_cast<size_t>(std::max_element(score.begin(), score.end()) - score.begin())]);
}

TEST(HoiGptTasks, LongRequestsAreContinuedChunkByChunk) {
  const auto dir = temp_dir("long");
  auto model = tiny_model(dir);
  T2HoiRequest r;
  r.text = "Both hands turn the box over.";
  r.seconds = 14.0;  // beyond one 49-window stream
  auto seqs = model.generate(r);
  ASSERT_EQ(seqs.size(), 1u);
  EXPECT_EQ(seqs[0].n_frames(), 280);
  EXPECT_TRUE(torch::isfinite(seqs[0].frames).all().item<bool>());
}

// A sequence whose three tracked points move at constant velocity, except for a velocity kink
// of `kink` m/s at frame `at` (none when at < 0).
static data::HoiSequence straight_sequence(int64_t T, int64_t at, float kink) {
  auto seq = test_support::toy_sequence(T, 0.0, "box");
  auto x = torch::arange(T, torch::kFloat32) * 0.01f;
  if (at >= 0) x = x + torch::clamp(torch::arange(T, torch::kFloat32) - at, 0) * (kink / 20.0f);
  namespace L = data::layout;
  for (int at3 : {L::kLeft + L::kHandTrans, L::kRight + L::kHandTrans, L::kObject + 7}) {
    seq.frames.select(1, at3).copy_(x);
    seq.frames.select(1, at3 + 1).fill_(0.0f);
    seq.frames.select(1, at3 + 2).fill_(0.1f);
  }
  return seq;
}

TEST(Joins, TheCrossFadeKeepsEachSidesVelocityAtTheSeams) {
  // Two parallel straight motions 5 cm apart: what exists before the join, the chunk after it.
  const int64_t n = tasks::kJoinFrames;
  auto t = torch::arange(3 * n, torch::kDouble).unsqueeze(1) * 0.01;
  auto existing = t.narrow(0, 0, 2 * n), fresh = t.narrow(0, n, 2 * n) + 0.05;
  auto blended = tasks::cross_fade(existing.narrow(0, n, n), fresh.narrow(0, 0, n));
  EXPECT_NEAR(blended[0].item<double>(), existing[n].item<double>(), 1e-12);
  EXPECT_NEAR(blended[n - 1].item<double>(), fresh[n - 1].item<double>(), 1e-12);
  auto path = torch::cat({existing.narrow(0, 0, n), blended, fresh.narrow(0, n, n)}, 0);
  auto acc = (path.narrow(0, 2, 3 * n - 2) - 2 * path.narrow(0, 1, 3 * n - 2) + path.narrow(0, 0, 3 * n - 2)).abs();
  // At the seams (centres n and 2n) the velocity is continuous to well under the 0.05/n a linear
  // fade would add there; the largest change anywhere is the fade's own curvature, 5.77·0.05/(n−1)².
  EXPECT_LT(acc[n - 1].item<double>(), 0.05 / n / 20);
  EXPECT_LT(acc[2 * n - 1].item<double>(), 0.05 / n / 20);
  EXPECT_LT(acc.max().item<double>(), 6.0 * 0.05 / ((n - 1) * (n - 1)));
  EXPECT_THROW(tasks::cross_fade(existing, fresh.narrow(0, 0, n)), Error);
}

TEST(Joins, AKinkAtASeamIsTheJumpAndOneInsideAChunkIsNot) {
  const int64_t T = 200, j = 80;  // float32 frames: a straight line's second differences are ~1e-5
  auto smooth = tasks::measure_joins(straight_sequence(T, -1, 0), {j});
  EXPECT_EQ(smooth.joins, 1);
  EXPECT_NEAR(smooth.max_jump, 0.0, 1e-4);
  for (int64_t at : {j, j + tasks::kJoinFrames}) {  // both seams
    auto r = tasks::measure_joins(straight_sequence(T, at, 0.5f), {j});
    EXPECT_NEAR(r.max_jump, 0.5, 1e-4) << at;  // a change of 0.5 m/s within one frame
    EXPECT_NEAR(r.p99_inside, 0.0, 1e-4) << at;
  }
  auto inside = tasks::measure_joins(straight_sequence(T, 20, 0.5f), {j});
  EXPECT_NEAR(inside.max_jump, 0.0, 1e-4);
  auto in_fade = tasks::measure_joins(straight_sequence(T, j + 20, 0.5f), {j});
  EXPECT_NEAR(in_fade.max_jump, 0.0, 1e-4);
  EXPECT_NEAR(in_fade.p99_inside, 0.0, 1e-4);
}

TEST(HoiGptTasks, BadRequestsAreClearErrors) {
  const auto dir = temp_dir("requests");
  auto model = tiny_model(dir);
  T2HoiRequest r;
  r.text = "   ";
  EXPECT_NE(message_of([&] { model.generate(r); }).find("the prompt is empty"), std::string::npos);
  r.text = "Wave at the camera.";
  EXPECT_NE(message_of([&] { model.generate(r); }).find("names no known object"), std::string::npos);
  r.text = "Pick up the box.";
  r.seconds = 0.3;
  EXPECT_NE(message_of([&] { model.generate(r); }).find("shorter than the shortest"), std::string::npos);
  r.seconds = 500;
  EXPECT_NE(message_of([&] { model.generate(r); }).find("--seconds must lie in"), std::string::npos);
  r.seconds = 0;
  r.object = "spaceship";
  EXPECT_NE(message_of([&] { model.generate(r); }).find("not in the object library"), std::string::npos);
  // Guidance is for text -> HOI only.
  TaskOptions guided;
  guided.guidance = 2.0;
  auto s = task_sequence(model.tokenizer(), 40, 0.1);
  EXPECT_NE(message_of([&] { model.caption_codes({&s}, guided); }).find("--guidance applies to text -> HOI only"),
            std::string::npos);
  EXPECT_NE(message_of([&] { model.complete_codes(Task::kPredict, {&s}, guided); }).find("--guidance"),
            std::string::npos);
}

// ---- model folders --------------------------------------------------------------------------

TEST(HoiGptFolder, LoadsAndRefusesBrokenFolders) {
  const auto dir = temp_dir("folder");
  auto t = tiny_parts(dir);
  const auto model_dir = dir / "model";
  write_model_folder(t, model_dir);
  auto m = HoiGpt::load(model_dir.string());
  EXPECT_EQ(m.examples().vocab().hand_count, t.tok->config().model.hand_codes);
  EXPECT_EQ(fs::path(m.tokenizer_dir()), model_dir / "tokenizer");

  EXPECT_NE(message_of([&] { HoiGpt::load((dir / "nowhere").string()); }).find("does not exist"), std::string::npos);
  const auto cfg = (model_dir / "config.json").string();
  const auto good = hoi::read_file(cfg);
  hoi::write_file_atomic(cfg, "{ not json");
  EXPECT_NE(message_of([&] { HoiGpt::load(model_dir.string()); }).find("not valid JSON"), std::string::npos);
  hoi::write_file_atomic(cfg, R"({"format": "something-else"})");
  EXPECT_NE(message_of([&] { HoiGpt::load(model_dir.string()); }).find("not a hoigpt model config"), std::string::npos);
  // The folder's guidance scale is what a request that leaves it to the model gets.
  EXPECT_EQ(m.guidance(), 1.0);
  auto with_guidance = nlohmann::json::parse(good);
  with_guidance["guidance"] = "strong";
  hoi::write_file_atomic(cfg, with_guidance.dump());
  EXPECT_NE(message_of([&] { HoiGpt::load(model_dir.string()); }).find("\"guidance\" must be a number"),
            std::string::npos);
  with_guidance["guidance"] = 2.5;
  hoi::write_file_atomic(cfg, with_guidance.dump());
  auto guided = HoiGpt::load(model_dir.string());
  EXPECT_EQ(guided.guidance(), 2.5);
  TaskOptions by_model, explicit_scale, off;
  explicit_scale.guidance = 2.5;
  off.guidance = 1.0;
  const auto prompt = guided.text_prompt("The right hand picks up the box.", "box", 1.4, by_model);
  const auto a = guided.generate_codes(prompt, 7, by_model).front();
  EXPECT_TRUE(torch::equal(a, guided.generate_codes(prompt, 7, explicit_scale).front()));
  EXPECT_TRUE(torch::equal(m.generate_codes(prompt, 7, off).front(), m.generate_codes(prompt, 7, by_model).front()));
  // The folder's candidates per output: a whole number from 1.
  for (const auto bad : {nlohmann::json(0), nlohmann::json(2.5), nlohmann::json("many"), nlohmann::json(1000)}) {
    auto with_rerank = nlohmann::json::parse(good);
    with_rerank["rerank"] = bad;
    hoi::write_file_atomic(cfg, with_rerank.dump());
    EXPECT_NE(message_of([&] { HoiGpt::load(model_dir.string()); }).find("\"rerank\" must be a whole number"),
              std::string::npos)
        << bad;
  }
  hoi::write_file_atomic(cfg, good);
  // An LM whose text tokenizer holds other code counts than the tokenizer.
  auto other = tiny_text(dir / "other", t.tok->config().model.hand_codes / 2, t.tok->config().model.object_codes);
  other->save((model_dir / "lm").string());
  EXPECT_NE(message_of([&] { HoiGpt::load(model_dir.string()); }).find("pair the LM with the tokenizer"),
            std::string::npos);
}

TEST(HoiGptFolder, ExportWritesABfloat16FolderThatLoadsBack) {
  const auto dir = temp_dir("export");
  auto t = tiny_parts(dir);
  const auto model_dir = dir / "run";
  write_model_folder(t, model_dir,
                     {{"lm_start", (dir / "somewhere" / "start").string()}, {"stage", "instruct"}, {"steps", 7}});
  hoi::write_file_atomic((model_dir / "log.jsonl").string(), "{\"step\": 7}\n");

  const auto out = dir / "shipped";
  export_model(model_dir.string(), out.string(), torch::kBFloat16);
  auto weights = io::load_safetensors((out / "lm" / "model.safetensors").string());
  ASSERT_FALSE(weights.tensors.empty());
  for (const auto& [name, w] : weights.tensors) EXPECT_EQ(w.scalar_type(), torch::kBFloat16) << name;
  // The start is named by its folder, the run's keys and log kept, the tokenizer copied as is.
  auto config = hoi::read_json_file((out / "config.json").string());
  EXPECT_EQ(config["lm_start"], "start");
  EXPECT_EQ(config["steps"], 7);
  EXPECT_EQ(hoi::read_file((out / "log.jsonl").string()), hoi::read_file((model_dir / "log.jsonl").string()));
  EXPECT_EQ(hoi::read_file((out / "tokenizer" / "model.safetensors").string()),
            hoi::read_file((model_dir / "tokenizer" / "model.safetensors").string()));
  auto m = HoiGpt::load(out.string());
  EXPECT_EQ(m.examples().vocab().hand_count, t.tok->config().model.hand_codes);
  EXPECT_EQ(m.guidance(), 1.0);
  EXPECT_FALSE(fs::exists(dir / "shipped.partial"));
  // A guidance scale given to the export is the folder's.
  export_model(model_dir.string(), (dir / "guided").string(), torch::kBFloat16, 3.0, 4);
  EXPECT_EQ(HoiGpt::load((dir / "guided").string()).guidance(), 3.0);
  EXPECT_EQ(HoiGpt::load((dir / "guided").string()).rerank(), 4);
  EXPECT_EQ(m.rerank(), 1);
  // Never over an existing folder.
  EXPECT_NE(
      message_of([&] { export_model(model_dir.string(), out.string(), torch::kBFloat16); }).find("already exists"),
      std::string::npos);
}

// ---- a tiny model learns text <-> HOI pairs --------------------------------------------------

TEST(HoiGptTraining, ATinyModelLearnsPairsThroughBothStages) {
  const auto dir = temp_dir("learn");
  auto t = tiny_parts(dir);
  TaskCorpus corpus;
  corpus.tokenizer = (dir / "model" / "tokenizer").string();
  corpus.hand_codes = t.tok->config().model.hand_codes;
  corpus.object_codes = t.tok->config().model.object_codes;
  for (int i = 0; i < 3; ++i) corpus.sequences.push_back(task_sequence(*t.tok, 24 + 4 * i, 0.9 * i, i));
  const auto model_dir = (dir / "model").string();
  tokenizer::save_model_folder((dir / "tok").string(), t.tok->config(), t.tok->model());
  prepare_model_folder((dir / "pre").string(), (dir / "tok").string(), "tiny", corpus, 200, 0);
  LmTrainOptions o;
  o.stage = "pretrain";
  o.steps = 150;
  o.batch = 8;
  o.lr = 3e-3;
  o.warmup = 10;
  o.val_every = 1000;
  o.save_every = 1000;
  o.val_rprecision = 0;
  train_lm((dir / "pre").string(), corpus, corpus, o, false);
  prepare_model_folder(model_dir, (dir / "tok").string(), (dir / "pre").string(), corpus, 200, 0);
  o.stage = "instruct";
  o.steps = 400;
  o.mixture = Mixture::from_json_text(R"({"t2hoi": 1, "hoi2t": 1})", "test");
  auto r = train_lm(model_dir, corpus, corpus, o, false);
  EXPECT_LT(r.last_loss, 0.5);
  auto m = HoiGpt::load(model_dir);
  int reproduced = 0, captioned = 0;
  for (const auto& s : corpus.sequences) {
    TaskOptions g;
    auto codes = m.generate_codes(m.text_prompt(s.info.captions[0], "box", s.info.n_frames / 20.0, g), s.windows(), g);
    reproduced += torch::equal(codes[0], s.codes.to(torch::kLong));
    captioned += m.caption_codes({&s}, g)[0][0] == s.info.captions[0];
  }
  EXPECT_EQ(reproduced, 3);
  EXPECT_EQ(captioned, 3);
}

TEST(Scaling, TheExponentIsTheLogLogSlope) {
  using hoi::tasks::ScalingPoint;
  std::vector<ScalingPoint> p;
  for (double n : {64.0, 128.0, 256.0, 1024.0}) p.push_back({n, 0.1 * std::pow(n / 64.0, 1.5)});
  EXPECT_NEAR(hoi::tasks::growth_exponent(p), 1.5, 1e-9);
  // A constant cost has exponent 0; a quadratic one 2, whatever its constant.
  EXPECT_NEAR(hoi::tasks::growth_exponent({{10, 3.0}, {20, 3.0}}), 0.0, 1e-12);
  EXPECT_NEAR(hoi::tasks::growth_exponent({{10, 7.0}, {40, 112.0}}), 2.0, 1e-9);
  EXPECT_EQ(hoi::tasks::growth_exponent({{10, 1.0}}), 0.0);
}

TEST(Scaling, TableJsonAndPlotShowEveryStage) {
  hoi::tasks::ScalingResult r;
  r.threads = 1;
  r.stages.push_back({"tokenizer step", "frames", {{64, 0.5}, {128, 1.0}}, 1.0});
  r.stages.push_back({"LM step", "tokens", {{128, 0.2}, {1024, 3.2}}, 4.0 / 3.0});
  const std::string t = r.markdown();
  EXPECT_NE(t.find("| tokenizer step | 64 frames | 0.500 | 1.00 | 1.00 |"), std::string::npos) << t;
  EXPECT_NE(t.find("|  | 1024 tokens | 3.200 | 16.00 |  |"), std::string::npos) << t;
  const auto j = r.to_json();
  ASSERT_EQ(j["stages"].size(), 2u);
  EXPECT_EQ(j["stages"][1]["points"][1]["size"].get<double>(), 1024.0);
  const auto img = hoi::tasks::scaling_plot(r);
  EXPECT_EQ(img.width, 720);
  EXPECT_EQ(img.height, 440);
  // One size per stage has no growth to draw: a clear error, not an empty plot.
  hoi::tasks::ScalingResult one;
  one.stages.push_back({"LM step", "tokens", {{128, 0.2}}, 0});
  EXPECT_THROW(hoi::tasks::scaling_plot(one), hoi::Error);
}
