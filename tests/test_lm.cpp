// The T5 language model: position buckets worked out by hand, cached = uncached decoding, beam 1 =
// greedy, the HOI grammar under random logits, Hugging Face folders (save/load, shards, HF names),
// errors, and a tiny model that overfits a few pairs.
#include <gtest/gtest.h>

#include <torch/optim/adamw.h>
#include <torch/torch.h>
#include <nlohmann/json.hpp>
#include <set>

#include <filesystem>
#include <random>

#include "hoi/core/error.h"
#include "hoi/core/files.h"
#include "hoi/io/safetensors.h"
#include "hoi/lm/bench.h"
#include "hoi/lm/generate.h"
#include "hoi/lm/hf_checkpoint.h"
#include "hoi/lm/t5.h"
#include "hoi/lm/text_tokenizer.h"
#include "test_support.h"

namespace fs = std::filesystem;
using hoi::test_support::message_of;
using namespace hoi::lm;

namespace {

fs::path temp_dir(const std::string& name) {
  auto d = fs::temp_directory_path() / ("hoigpt_test_lm_" + name + "_" + std::to_string(::getpid()));
  fs::remove_all(d);
  fs::create_directories(d);
  return d;
}

T5Config tiny(bool tied = false, const std::string& ff = "gated-gelu") {
  auto c = t5_preset("tiny");
  c.tie_word_embeddings = tied;
  c.feed_forward_proj = ff;
  return c;
}

T5Model random_model(const T5Config& c, uint64_t seed) {
  T5Model m(c);
  m->reset_parameters(seed);
  m->eval();
  return m;
}

torch::Tensor logits_of(T5ModelImpl& m, std::vector<int64_t> enc, std::vector<int64_t> dec) {
  torch::NoGradGuard g;
  auto e = torch::tensor(enc, torch::kLong).unsqueeze(0);
  auto d = torch::tensor(dec, torch::kLong).unsqueeze(0);
  return m.forward(e, torch::ones_like(e), d);
}

std::vector<int64_t> bucket(const std::vector<int64_t>& rel, bool bidirectional) {
  auto b = relative_position_bucket(torch::tensor(rel, torch::kLong), bidirectional, 32, 128);
  return std::vector<int64_t>(b.data_ptr<int64_t>(), b.data_ptr<int64_t>() + b.numel());
}

}  // namespace

TEST(T5Buckets, BidirectionalByHand) {
  // 32 buckets split 16/16 by sign; 8 exact offsets each side, then log-spaced up to 128:
  // |8| -> 8, |16| -> 8 + floor(8 log2/log16) = 10, |20| -> 8 + floor(8 log2.5/log16) = 10,
  // |128| and beyond -> 15; positive offsets add 16.
  EXPECT_EQ(bucket({0, -1, 1, -7, 7, -8, -16, -20, -128, -1000, 20, 1000}, true),
            (std::vector<int64_t>{0, 1, 17, 7, 23, 8, 10, 10, 15, 15, 26, 31}));
}

TEST(T5Buckets, CausalByHand) {
  // Future offsets collapse to 0; 16 exact past offsets, then 16 + floor(16 log(n/16)/log 8).
  EXPECT_EQ(bucket({5, 0, -1, -15, -16, -32, -64, -127, -128, -5000}, false),
            (std::vector<int64_t>{0, 0, 1, 15, 16, 21, 26, 31, 31, 31}));
}

TEST(T5Model, DecoderIsCausal) {
  auto m = random_model(tiny(), 1);
  auto a = logits_of(*m, {5, 6, 7}, {0, 10, 11, 12});
  auto b = logits_of(*m, {5, 6, 7}, {0, 10, 40, 41});
  EXPECT_TRUE(torch::allclose(a.narrow(1, 0, 2), b.narrow(1, 0, 2), 1e-5, 1e-5));
  EXPECT_FALSE(torch::allclose(a.narrow(1, 2, 2), b.narrow(1, 2, 2), 1e-3, 1e-3));
}

TEST(T5Model, PaddingDoesNotChangeTheAnswer) {
  auto m = random_model(tiny(), 2);
  torch::NoGradGuard g;
  auto alone = logits_of(*m, {5, 6, 7}, {0, 9});
  auto ids = torch::tensor({5, 6, 7, 0, 0}, torch::kLong).unsqueeze(0);
  auto mask = torch::tensor({1, 1, 1, 0, 0}, torch::kLong).unsqueeze(0);
  auto padded = m->forward(ids, mask, torch::tensor({0, 9}, torch::kLong).unsqueeze(0));
  EXPECT_TRUE(torch::allclose(alone, padded, 1e-5, 1e-5));
}

