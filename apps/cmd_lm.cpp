// `hoigpt lm …`: the T5 language model — init (random weights in the Hugging Face layout), forward
// (logits of given ids), generate (text or ids in, decoding flags), bench; train-spm / tokenize /
// detokenize come from cmd_lm_text.cpp.
#include <torch/utils.h>
#include <CLI/CLI.hpp>
#include <nlohmann/json.hpp>

#include <cmath>
#include <filesystem>
#include <iomanip>
#include <iostream>
#include <sstream>

#include "apps/cli.h"
#include "apps/cmd_lm.h"
#include "hoi/core/error.h"
#include "hoi/lm/bench.h"
#include "hoi/lm/generate.h"
#include "hoi/lm/hf_checkpoint.h"
#include "hoi/lm/text_tokenizer.h"

namespace hoi::cli {
namespace {

namespace fs = std::filesystem;

std::vector<int64_t> parse_ids(const std::string& text, const std::string& flag) {
  return parse_numbers(text, flag, "1,2,3");
}

torch::Device device_of(const GlobalOptions& g) {
  return g.device == "cuda" ? torch::Device(torch::kCUDA) : torch::Device(torch::kCPU);
}

torch::ScalarType dtype_of(const std::string& name) {
  if (name == "float32") return torch::kFloat;
  if (name == "bfloat16") return torch::kBFloat16;
  throw Error("--dtype '" + name + "': use float32 or bfloat16");
}

bool has_tokenizer(const std::string& dir) { return fs::exists(fs::path(dir) / "spiece.model"); }

// ---- init -----------------------------------------------------------------------------------

struct InitArgs {
  std::string preset = "tiny", out, tokenizer, hoi_codes;
  int64_t vocab = 0;
  double shard_mb = 0;
};

int run_init(const InitArgs& a, const GlobalOptions& g) {
  check(std::isfinite(a.shard_mb) && a.shard_mb >= 0 && a.shard_mb <= 1024 * 1024,
        "--shard-mb " + std::to_string(a.shard_mb) + " must be a number of MiB from 0 (one file) to 1048576");
  auto config = lm::t5_preset(a.preset);
  if (a.vocab > 0) config.vocab_size = a.vocab;
  std::optional<lm::TextTokenizer> tok;
  if (!a.tokenizer.empty()) {
    tok = load_tokenizer(a.tokenizer, a.hoi_codes);
    check(a.vocab == 0 || a.vocab >= tok->size(), "--vocab " + std::to_string(a.vocab) +
                                                      " is smaller than the tokenizer's " +
                                                      std::to_string(tok->size()) + " tokens");
    if (a.vocab == 0) config.vocab_size = tok->size();
  } else {
    check(a.hoi_codes.empty(), "--hoi-codes needs --tokenizer DIR (the tokens are added to a text tokenizer)");
  }
  lm::T5Model model(config);
  model->reset_parameters(g.seed);
  lm::save_t5(*model, a.out, static_cast<int64_t>(a.shard_mb * 1024 * 1024));
  if (tok) tok->save(a.out);
  int64_t params = 0;
  for (auto& p : model->parameters()) params += p.numel();
  std::cout << "lm init: " << a.preset << " (" << params << " parameters, vocabulary " << config.vocab_size << ") -> "
            << a.out << (tok ? " with its text tokenizer" : "") << "\n";
  return 0;
}

// ---- add-hoi-tokens -------------------------------------------------------------------------

struct AddTokensArgs {
  std::string model, out, hoi_codes = "512,512";
};

// A pretrained folder (e.g. google/flan-t5-base) plus the HOI tokens: the tokenizer gains them and
// the embedding and lm_head grow to the tokenizer's size.
int run_add_tokens(const AddTokensArgs& a, const GlobalOptions& g) {
  check(has_tokenizer(a.model), a.model + " has no spiece.model; add-hoi-tokens needs the model's text tokenizer");
  const auto original = lm::TextTokenizer::load(a.model).size();
  auto tok = load_tokenizer(a.model, a.hoi_codes);
  const int64_t added = tok.size() - original;
  auto model = lm::load_t5(a.model, device_of(g));
  const int64_t before = model->config().vocab_size;
  // Hugging Face checkpoints keep spare rows (flan-t5: 32128 for 32100 tokens); grow only when needed.
  if (tok.size() > before) model->resize_vocab(tok.size());
  lm::save_t5(*model, a.out);
  tok.save(a.out);
  std::cout << "lm add-hoi-tokens: " << added << " tokens added (tokenizer " << tok.size() << "), vocabulary " << before
            << " -> " << model->config().vocab_size << "; wrote " << a.out << "\n";
  return 0;
}

// ---- forward --------------------------------------------------------------------------------

struct ForwardArgs {
  std::string model, encoder_ids, decoder_ids, dtype = "float32";
  bool json = false;
  int top = 5;
};

int run_forward(const ForwardArgs& a, const GlobalOptions& g) {
  auto model = lm::load_t5(a.model, device_of(g), dtype_of(a.dtype));
  const int64_t V = model->config().vocab_size;
  auto enc = parse_ids(a.encoder_ids, "--encoder-ids");
  auto dec = parse_ids(a.decoder_ids, "--decoder-ids");
  for (auto [ids, flag] : {std::pair{&enc, "--encoder-ids"}, {&dec, "--decoder-ids"}})
    for (auto id : *ids)
      check(id < V, std::string(flag) + ": token id " + std::to_string(id) + " is outside the vocabulary of " +
                        std::to_string(V));
  torch::NoGradGuard guard;
  auto opts = torch::TensorOptions().dtype(torch::kLong).device(device_of(g));
  auto e = torch::tensor(enc, torch::kLong).unsqueeze(0).to(opts.device());
  auto d = torch::tensor(dec, torch::kLong).unsqueeze(0).to(opts.device());
  auto logits = model->forward(e, torch::ones_like(e), d)[0].to(torch::kCPU, torch::kDouble).contiguous();  // [Td, V]
  const int64_t T = logits.size(0);
  auto la = logits.accessor<double, 2>();
  const bool whole = T * V <= 200000;  // tiny models: every logit
  if (a.json) {
    nlohmann::json j;
    j["shape"] = {T, V};
    if (whole) {
      for (int64_t t = 0; t < T; ++t) j["logits"].push_back(std::vector<double>(&la[t][0], &la[t][0] + V));
    } else {
      auto [vals, idx] = logits.topk(a.top, -1);
      for (int64_t t = 0; t < T; ++t) {
        nlohmann::json row = nlohmann::json::array();
        for (int k = 0; k < a.top; ++k)
          row.push_back({{"id", idx[t][k].item<int64_t>()}, {"logit", vals[t][k].item<double>()}});
        j["top"].push_back(row);
      }
    }
    std::cout << std::setprecision(17) << j.dump() << "\n";
    return 0;
  }
  auto [vals, idx] = logits.topk(std::min<int64_t>(a.top, V), -1);
  for (int64_t t = 0; t < T; ++t) {
    std::cout << "position " << t << " (input " << dec[t] << "):";
    for (int64_t k = 0; k < vals.size(1); ++k)
      std::cout << "  " << idx[t][k].item<int64_t>() << " " << std::fixed << std::setprecision(4)
                << vals[t][k].item<double>();
    std::cout << "\n";
  }
  return 0;
}

// ---- generate -------------------------------------------------------------------------------

struct GenerateArgs {
  std::string model, dtype = "float32", grammar = "auto";
  std::vector<std::string> inputs;
  std::vector<std::string> input_ids;
  lm::GenerationOptions options;
  bool no_cache = false, json = false, keep_special = false;
};

int run_generate(GenerateArgs a, const GlobalOptions& g) {
  check(!a.inputs.empty() || !a.input_ids.empty(), "give --input TEXT (repeatable) or --input-ids 1,2,3");
  check(a.inputs.empty() || a.input_ids.empty(), "give either --input or --input-ids, not both");
  auto model = lm::load_t5(a.model, device_of(g), dtype_of(a.dtype));
  std::optional<lm::TextTokenizer> tok;
  if (has_tokenizer(a.model)) tok = lm::TextTokenizer::load(a.model);
  std::vector<std::vector<int64_t>> inputs;
  for (const auto& text : a.inputs) {
    check(tok.has_value(), a.model +
                               " has no spiece.model, so --input text cannot be tokenized; give --input-ids or add a "
                               "tokenizer (`hoigpt lm train-spm`, then `hoigpt lm init --tokenizer DIR`)");
    check(text.find_first_not_of(" \t\n") != std::string::npos, "--input is empty; give a prompt");
    inputs.push_back(tok->encode(text));
  }
  for (const auto& ids : a.input_ids) inputs.push_back(parse_ids(ids, "--input-ids"));
  a.options.use_cache = !a.no_cache;
  a.options.seed = g.seed;

  std::unique_ptr<lm::HoiGrammar> grammar;
  std::vector<const lm::LogitsProcessor*> processors;
  const auto hoi_vocab = tok ? tok->hoi_vocab() : std::nullopt;
  if (a.grammar == "auto") a.grammar = hoi_vocab ? "free" : "none";
  if (a.grammar != "none") {
    check(a.grammar == "free" || a.grammar == "hoi", "--grammar '" + a.grammar + "': use auto, none, free or hoi");
    check(hoi_vocab.has_value(), "--grammar " + a.grammar + " needs the HOI tokens in " + a.model + "'s tokenizer");
    grammar = std::make_unique<lm::HoiGrammar>(*hoi_vocab, model->config().vocab_size,
                                               a.grammar == "hoi" ? lm::HoiMode::kHoiOnly : lm::HoiMode::kFree,
                                               a.options.max_new_tokens);
    processors.push_back(grammar.get());
  }
  auto out = lm::generate(*model, inputs, a.options, processors);
  nlohmann::json j = nlohmann::json::array();
  for (size_t i = 0; i < out.size(); ++i) {
    for (size_t k = 0; k < out[i].size(); ++k) {
      const auto& gen = out[i][k];
      std::string text = tok ? tok->decode(gen.ids, !a.keep_special) : "";
      if (a.json) {
        j.push_back({{"input", i},
                     {"rank", k},
                     {"ids", gen.ids},
                     {"text", text},
                     {"finished", gen.finished},
                     {"score", gen.score}});
      } else {
        std::cout << (out.size() > 1 ? "[" + std::to_string(i) + "] " : "")
                  << (out[i].size() > 1 ? "#" + std::to_string(k) + " " : "");
        if (tok)
          std::cout << text;
        else
          for (size_t t = 0; t < gen.ids.size(); ++t) std::cout << (t ? "," : "") << gen.ids[t];
        std::cout << (gen.finished ? "" : "  [stopped at --max-new-tokens]") << "\n";
      }
    }
  }
  if (a.json) std::cout << j.dump(2) << "\n";
  return 0;
}

// ---- bench ----------------------------------------------------------------------------------

struct BenchArgs {
  lm::LmBenchOptions options;
  std::string presets = "small,base", batches = "1,8";
};

int run_bench(BenchArgs a, const GlobalOptions& g) {
  a.options.device = device_of(g);
  a.options.presets.clear();
  std::stringstream ss(a.presets);
  for (std::string p; std::getline(ss, p, ',');) {
    lm::t5_preset(p);  // throws for an unknown name
    a.options.presets.push_back(p);
  }
  a.options.batches.clear();
  for (auto b : parse_ids(a.batches, "--batches")) {
    check(b > 0, "--batches: batch sizes must be positive");
    a.options.batches.push_back(static_cast<int>(b));
  }
  std::cout << lm::run_lm_bench(a.options).to_json().dump(2) << "\n";
  return 0;
}

}  // namespace

static Register reg([](CLI::App& app, GlobalOptions& g) {
  auto* lm = app.add_subcommand("lm", "the T5 language model over text and HOI tokens");
  lm->require_subcommand(1);

  auto init = std::make_shared<InitArgs>();
  auto* ci = lm->add_subcommand("init", "a model with random weights, saved in the Hugging Face layout");
  ci->add_option("--preset", init->preset, "sizes")->check(CLI::IsMember(lm::t5_preset_names()))->capture_default_str();
  ci->add_option("--out", init->out, "model folder to write")->required();
  ci->add_option("--vocab", init->vocab, "vocabulary size (0: the preset's, or the tokenizer's size)")
      ->check(CLI::Range(0, 10000000))
      ->capture_default_str();
  ci->add_option("--tokenizer", init->tokenizer, "text tokenizer folder to copy in (sets the vocabulary)");
  ci->add_option("--hoi-codes", init->hoi_codes,
                 "HAND,OBJECT: add the HOI tokens for these codebook sizes to the tokenizer");
  ci->add_option("--shard-mb", init->shard_mb, "split the weights into shards of at most this many MiB (0: one file)")
      ->capture_default_str();
  ci->callback([init, &g] { g.action = [init, &g] { return run_init(*init, g); }; });

  auto add = std::make_shared<AddTokensArgs>();
  auto* ca =
      lm->add_subcommand("add-hoi-tokens", "add the HOI tokens to a model folder's tokenizer and grow its vocabulary");
  ca->add_option("--model", add->model, "model folder with its tokenizer (e.g. a Flan-T5 download)")->required();
  ca->add_option("--out", add->out, "model folder to write")->required();
  ca->add_option("--hoi-codes", add->hoi_codes, "HAND,OBJECT codebook sizes")->capture_default_str();
  ca->callback([add, &g] { g.action = [add, &g] { return run_add_tokens(*add, g); }; });

  auto fw = std::make_shared<ForwardArgs>();
  auto* cf = lm->add_subcommand("forward", "logits of every decoder position for given token ids");
  cf->add_option("--model", fw->model, "model folder")->required();
  cf->add_option("--encoder-ids", fw->encoder_ids, "encoder input ids, comma-separated")->required();
  cf->add_option("--decoder-ids", fw->decoder_ids, "decoder input ids, comma-separated (start with 0, the start token)")
      ->required();
  cf->add_option("--dtype", fw->dtype, "float32 or bfloat16")->capture_default_str();
  cf->add_option("--top", fw->top, "top logits per position for large vocabularies")
      ->check(CLI::Range(0, 10000000))
      ->capture_default_str();
  cf->add_flag("--json", fw->json,
               "JSON: every logit for small models ({shape, logits}), else the top ones ({shape, top})");
  cf->callback([fw, &g] { g.action = [fw, &g] { return run_forward(*fw, g); }; });

  auto gen = std::make_shared<GenerateArgs>();
  auto* cg = lm->add_subcommand("generate", "decode from a prompt: greedy, sampling or beam search, KV-cached");
  cg->add_option("--model", gen->model, "model folder")->required();
  cg->add_option("--input", gen->inputs, "prompt text (repeat for a batch)");
  cg->add_option("--input-ids", gen->input_ids, "prompt token ids, comma-separated (repeat for a batch)");
  auto& o = gen->options;
  cg->add_option("--max-new-tokens", o.max_new_tokens, "tokens to generate at most")->capture_default_str();
  cg->add_option("--min-new-tokens", o.min_new_tokens, "tokens before eos is allowed")->capture_default_str();
  cg->add_flag("--sample", o.do_sample, "sample instead of taking the most likely token");
  cg->add_option("--temperature", o.temperature, "sampling temperature")->capture_default_str();
  cg->add_option("--top-k", o.top_k, "sampling: keep the k most likely tokens (0 = all)")->capture_default_str();
  cg->add_option("--top-p", o.top_p, "sampling: nucleus probability mass (1 = all)")->capture_default_str();
  cg->add_option("--num-beams", o.num_beams, "beam search width (1 = greedy or sampling)")->capture_default_str();
  cg->add_option("--length-penalty", o.length_penalty, "beam search: score / length^penalty")->capture_default_str();
  cg->add_option("--num-return-sequences", o.num_return_sequences, "outputs per input")->capture_default_str();
  cg->add_flag("--no-cache", gen->no_cache, "recompute the whole prefix every step (no KV cache)");
  cg->add_option("--grammar", gen->grammar,
                 "HOI grammar: auto (free when the vocabulary has HOI tokens), none, free, hoi (exactly one stream)")
      ->capture_default_str();
  cg->add_option("--dtype", gen->dtype, "float32 or bfloat16")->capture_default_str();
  cg->add_flag("--keep-special", gen->keep_special, "keep <extra_id_*> tokens in the decoded text");
  cg->add_flag("--json", gen->json, "JSON output (ids, text, score)");
  cg->callback([gen, &g] { g.action = [gen, &g] { return run_generate(*gen, g); }; });

  auto bench = std::make_shared<BenchArgs>();
  auto* cb = lm->add_subcommand(
      "bench", "decoder tokens/s with and without KV cache, training tokens/s and GFLOP/s, GEMM roofline");
  cb->add_option("--model", bench->options.model_dir, "time this folder instead of the presets")
      ->check(refuse_empty_path);
  cb->add_option("--presets", bench->presets, "random-weight presets to time")->capture_default_str();
  cb->add_option("--batches", bench->batches, "decoding batch sizes")->capture_default_str();
  // Every size of the bench is a count in [1, 100000].
  auto count = [&](const char* name, int& value, const char* help) {
    cb->add_option(name, value, help)->check(CLI::Range(1, 100000))->capture_default_str();
  };
  count("--tokens", bench->options.small_tokens, "tokens decoded per run (every preset but base)");
  count("--base-tokens", bench->options.base_tokens, "tokens decoded per run for base");
  count("--input-tokens", bench->options.input_tokens, "encoder input length");
  count("--train-batch", bench->options.train_batch, "training step: sequences");
  count("--train-steps", bench->options.train_steps, "training steps timed");
  count("--gemm", bench->options.gemm_size, "roofline GEMM size");
  cb->callback([bench, &g] { g.action = [bench, &g] { return run_bench(*bench, g); }; });

  register_lm_text(*lm, g);
});

}  // namespace hoi::cli
