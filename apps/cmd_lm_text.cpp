// `hoigpt lm train-spm | tokenize | detokenize`: the LM's text tokenizer from the command line —
// a SentencePiece vocabulary trained on caption lines, and text ↔ ids through a tokenizer folder
// (a model folder holds one too). Added under the `lm` group by cmd_lm.cpp.
#include <CLI/CLI.hpp>
#include <nlohmann/json.hpp>

#include <filesystem>
#include <iostream>
#include <sstream>

#include "apps/cli.h"
#include "apps/cmd_lm.h"
#include "hoi/core/error.h"
#include "hoi/core/whole_number.h"
#include "hoi/lm/text_tokenizer.h"

namespace hoi::cli {

// "1,2,3" as numbers; an empty or non-numeric item is an error naming `flag`.
std::vector<int64_t> parse_numbers(const std::string& text, const std::string& flag, const std::string& example) {
  std::vector<int64_t> out;
  std::stringstream ss(text);
  for (std::string item; std::getline(ss, item, ',');) {
    const auto v = whole_number(item.substr(0, item.find_last_not_of(' ') + 1));  // trailing blanks allowed
    check(v && *v >= 0,
          flag + ": '" + item + "' is not a non-negative integer; give comma-separated numbers, e.g. " + example);
    out.push_back(*v);
  }
  check(!out.empty(), flag + " is empty; give comma-separated numbers, e.g. " + example);
  return out;
}

// The tokenizer of `dir`, with the HOI tokens of --hoi-codes H,O added when given (tokens the
// folder already holds keep their ids).
lm::TextTokenizer load_tokenizer(const std::string& dir, const std::string& hoi_codes) {
  auto tok = lm::TextTokenizer::load(dir);
  if (!hoi_codes.empty()) {
    auto c = parse_numbers(hoi_codes, "--hoi-codes", "512,512");
    check(c.size() == 2 && c[0] > 0 && c[1] > 0 && c[0] < 1000000 && c[1] < 1000000,
          "--hoi-codes wants HAND,OBJECT codebook sizes, e.g. 512,512");
    tok.add_tokens(lm::TextTokenizer::hoi_tokens(static_cast<int>(c[0]), static_cast<int>(c[1])));
  }
  return tok;
}

namespace {

namespace fs = std::filesystem;

struct TrainArgs {
  std::string input, out;
  int vocab = 0;
  int extra_ids = 100;
};

int run_train(const TrainArgs& a, const GlobalOptions& g) {
  check(!fs::exists(fs::path(a.out) / "spiece.model"),
        a.out + " already holds a text tokenizer (spiece.model); pick another --out or delete it");
  lm::train_sentencepiece(a.input, a.vocab, a.out, a.extra_ids, g.seed);
  auto tok = lm::TextTokenizer::load(a.out);
  std::cout << "wrote " << a.out << ": " << tok.sp_size() << " SentencePiece pieces + " << tok.extra_ids()
            << " extra ids = " << tok.size() << " tokens (pad 0, eos 1, unk 2; unigram, seed " << g.seed << ")\n";
  return 0;
}

struct TokenizeArgs {
  std::string model, text, hoi_codes;
  bool json = false, no_eos = false;
};

int run_tokenize(const TokenizeArgs& a) {
  auto tok = load_tokenizer(a.model, a.hoi_codes);
  const auto ids = tok.encode(a.text, !a.no_eos);
  std::vector<std::string> pieces;
  for (auto id : ids) pieces.push_back(tok.id_to_token(id));
  if (a.json) {
    nlohmann::ordered_json j = {{"text", a.text}, {"ids", ids}, {"pieces", pieces}, {"vocab_size", tok.size()}};
    std::cout << j.dump(2) << "\n";
    return 0;
  }
  // The ids line is what `lm detokenize --ids` reads back.
  std::cout << "ids: ";
  for (size_t i = 0; i < ids.size(); ++i) std::cout << (i ? "," : "") << ids[i];
  std::cout << "\npieces:";
  for (const auto& p : pieces) std::cout << " " << p;
  std::cout << "\n";
  return 0;
}

struct DetokenizeArgs {
  std::string model, ids, hoi_codes;
  bool keep_special = false;
};

int run_detokenize(const DetokenizeArgs& a) {
  auto tok = load_tokenizer(a.model, a.hoi_codes);
  std::cout << tok.decode(parse_numbers(a.ids, "--ids", "1,2,3"), !a.keep_special) << "\n";
  return 0;
}

}  // namespace

void register_lm_text(CLI::App& lm, GlobalOptions& g) {
  auto train = std::make_shared<TrainArgs>();
  auto* ct =
      lm.add_subcommand("train-spm", "train a unigram SentencePiece text vocabulary (T5's ids) on a file of lines");
  ct->add_option("--input", train->input, "text file, one sentence (caption) per line")->required();
  ct->add_option("--vocab", train->vocab, "SentencePiece pieces (the extra ids come on top)")->required();
  ct->add_option("--out", train->out, "tokenizer folder to write (spiece.model + Hugging Face JSON)")->required();
  ct->add_option("--extra-ids", train->extra_ids, "<extra_id_i> sentinel tokens")->capture_default_str();
  ct->callback([train, &g] { g.action = [train, &g] { return run_train(*train, g); }; });

  auto tokenize = std::make_shared<TokenizeArgs>();
  auto* ck = lm.add_subcommand("tokenize", "text to token ids (and pieces) with a tokenizer or model folder");
  ck->add_option("--model", tokenize->model, "tokenizer or model folder (holding spiece.model)")->required();
  ck->add_option("--text", tokenize->text, "text to encode; <hoi>, <hand_i>, <extra_id_i> … are single tokens")
      ->required();
  ck->add_option("--hoi-codes", tokenize->hoi_codes, "HAND,OBJECT: add the HOI tokens for these codebook sizes");
  ck->add_flag("--no-eos", tokenize->no_eos, "do not append </s>");
  ck->add_flag("--json", tokenize->json, "JSON output (text, ids, pieces, vocab_size)");
  ck->callback([tokenize, &g] { g.action = [tokenize] { return run_tokenize(*tokenize); }; });

  auto detok = std::make_shared<DetokenizeArgs>();
  auto* cd = lm.add_subcommand("detokenize", "token ids back to text with a tokenizer or model folder");
  cd->add_option("--model", detok->model, "tokenizer or model folder (holding spiece.model)")->required();
  cd->add_option("--ids", detok->ids, "comma-separated token ids, e.g. 1,2,3")->required();
  cd->add_option("--hoi-codes", detok->hoi_codes, "HAND,OBJECT: add the HOI tokens for these codebook sizes");
  cd->add_flag("--keep-special", detok->keep_special, "keep <extra_id_i> tokens (pad and eos are always dropped)");
  cd->callback([detok, &g] { g.action = [detok] { return run_detokenize(*detok); }; });
}

}  // namespace hoi::cli