TEST(T5Decode, CachedEqualsUncachedGreedy) {
  auto m = random_model(tiny(), 3);
  GenerationOptions o;
  o.max_new_tokens = 24;
  o.min_new_tokens = 24;  // long enough to exercise the cache at many lengths
  std::vector<std::vector<int64_t>> in = {{4, 5, 6, 7, 8}, {9, 10}};
  auto cached = generate(*m, in, o);
  o.use_cache = false;
  auto plain = generate(*m, in, o);
  ASSERT_EQ(cached.size(), 2u);
  for (size_t i = 0; i < in.size(); ++i) {
    EXPECT_EQ(cached[i][0].ids.size(), 24u);
    EXPECT_EQ(cached[i][0].ids, plain[i][0].ids) << "input " << i;
  }
  EXPECT_NE(cached[0][0].ids, cached[1][0].ids);
}

// One and two rows go through matrix-vector products, more through GEMM: the same numbers, and two
// rows that autograd records take the GEMM (which it differentiates in one node).
TEST(T5Dense, FewRowsMatchLinear) {
  torch::manual_seed(5);
  const auto w = torch::randn({37, 19});
  for (const auto& shape : std::vector<std::vector<int64_t>>{{19}, {1, 19}, {2, 19}, {1, 2, 19}, {2, 1, 19}, {3, 19}}) {
    const auto x = torch::randn(shape);
    const auto y = dense(x, w);
    EXPECT_EQ(y.sizes().vec().back(), 37);
    EXPECT_EQ(y.dim(), x.dim());
    EXPECT_LT((y - at::linear(x, w)).abs().max().item<float>(), 1e-5f) << x.sizes();
  }
  auto wg = w.clone().requires_grad_(true);
  dense(torch::randn({2, 19}), wg).sum().backward();
  ASSERT_TRUE(wg.grad().defined());
  EXPECT_GT(wg.grad().abs().sum().item<float>(), 0.f);
}

// Two prompts decoded together (two-row steps) give what each gives alone (one-row steps).
TEST(T5Decode, TwoRowsTogetherEqualEachAlone) {
  auto m = random_model(tiny(), 4);
  GenerationOptions o;
  o.max_new_tokens = 16;
  o.min_new_tokens = 16;
  const std::vector<std::vector<int64_t>> in = {{4, 5, 6, 7, 8}, {9, 10, 11, 12, 13}};
  const auto both = generate(*m, in, o);
  for (size_t i = 0; i < in.size(); ++i) EXPECT_EQ(both[i][0].ids, generate(*m, {in[i]}, o)[0][0].ids) << "input " << i;
}

// The cache's logits, one position at a time, are the full forward's at every position: past the
// cache buffers' first growth, with a padded memory row, and after the rows are reordered (beams).
TEST(T5Decode, CachedStepLogitsMatchTheFullForward) {
  torch::NoGradGuard no_grad;
  auto m = random_model(tiny(), 5);
  auto ids = torch::tensor({{4, 5, 6, 7, 8}, {9, 10, 0, 0, 0}, {11, 12, 13, 0, 0}}, torch::kLong);
  auto mask = (ids != 0).to(torch::kLong);
  auto memory = m->encode(ids, mask);
  const int64_t steps = 150;  // the self-attention buffers grow at 64 and 128 positions
  auto dec = torch::randint(3, m->config().vocab_size, {3, steps}, torch::kLong);
  auto full = m->decode(dec, memory, mask);  // [3, steps, V]
  auto cache = m->new_cache();
  double worst = 0;
  for (int64_t t = 0; t < steps; ++t) {
    auto step = m->decode(dec.narrow(1, t, 1), memory, mask, &cache);
    worst = std::max(worst, (step.squeeze(1) - full.select(1, t)).abs().max().item<double>());
  }
  EXPECT_LT(worst, 1e-4);
  // Reordered rows continue from their own prefixes.
  const auto rows = torch::tensor({2, 0, 0}, torch::kLong);
  cache.select_rows(rows);
  auto more = torch::randint(3, m->config().vocab_size, {3, 20}, torch::kLong);
  auto prefix = torch::cat({dec.index_select(0, rows), more}, 1);
  auto full2 = m->decode(prefix, memory.index_select(0, rows), mask.index_select(0, rows));
  worst = 0;
  for (int64_t t = 0; t < 20; ++t) {
    auto step = m->decode(more.narrow(1, t, 1), memory.index_select(0, rows), mask.index_select(0, rows), &cache);
    worst = std::max(worst, (step.squeeze(1) - full2.select(1, steps + t)).abs().max().item<double>());
  }
  EXPECT_LT(worst, 1e-4);
}

