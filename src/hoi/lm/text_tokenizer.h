// The language model's text tokenizer: T5's SentencePiece unigram vocabulary, its <extra_id_i>
// sentinels and tokens added on top (the HOI tokens), in Hugging Face's T5Tokenizer folder
// format so that a downloaded flan-t5 folder loads unchanged (docs/lm_text_tokenizer.md).
#pragma once
#include <cstdint>
#include <map>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "hoi/core/hoi_tokens.h"
#include "hoi/lm/sentencepiece_model.h"

namespace hoi::lm {

// Ids: [0, sp_size) SentencePiece pieces (pad 0, eos 1, unk 2, no bos), then extra_ids
// sentinels counting down from the top of that range (<extra_id_0> = sp_size + extra_ids - 1),
// then added tokens in the order they were added. Immutable except for add_tokens; copies share
// the (read-only) SentencePiece model.
class TextTokenizer {
 public:
  // Loads DIR/spiece.model, DIR/tokenizer_config.json ("extra_ids", default 100 when the file or
  // key is absent; "model_max_length"; "added_tokens_decoder" of newer Hugging Face folders) and
  // DIR/added_tokens.json (optional; {"token": id, ...}). Errors name the file, the key and the fix.
  static TextTokenizer load(const std::string& dir);
  // A tokenizer on the bytes of a spiece.model; `source` names them in errors.
  static TextTokenizer from_serialized(const std::string& spiece_model_bytes, int extra_ids = 100,
                                       const std::string& source = "spiece.model");

  // Writes DIR/spiece.model, tokenizer_config.json, special_tokens_map.json and added_tokens.json
  // (the tokens added beyond the extra ids), each atomically; creates DIR.
  void save(const std::string& dir) const;

  // Added tokens (extra ids, added tokens, the literal specials </s> <pad> <unk>) are split out
  // first, longest match first, with the whitespace touching them dropped; the text between goes
  // to SentencePiece. add_eos appends </s>.
  std::vector<int64_t> encode(const std::string& text, bool add_eos = true) const;
  // The token of each id of encode(text, add_eos) (SentencePiece pieces as "▁word").
  std::vector<std::string> encode_pieces(const std::string& text, bool add_eos = true) const;
  // pad and eos are always dropped, extra ids too with skip_special; added tokens are joined to
  // their neighbours by one space; runs of SentencePiece ids are decoded by SentencePiece (unk
  // shows as " ⁇ "). Throws hoi::Error for an id out of range.
  std::string decode(const std::vector<int64_t>& ids, bool skip_special = true) const;

  int64_t size() const;     // SentencePiece pieces + extra ids + added tokens
  int64_t sp_size() const;  // SentencePiece pieces alone
  int extra_ids() const { return extra_ids_; }
  int64_t model_max_length() const { return model_max_length_; }
  int64_t pad_id() const { return 0; }
  int64_t eos_id() const { return 1; }
  int64_t unk_id() const { return 2; }
  // <extra_id_i>: sp_size + extra_ids - 1 - i. Throws for i outside [0, extra_ids).
  int64_t extra_id(int i) const;
  // The id of an added token, an extra id or a SentencePiece piece ("▁word"), if any.
  std::optional<int64_t> token_id(const std::string& token) const;
  // Throws hoi::Error for ids outside [0, size()).
  std::string id_to_token(int64_t id) const;
  // The tokens added beyond the extra ids, in id order (the first has id sp_size + extra_ids).
  const std::vector<std::string>& added_tokens() const { return added_; }

  // Appends the tokens not yet present (as token_id sees them), ids from size(); returns how many
  // were added. A token that is empty or starts or ends with whitespace is an error.
  int add_tokens(const std::vector<std::string>& tokens);

  // <hoi>, </hoi>, <hoi_mask>, <hand_0>…<hand_{hand_codes-1}>, <obj_0>…<obj_{object_codes-1}>.
  static std::vector<std::string> hoi_tokens(int hand_codes, int object_codes);
  // The ids of the HOI tokens (core/hoi_tokens.h), or nullopt when the vocabulary has no <hoi>.
  std::optional<HoiVocab> hoi_vocab() const;

 private:
  TextTokenizer() = default;
  // Lets encode match `token` (the trie below) as the single id `id`.
  void index_token(const std::string& token, int64_t id);

  // One node of the byte trie the added tokens are matched with (longest match first).
  struct TrieNode {
    std::map<unsigned char, int> next;
    int64_t id = -1;
  };

  std::shared_ptr<const SentencePieceModel> sp_;
  std::string model_bytes_;  // spiece.model as read, written back unchanged by save
  int extra_ids_ = 0;
  int64_t model_max_length_ = 512;
  std::vector<std::string> added_;
  std::map<std::string, int64_t> added_ids_;  // added tokens and extra ids → id
  std::vector<TrieNode> trie_{1};             // added tokens, extra ids and the specials
};

// Trains a unigram SentencePiece model of `vocab_size` pieces on the lines of `input_file` with
// T5's ids (pad 0, eos 1, unk 2, no bos; train_unigram) and writes `out_dir` as
// TextTokenizer::save does. The same input and seed give the same model. Errors name the input
// file or the --vocab flag.
void train_sentencepiece(const std::string& input_file, int vocab_size, const std::string& out_dir, int extra_ids = 100,
                         uint64_t seed = 0);

}  // namespace hoi::lm
