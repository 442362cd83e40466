#include "hoi/tasks/model_folder.h"

#include <torch/torch.h>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <system_error>

#include "hoi/core/error.h"
#include "hoi/core/files.h"
#include "hoi/core/hoi_tokens.h"
#include "hoi/core/json_file.h"
#include "hoi/io/safetensors.h"
#include "hoi/lm/hf_checkpoint.h"
#include "hoi/lm/t5_config.h"
#include "hoi/lm/text_tokenizer.h"
#include "hoi/tasks/hoigpt.h"
#include "hoi/tasks/templates.h"
#include "hoi/tokenizer/tokenizer.h"

namespace hoi::tasks {

namespace fs = std::filesystem;

namespace {

bool is_hoigpt_folder(const fs::path& dir) {
  const auto cfg = dir / "config.json";
  if (!fs::exists(cfg)) return false;
  auto j = nlohmann::json::parse(hoi::read_file(cfg.string()), nullptr, false);
  return j.is_object() && j.contains("format") && j["format"].is_string() && j["format"] == "hoigpt-model-1";
}

// `dir` relative to a model folder's config.json entry `key` (default `key` itself).
fs::path part_of(const fs::path& folder, const nlohmann::json& config, const std::string& key) {
  fs::path p = config.value(key, key);
  return p.is_absolute() ? p : folder / p;
}

// The lines the SentencePiece model learns from: every training caption, and every template with
// its placeholders blanked (their words are in every prompt).
std::string spm_training_text(const TaskCorpus& train, const PromptTemplates& templates) {
  std::string s;
  for (const auto& seq : train.sequences) {
    for (const auto& c : seq.info.captions) s += c + "\n";
    // The lengths the length templates fill in, written as they are filled, so that their digits
    // are pieces of the vocabulary rather than unknown.
    PromptFields f;
    f.frames = seq.info.n_frames;
    f.seconds = static_cast<double>(seq.info.n_frames) / seq.info.fps;
    s += PromptTemplates::fill("{seconds} seconds, {frames} frames", f) + "\n";
  }
  s += "0 1 2 3 4 5 6 7 8 9 0.5\n";  // a requested length may use any digit
  for (const auto& list : PromptTemplates::list_names())
    for (const auto& t : templates.all(list)) {
      std::string line;
      bool in_slot = false;
      for (char ch : t) {
        if (ch == '{') in_slot = true;
        if (!in_slot) line += ch;
        if (ch == '}') {
          in_slot = false;
          line += ' ';
        }
      }
      s += line + "\n";
    }
  return s;
}

}  // namespace

void check_hoi_tokens(const lm::TextTokenizer& text, int64_t hand_codes, int64_t object_codes,
                      const std::string& where) {
  for (const auto& t : hoi_token_names(hand_codes, object_codes))
    check(text.token_id(t).has_value(), where + ": the text tokenizer has no '" + t + "' token, but the corpus has " +
                                            std::to_string(hand_codes) + " hand and " + std::to_string(object_codes) +
                                            " object codes; start from an LM trained on a corpus of "
                                            "the same tokenizer, or from a preset or a Hugging Face folder");
}

void embed_codebooks(lm::T5ModelImpl& model, const HoiVocab& vocab, const std::string& tokenizer_dir, uint64_t seed) {
  const auto path = (fs::path(tokenizer_dir) / "model.safetensors").string();
  const auto file = io::load_safetensors(path);
  torch::NoGradGuard no_grad;
  auto gen = at::detail::createCPUGenerator(seed ^ 0x636f6465626f6f6bULL);  // "codebook"
  const int64_t d = model.config().d_model;
  auto fill = [&](const std::string& name, int64_t first, int64_t count) {
    const auto book = file.at(name, path).to(torch::kFloat);
    check(book.dim() == 2 && book.size(0) == count && book.size(1) > 0,
          "embed_codebooks: '" + path + "' has " + name + " of " + std::to_string(book.dim() > 0 ? book.size(0) : 0) +
              " rows for " + std::to_string(count) + " code tokens; use the tokenizer the corpus was encoded with");
    const auto centred = book - book.mean(0, true);
    const double spread = centred.pow(2).mean().sqrt().item<double>();
    check(std::isfinite(spread) && spread > 1e-8,
          "embed_codebooks: " + name + " of '" + path + "' " +
              (std::isfinite(spread) ? "holds one vector only (an untrained tokenizer)" : "is not finite") +
              "; start from a trained tokenizer, or leave --code-embeddings codebook out");
    const auto z = centred / spread;  // unit variance per entry
    const int64_t k = std::min<int64_t>(z.size(1), d);
    const auto q = std::get<0>(at::linalg_qr(torch::randn({d, k}, gen)));  // [d, k], orthonormal columns
    auto mapped = torch::matmul(z.narrow(1, 0, k), q.t());                 // [count, d]
    auto place = [&](torch::Tensor rows) {
      auto own = rows.narrow(0, first, count);
      const auto scale = own.norm(2, 1).mean() / mapped.norm(2, 1).mean().clamp_min(1e-8);
      own.copy_(std::sqrt(0.75) * mapped.to(own.dtype()) * scale + std::sqrt(0.25) * own);
    };
    place(model.shared->weight);
    if (model.lm_head) place(model.lm_head->weight);
  };
  fill("hand_codebook.codebook", vocab.hand_first, vocab.hand_count);
  fill("object_codebook.codebook", vocab.object_first, vocab.object_count);
}

void prepare_model_folder(const std::string& out, const std::string& tokenizer_dir, const std::string& lm_start,
                          const TaskCorpus& train, int spm_vocab, uint64_t seed, bool code_embeddings, double dropout) {
  const std::string p = "lm prepare: ";
  check(!(dropout >= 1), p + "--dropout " + std::to_string(dropout) + " must lie in [0, 1)");
  check(!out.empty(), p + "give the model folder to create (--out DIR)");
  check(!fs::exists(out), p + "'" + out + "' already exists; choose another --out, or delete it to start over");
  check(train.size() > 0, p + "the training corpus is empty; build it from a dataset split that holds sequences");
  check(train.hand_codes > 0 && train.object_codes > 0,
        p + "the training corpus has no code counts (hand " + std::to_string(train.hand_codes) + ", object " +
            std::to_string(train.object_codes) + "); rebuild it with the tokenizer");
  const auto tok_config = tokenizer::load_config(tokenizer_dir);
  check(fs::exists(fs::path(tokenizer_dir) / "model.safetensors"),
        p + "tokenizer folder '" + tokenizer_dir + "' has no model.safetensors; pass a trained tokenizer folder");
  check(tok_config.model.hand_codes == train.hand_codes && tok_config.model.object_codes == train.object_codes,
        p + "tokenizer '" + tokenizer_dir + "' has " + std::to_string(tok_config.model.hand_codes) + " hand and " +
            std::to_string(tok_config.model.object_codes) + " object codes, the corpus " +
            std::to_string(train.hand_codes) + " and " + std::to_string(train.object_codes) +
            "; pass the tokenizer the corpus was encoded with");

  // Assembled beside `out`, renamed into place at the end; a failure removes the partial folder.
  write_folder_atomic(out, [&](const std::string& partial) {
    const fs::path dir(partial);
    fs::create_directories(dir / "tokenizer");
    // The files Tokenizer::load reads; a tokenizer's own training state and logs stay behind.
    for (const char* f : {"config.json", "model.safetensors"})
      fs::copy_file(fs::path(tokenizer_dir) / f, dir / "tokenizer" / f);
    const fs::path lm_dir = dir / "lm";
    const auto hoi_tokens =
        lm::TextTokenizer::hoi_tokens(static_cast<int>(train.hand_codes), static_cast<int>(train.object_codes));

    PromptTemplates templates = PromptTemplates::builtin();
    nlohmann::json extra{{"corpus_search_sweeps", train.search_sweeps}, {"lm_start", lm_start}, {"steps", 0}};
    const auto presets = lm::t5_preset_names();
    const fs::path start(lm_start);
    const bool preset = std::find(presets.begin(), presets.end(), lm_start) != presets.end();
    check(preset || !code_embeddings, p + "--code-embeddings codebook sets a new LM's code rows; '" + lm_start +
                                          "' is not a preset, so leave the flag out");
    if (preset) {
      const auto text_path = dir / "spm_input.txt";
      hoi::write_file_atomic(text_path.string(), spm_training_text(train, templates));
      lm::train_sentencepiece(text_path.string(), spm_vocab, lm_dir.string(), 100, seed);
      fs::remove(text_path);
      auto text = lm::TextTokenizer::load(lm_dir.string());
      text.add_tokens(hoi_tokens);
      auto config = lm::t5_preset(lm_start);
      config.vocab_size = text.size();
      lm::T5Model model(config);
      model->reset_parameters(seed);
      // Hugging Face's N(0, 1) lm_head makes the first logits ~sqrt(D) wide (a first loss near 60
      // for `small`); from scratch it starts at N(0, 1/D), logits of unit scale, a loss near ln V.
      if (model->lm_head) {
        torch::NoGradGuard no_grad;
        model->lm_head->weight.mul_(1.0 / std::sqrt(static_cast<double>(config.d_model)));
      }
      if (code_embeddings) {
        embed_codebooks(*model, *text.hoi_vocab(), tokenizer_dir, seed);
        extra["code_embeddings"] = "codebook";
      }
      lm::save_t5(*model, lm_dir.string());
      text.save(lm_dir.string());
    } else if (is_hoigpt_folder(start)) {
      const auto config = read_json_file((start / "config.json").string());
      const fs::path source_lm = part_of(start, config, "lm");
      auto text = lm::TextTokenizer::load(source_lm.string());
      check_hoi_tokens(text, train.hand_codes, train.object_codes, source_lm.string());
      const auto lm_config = lm::load_t5_config(source_lm.string());
      check(lm_config.vocab_size >= text.size(),
            p + "'" + source_lm.string() + "' has a vocabulary of " + std::to_string(lm_config.vocab_size) +
                " rows for a text tokenizer of " + std::to_string(text.size()) + " tokens; the folder is damaged");
      fs::copy(source_lm, lm_dir, fs::copy_options::recursive);
      if (fs::exists(start / "templates.json")) templates = PromptTemplates::load((start / "templates.json").string());
      if (config.contains("stage")) extra["lm_start_stage"] = config["stage"];
    } else if (fs::exists(start / "spiece.model")) {
      auto text = lm::TextTokenizer::load(start.string());
      text.add_tokens(hoi_tokens);
      auto model = lm::load_t5(start.string());
      // Hugging Face checkpoints keep spare rows (flan-t5: 32128 for 32100 tokens); grow only when needed.
      if (text.size() > model->config().vocab_size) model->resize_vocab(text.size());
      lm::save_t5(*model, lm_dir.string());
      text.save(lm_dir.string());
    } else {
      std::string names;
      for (const auto& n : presets) names += (names.empty() ? "" : ", ") + n;
      throw Error(p + "--lm '" + lm_start + "' is neither a preset (" + names +
                  "), a Hugging Face T5 folder with spiece.model, nor a hoigpt model folder (config.json of format "
                  "hoigpt-model-1)");
    }
    if (dropout >= 0) {
      const auto lm_config = lm_dir / "config.json";
      auto j = read_json_file(lm_config.string());
      extra["lm_dropout"] = dropout;
      j["dropout_rate"] = dropout;
      hoi::write_file_atomic(lm_config.string(), j.dump(2) + "\n");
    }
    HoiGpt::write_config(dir.string(), templates, extra);
  });
}

}  // namespace hoi::tasks