TEST(T5Decode, BeamOneEqualsGreedyAndBeamsRankBest) {
  auto m = random_model(tiny(), 4);
  GenerationOptions o;
  o.max_new_tokens = 16;
  std::vector<std::vector<int64_t>> in = {{4, 5, 6}, {7, 8, 9, 10, 11}, {12}};
  auto greedy = generate(*m, in, o);
  auto beam1 = beam_search(*m, in, o);  // the beam search code path with one beam
  for (size_t i = 0; i < in.size(); ++i) EXPECT_EQ(greedy[i][0].ids, beam1[i][0].ids) << "input " << i;
  o.min_new_tokens = 9;  // with a forbidden early eos too
  greedy = generate(*m, in, o);
  beam1 = beam_search(*m, in, o);
  for (size_t i = 0; i < in.size(); ++i) EXPECT_EQ(greedy[i][0].ids, beam1[i][0].ids) << "input " << i;

  o.num_beams = 4;
  o.num_return_sequences = 3;
  auto beams = generate(*m, in, o);
  for (auto& per : beams) {
    ASSERT_EQ(per.size(), 3u);
    EXPECT_GE(per[0].score, per[1].score);
    EXPECT_GE(per[1].score, per[2].score);
    EXPECT_NE(per[0].ids, per[1].ids);
  }
  o.use_cache = false;  // cached and uncached beam search agree
  auto beams_plain = generate(*m, in, o);
  for (size_t i = 0; i < in.size(); ++i)
    for (size_t k = 0; k < 3; ++k) EXPECT_EQ(beams[i][k].ids, beams_plain[i][k].ids);
}

TEST(T5Decode, SamplingIsSeededAndRespectsTopK) {
  auto m = random_model(tiny(), 5);
  GenerationOptions o;
  o.max_new_tokens = 12;
  o.min_new_tokens = 12;
  o.do_sample = true;
  o.top_k = 1;  // top-1 sampling is greedy
  auto greedy_like = generate(*m, {{4, 5, 6}}, o);
  GenerationOptions g;
  g.max_new_tokens = g.min_new_tokens = 12;
  EXPECT_EQ(greedy_like[0][0].ids, generate(*m, {{4, 5, 6}}, g)[0][0].ids);
  o.top_k = 0;
  o.temperature = 5.0;
  o.num_return_sequences = 3;
  o.seed = 7;
  auto a = generate(*m, {{4, 5, 6}}, o);
  auto b = generate(*m, {{4, 5, 6}}, o);
  ASSERT_EQ(a[0].size(), 3u);
  for (size_t k = 0; k < 3; ++k) EXPECT_EQ(a[0][k].ids, b[0][k].ids);
  EXPECT_NE(a[0][0].ids, a[0][1].ids);  // hot sampling over 128 tokens: distinct draws
}

// Classifier-free guidance: scale 0 is decoding from the unconditional prompt alone, scale 1 is
// plain decoding, and at any scale every greedy token is the argmax of log p_u + s (log p - log p_u)
// recomputed from two independent forward passes; cached and uncached guided decoding agree.
TEST(T5Decode, GuidanceMixesTheTwoPromptsLogProbabilities) {
  auto m = random_model(tiny(), 6);
  const std::vector<int64_t> cond = {4, 5, 6, 7}, uncond = {1};
  GenerationOptions plain;
  plain.max_new_tokens = plain.min_new_tokens = 10;
  GenerationOptions o = plain;
  o.unconditional = uncond;
  o.guidance = 0.0;
  EXPECT_EQ(generate(*m, {cond}, o)[0][0].ids, generate(*m, {uncond}, plain)[0][0].ids);
  o.guidance = 1.0;
  EXPECT_EQ(generate(*m, {cond}, o)[0][0].ids, generate(*m, {cond}, plain)[0][0].ids);
  o.guidance = 3.0;
  auto guided = generate(*m, {cond, {9, 10}}, o);
  EXPECT_NE(guided[0][0].ids, generate(*m, {cond}, plain)[0][0].ids);  // a random model: the scale shows
  std::vector<int64_t> dec = {0};
  for (int64_t tok : guided[0][0].ids) {
    auto c = torch::log_softmax(logits_of(*m, cond, dec).select(1, -1), -1);
    auto u = torch::log_softmax(logits_of(*m, uncond, dec).select(1, -1), -1);
    EXPECT_EQ((u + 3.0 * (c - u)).argmax(-1).item<int64_t>(), tok) << "step " << dec.size();
    dec.push_back(tok);
  }
  o.use_cache = false;
  auto uncached = generate(*m, {cond, {9, 10}}, o);
  for (size_t i = 0; i < 2; ++i) EXPECT_EQ(uncached[i][0].ids, guided[i][0].ids) << "input " << i;
  // Sampled rows are guided too: top-1 sampling is the guided greedy answer.
  o.use_cache = true;
  o.do_sample = true;
  o.top_k = 1;
  o.num_return_sequences = 2;
  auto sampled = generate(*m, {cond}, o);
  for (const auto& g : sampled[0]) EXPECT_EQ(g.ids, guided[0][0].ids);
}

namespace {
HoiVocab toy_vocab() {
  HoiVocab v;
  v.eos = 1;
  v.open = 100;
  v.close = 101;
  v.mask = 102;
  v.hand_first = 103;
  v.hand_count = 12;
  v.object_first = 115;
  v.object_count = 8;
  return v;
}
}  // namespace

TEST(HoiGrammar, ValidatorCatchesEveryKindOfError) {
  auto v = toy_vocab();
  const auto F = HoiMode::kFree, H = HoiMode::kHoiOnly;
  EXPECT_EQ(hoi_stream_error({100, 103, 104, 115, 101}, v, H, true), "");
  EXPECT_EQ(hoi_stream_error({5, 6, 100, 103, 104, 115, 105, 106, 116, 101, 7}, v, F, true), "");
  EXPECT_NE(hoi_stream_error({100, 103, 115, 104, 101}, v, H, true), "");       // object in a hand slot
  EXPECT_NE(hoi_stream_error({100, 103, 104, 104, 101}, v, H, true), "");       // hand in the object slot
  EXPECT_NE(hoi_stream_error({100, 103, 104, 101}, v, H, true), "");            // partial window
  EXPECT_NE(hoi_stream_error({100, 101}, v, H, true), "");                      // empty stream
  EXPECT_NE(hoi_stream_error({103, 104, 115}, v, F, true), "");                 // codes outside
  EXPECT_NE(hoi_stream_error({100, 103, 104, 115}, v, H, true), "");            // not closed
  EXPECT_EQ(hoi_stream_error({100, 103, 104, 115}, v, H, false), "");           // ... fine when cut
  EXPECT_NE(hoi_stream_error({5, 100, 103, 104, 115, 101}, v, H, true), "");    // text in HOI-only
  EXPECT_NE(hoi_stream_error({100, 103, 104, 115, 101, 100}, v, H, true), "");  // second stream
}

TEST(HoiGrammar, RandomLogitsNeverBreakTheStream) {
  auto v = toy_vocab();
  const int64_t V = 128;
  std::mt19937_64 rng(11);
  for (auto mode : {HoiMode::kFree, HoiMode::kHoiOnly}) {
    for (int trial = 0; trial < 60; ++trial) {
      const int max_new = 4 + trial % 17;
      HoiGrammar g(v, V, mode, max_new);
      std::vector<int64_t> prefix;
      bool finished = false;
      torch::manual_seed(trial);
      for (int t = 0; t < max_new; ++t) {
        auto scores = torch::randn({1, V}) * 3.0;
        scores[0][v.eos] = (trial % 3 == 0) ? -2.0 : 0.5;  // vary how eager eos is
        g.apply({prefix}, scores);
        ASSERT_TRUE(std::isfinite(scores.max().item<float>())) << "no token allowed";
        const int64_t pick = scores.argmax(-1).item<int64_t>();
        if (pick == v.eos) {
          finished = true;
          break;
        }
        prefix.push_back(pick);
      }
      EXPECT_EQ(hoi_stream_error(prefix, v, mode, finished), "") << "trial " << trial;
      if (mode == HoiMode::kHoiOnly && max_new >= 6)
        EXPECT_EQ(hoi_stream_error(prefix, v, mode, true), "") << "trial " << trial;
    }
  }
}

TEST(HoiGrammar, ConstrainedGenerationFromARandomModel) {
  auto v = toy_vocab();
  auto m = random_model(tiny(), 8);
  GenerationOptions o;
  o.max_new_tokens = 20;
  HoiGrammar g(v, m->config().vocab_size, HoiMode::kHoiOnly, o.max_new_tokens);
  auto out = generate(*m, {{4, 5, 6}, {7, 8}}, o, {&g});
  for (auto& per : out) {
    EXPECT_EQ(hoi_stream_error(per[0].ids, v, HoiMode::kHoiOnly, true), "");
    EXPECT_TRUE(per[0].finished);
  }
  o.num_beams = 3;
  auto beams = generate(*m, {{4, 5, 6}}, o, {&g});
  EXPECT_EQ(hoi_stream_error(beams[0][0].ids, v, HoiMode::kHoiOnly, true), "");
}

// Hand-made prefixes: exactly the tokens that would complete an n-gram already generated are
// banned; and a random model's greedy output under the processor never repeats a trigram.
TEST(NoRepeatNGram, BansTheTokensThatRepeatAnNGram) {
  auto banned = [](int n, std::vector<int64_t> prefix) {
    auto scores = torch::zeros({1, 10});
    NoRepeatNGram(n).apply({prefix}, scores);
    std::vector<int64_t> out;
    for (int64_t t = 0; t < 10; ++t)
      if (std::isinf(scores[0][t].item<float>())) out.push_back(t);
    return out;
  };
  EXPECT_EQ(banned(3, {5, 6, 7, 5, 6}), (std::vector<int64_t>{7}));
  EXPECT_EQ(banned(3, {5, 6, 7, 5, 8}), (std::vector<int64_t>{}));
  EXPECT_EQ(banned(2, {5, 6, 5, 8, 5}), (std::vector<int64_t>{6, 8}));
  EXPECT_EQ(banned(1, {2, 4, 4}), (std::vector<int64_t>{2, 4}));
  EXPECT_EQ(banned(3, {9, 9}), (std::vector<int64_t>{}));
  EXPECT_EQ(banned(3, {9, 9, 9}), (std::vector<int64_t>{9}));
  EXPECT_THROW(NoRepeatNGram(0), hoi::Error);
  auto m = random_model(tiny(), 8);
  GenerationOptions o;
  o.max_new_tokens = 40;
  NoRepeatNGram three(3);
  auto out = generate(*m, {{4, 5, 6}, {7, 8}}, o, {&three});
  for (auto& per : out) {
    std::set<std::vector<int64_t>> seen;
    const auto& ids = per[0].ids;
    for (size_t i = 0; i + 3 <= ids.size(); ++i)
      EXPECT_TRUE(seen.insert({ids[i], ids[i + 1], ids[i + 2]}).second) << "trigram repeated at " << i;
  }
}

TEST(T5Checkpoint, SaveLoadGivesIdenticalLogits) {
  auto dir = temp_dir("saveload");
  for (bool tied : {false, true}) {
    auto m = random_model(tiny(tied, tied ? "relu" : "gated-gelu"), 9);
    save_t5(*m, (dir / "one").string());
    save_t5(*m, (dir / "sharded").string(), 20000);
    EXPECT_TRUE(fs::exists(dir / "sharded" / "model.safetensors.index.json"));
    EXPECT_FALSE(fs::exists(dir / "sharded" / "model.safetensors"));
    auto ref = logits_of(*m, {3, 4, 5, 6}, {0, 7, 8});
    for (auto sub : {"one", "sharded"}) {
      auto back = load_t5((dir / sub).string());
      EXPECT_TRUE(torch::equal(ref, logits_of(*back, {3, 4, 5, 6}, {0, 7, 8}))) << sub << " tied " << tied;
    }
    auto j = nlohmann::json::parse(hoi::read_file((dir / "one" / "config.json").string()));
    EXPECT_EQ(j["model_type"], "t5");
    EXPECT_EQ(j["tie_word_embeddings"], tied);
    auto st = hoi::io::load_safetensors((dir / "one" / "model.safetensors").string());
    EXPECT_EQ(st.metadata["format"], "pt");
    EXPECT_TRUE(st.has("encoder.block.0.layer.0.SelfAttention.relative_attention_bias.weight"));
    EXPECT_FALSE(st.has("encoder.block.1.layer.0.SelfAttention.relative_attention_bias.weight"));
    EXPECT_TRUE(st.has("decoder.block.1.layer.1.EncDecAttention.k.weight"));
    EXPECT_EQ(st.has("lm_head.weight"), !tied);
  }
  fs::remove_all(dir);
}

TEST(T5Checkpoint, HuggingFaceStyleFolderLoads) {
  // A folder as transformers writes it: its own config keys (no num_decoder_layers, extra keys),
  // the embedding stored three times (shared + both stacks' embed_tokens).
  auto dir = temp_dir("hf");
  auto m = random_model(tiny(), 10);
  auto tensors = t5_state_dict(*m);
  tensors["encoder.embed_tokens.weight"] = tensors["shared.weight"];
  tensors["decoder.embed_tokens.weight"] = tensors["shared.weight"];
  hoi::io::save_safetensors((dir / "model.safetensors").string(), tensors, {{"format", "pt"}});
  const auto c = m->config();
  nlohmann::json j = {{"_name_or_path", "toy"},
                      {"architectures", {"T5ForConditionalGeneration"}},
                      {"d_ff", c.d_ff},
                      {"d_kv", c.d_kv},
                      {"d_model", c.d_model},
                      {"decoder_start_token_id", 0},
                      {"dense_act_fn", "gelu_new"},
                      {"dropout_rate", 0.1},
                      {"eos_token_id", 1},
                      {"feed_forward_proj", "gated-gelu"},
                      {"initializer_factor", 1.0},
                      {"is_encoder_decoder", true},
                      {"is_gated_act", true},
                      {"layer_norm_epsilon", 1e-6},
                      {"model_type", "t5"},
                      {"n_positions", 512},
                      {"num_heads", c.num_heads},
                      {"num_layers", c.num_layers},
                      {"output_past", true},
                      {"pad_token_id", 0},
                      {"relative_attention_max_distance", 128},
                      {"relative_attention_num_buckets", 32},
                      {"tie_word_embeddings", false},
                      {"torch_dtype", "float32"},
                      {"transformers_version", "4.27.0"},
                      {"use_cache", true},
                      {"vocab_size", c.vocab_size}};
  hoi::write_file_atomic((dir / "config.json").string(), j.dump());
  auto back = load_t5(dir.string());
  EXPECT_EQ(back->config().num_decoder_layers, c.num_layers);
  EXPECT_TRUE(torch::equal(logits_of(*m, {3, 9, 27}, {0, 5}), logits_of(*back, {3, 9, 27}, {0, 5})));
  // bfloat16 weights load too
  auto bf = load_t5(dir.string(), torch::kCPU, torch::kBFloat16);
  EXPECT_EQ(bf->shared->weight.scalar_type(), torch::kBFloat16);
  EXPECT_TRUE(torch::allclose(logits_of(*m, {3, 9, 27}, {0, 5}), logits_of(*bf, {3, 9, 27}, {0, 5}), 0.1, 0.5));
  fs::remove_all(dir);
}

TEST(T5Checkpoint, BadFoldersAreClearErrors) {
  auto dir = temp_dir("bad");
  EXPECT_NE(message_of([&] { load_t5((dir / "nothing").string()); }).find("config.json is missing"), std::string::npos);
  auto m = random_model(tiny(), 11);
  save_t5(*m, dir.string());
  auto cfg = nlohmann::json::parse(hoi::read_file((dir / "config.json").string()));
  // wrong width: every tensor mismatches; the message names the tensor and the file
  auto wide = cfg;
  wide["d_ff"] = 96;
  hoi::write_file_atomic((dir / "config.json").string(), wide.dump());
  EXPECT_NE(message_of([&] { load_t5(dir.string()); }).find("DenseReluDense"), std::string::npos);
  auto missing = cfg;
  missing.erase("d_model");
  hoi::write_file_atomic((dir / "config.json").string(), missing.dump());
  EXPECT_NE(message_of([&] { load_t5(dir.string()); }).find("'d_model' is missing"), std::string::npos);
  hoi::write_file_atomic((dir / "config.json").string(), cfg.dump());
  auto bytes = hoi::read_file((dir / "model.safetensors").string());
  hoi::write_file_atomic((dir / "model.safetensors").string(), bytes.substr(0, bytes.size() / 2));
  EXPECT_NE(message_of([&] { load_t5(dir.string()); }).find("model.safetensors"), std::string::npos);
  // A shard index may not name a file outside the folder (a real one beside it, here).
  fs::rename(dir / "model.safetensors", dir.parent_path() / (dir.filename().string() + "_outside.safetensors"));
  const nlohmann::json index = {{"weight_map", {{"shared.weight", "../" + dir.filename().string() + "_outside.safetensors"}}}};
  hoi::write_file_atomic((dir / "model.safetensors.index.json").string(), index.dump());
  EXPECT_NE(message_of([&] { load_t5(dir.string()); }).find("a shard's name holds no path"), std::string::npos);
  fs::remove(dir.parent_path() / (dir.filename().string() + "_outside.safetensors"));
  fs::remove_all(dir);
}

TEST(T5Decode, BadInputsAreClearErrors) {
  auto m = random_model(tiny(), 12);
  GenerationOptions o;
  EXPECT_NE(message_of([&] { generate(*m, {{}}, o); }).find("empty"), std::string::npos);
  EXPECT_NE(message_of([&] { generate(*m, {{4, 999}}, o); }).find("999"), std::string::npos);
  o.num_return_sequences = 2;
  EXPECT_NE(message_of([&] { generate(*m, {{4}}, o); }).find("--num-return-sequences"), std::string::npos);
  o.num_return_sequences = 1;
  o.guidance = 2.0;  // guidance without the unconditional prompt, or with beams
  EXPECT_NE(message_of([&] { generate(*m, {{4}}, o); }).find("--null-prompt-prob"), std::string::npos);
  o.unconditional = {1};
  o.num_beams = 2;
  EXPECT_NE(message_of([&] { generate(*m, {{4}}, o); }).find("--guidance"), std::string::npos);
  o.num_beams = 1;
  o.guidance = std::nan("");
  EXPECT_NE(message_of([&] { generate(*m, {{4}}, o); }).find("--guidance"), std::string::npos);
}

// The floor of `lm bench` multiplies by exactly the matrices a cached step reads: per decoder
// layer q, k, v, o, the cross-attention's q and o and the feed-forward's two or three, then the
// output projection (the shared embedding when tied); never the encoder or the memory's k and v.
TEST(LmBench, DecodeStepWeightsAreTheMatricesOfOneCachedStep) {
  for (bool tied : {false, true})
    for (const std::string ff : {"gated-gelu", "relu"}) {
      const auto c = tiny(tied, ff);
      auto m = random_model(c, 1);
      const auto w = decode_step_weights(*m);
      const int64_t per_layer = 4 + 2 + (c.gated() ? 3 : 2);
      ASSERT_EQ(static_cast<int64_t>(w.size()), c.num_decoder_layers * per_layer + 1) << ff << " tied " << tied;
      const int64_t d = c.d_model, inner = c.inner_dim();
      int64_t numel = 0;
      for (const auto& x : w) numel += x.numel();
      EXPECT_EQ(numel, c.num_decoder_layers * (6 * d * inner + (c.gated() ? 3 : 2) * d * c.d_ff) + c.vocab_size * d);
      const auto& q = m->decoder->block[0]->as<T5Block>()->self_attention->SelfAttention->q->weight;
      EXPECT_EQ(w.front().data_ptr(), q.data_ptr());
      EXPECT_EQ(w.back().data_ptr(), (tied ? m->shared->weight : m->lm_head->weight).data_ptr());
      EXPECT_GT(decode_step_products_per_s(w, 1, 0.01), 0);
      EXPECT_GT(decode_step_products_per_s(w, 3, 0.01), 0);
    }
}

TEST(T5Model, ResizeKeepsOldTokens) {
  auto m = random_model(tiny(), 13);
  auto before = logits_of(*m, {3, 4}, {0, 5});
  m->resize_vocab(160);
  auto after = logits_of(*m, {3, 4}, {0, 5});
  EXPECT_EQ(after.size(-1), 160);
  EXPECT_TRUE(torch::allclose(before, after.narrow(-1, 0, 128), 1e-6, 1e-6));
  EXPECT_TRUE(torch::allclose(m->shared->weight[150], m->shared->weight.narrow(0, 0, 128).mean(0), 1e-6, 1e-6));
}

TEST(T5Train, TinyModelOverfitsAFewPairs) {
  auto c = tiny();
  c.dropout_rate = 0.0;
  auto m = random_model(c, 14);
  m->train();
  std::vector<std::vector<int64_t>> src = {{10, 11, 12, 1}, {20, 21, 1}, {30, 31, 32, 33, 1}, {40, 1}};
  std::vector<std::vector<int64_t>> tgt = {{50, 51, 1}, {60, 61, 62, 1}, {70, 1}, {80, 81, 82, 83, 1}};
  auto pad = [](const std::vector<std::vector<int64_t>>& rows, int64_t fill) {
    size_t n = 0;
    for (auto& r : rows) n = std::max(n, r.size());
    auto t = torch::full({static_cast<int64_t>(rows.size()), static_cast<int64_t>(n)}, fill, torch::kLong);
    for (size_t i = 0; i < rows.size(); ++i)
      for (size_t j = 0; j < rows[i].size(); ++j) t[i][j] = rows[i][j];
    return t;
  };
  auto ids = pad(src, 0);
  auto mask = (ids != 0).to(torch::kLong);
  auto labels = pad(tgt, -100);
  torch::optim::AdamW opt(m->parameters(), torch::optim::AdamWOptions(1e-2).weight_decay(0));
  double first = 0, last = 0;
  for (int step = 0; step < 150; ++step) {
    opt.zero_grad();
    auto loss = m->loss(ids, mask, labels);
    loss.backward();
    opt.step();
    if (step == 0) first = loss.item<double>();
    last = loss.item<double>();
  }
  EXPECT_LT(last, 0.05 * first);
  GenerationOptions o;
  o.max_new_tokens = 8;
  auto out = generate(*m, src, o);
  for (size_t i = 0; i < src.size(); ++i) {
    std::vector<int64_t> want(tgt[i].begin(), tgt[i].end() - 1);
    EXPECT_EQ(out[i][0].ids, want) << "pair " << i;
    EXPECT_TRUE(out[i][0].finished);
  }
}

TEST(T5Train, TinyModelOverfitsTextPairsThroughTheTokenizer) {
  // End to end: our SentencePiece model, T5 ids plus HOI tokens, a tiny T5 trained on three
  // (instruction, answer) pairs, greedy decoding under the HOI grammar, text back out.
  auto dir = temp_dir("textpairs");
  std::string lines;
  const char* words[] = {"pick",   "up",   "the",  "mug",   "rotate", "bottle", "open", "laptop", "describe",
                         "motion", "hand", "left", "right", "lifts",  "it",     "and",  "puts",   "down"};
  for (int i = 0; i < 300; ++i) {
    for (int w = 0; w < 6; ++w) lines += std::string(words[(i * 7 + w * 5) % 18]) + (w < 5 ? " " : "\n");
  }
  hoi::write_file_atomic((dir / "text.txt").string(), lines);
  train_sentencepiece((dir / "text.txt").string(), 40, (dir / "tok").string(), 8, 1);
  auto tok = TextTokenizer::load((dir / "tok").string());
  tok.add_tokens(TextTokenizer::hoi_tokens(8, 8));
  auto c = tiny();
  c.vocab_size = tok.size();
  c.dropout_rate = 0.0;
  auto m = random_model(c, 15);
  const std::vector<std::pair<std::string, std::string>> pairs = {
      {"pick up the mug", "<hoi> <hand_1> <hand_2> <obj_3> <hand_4> <hand_5> <obj_6> </hoi>"},
      {"rotate the bottle", "<hoi> <hand_7> <hand_0> <obj_1> </hoi>"},
      {"describe the motion <hoi> <hand_3> <hand_3> <obj_2> </hoi>", "the left hand lifts it and puts it down"}};
  std::vector<std::vector<int64_t>> src, tgt;
  for (auto& [a, b] : pairs) {
    src.push_back(tok.encode(a));
    tgt.push_back(tok.encode(b));
  }
  size_t ls = 0, lt = 0;
  for (size_t i = 0; i < pairs.size(); ++i) ls = std::max(ls, src[i].size()), lt = std::max(lt, tgt[i].size());
  auto ids = torch::zeros({3, static_cast<int64_t>(ls)}, torch::kLong);
  auto labels = torch::full({3, static_cast<int64_t>(lt)}, -100, torch::kLong);
  for (size_t i = 0; i < 3; ++i) {
    for (size_t j = 0; j < src[i].size(); ++j) ids[i][j] = src[i][j];
    for (size_t j = 0; j < tgt[i].size(); ++j) labels[i][j] = tgt[i][j];
  }
  auto mask = (ids != 0).to(torch::kLong);
  m->train();
  torch::optim::AdamW opt(m->parameters(), torch::optim::AdamWOptions(1e-2).weight_decay(0));
  for (int step = 0; step < 200; ++step) {
    opt.zero_grad();
    auto loss = m->loss(ids, mask, labels);
    loss.backward();
    opt.step();
  }
  auto vocab = HoiVocab::lookup([&](const std::string& t) { return tok.token_id(t); }, tok.eos_id());
  GenerationOptions o;
  o.max_new_tokens = 24;
  HoiGrammar grammar(vocab, c.vocab_size, HoiMode::kFree, o.max_new_tokens);
  auto out = generate(*m, src, o, {&grammar});
  for (size_t i = 0; i < pairs.size(); ++i) {
    EXPECT_EQ(tok.decode(out[i][0].ids), pairs[i].second) << "pair " << i;
    EXPECT_EQ(hoi_stream_error(out[i][0].ids, vocab, HoiMode::kFree, true), "");
  }
  fs::remove_all(dir);
}
