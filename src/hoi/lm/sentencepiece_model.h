// SentencePiece's unigram model (T5's spiece.model) read and run in C++ alone. Debian's
// libsentencepiece carries its own protobuf-lite, whose exported symbols clash with LibTorch's
// libprotobuf and crash any program that loads both, so hoigpt parses the ModelProto and
// replays SentencePiece 0.1.97's normalisation, Viterbi search and decoding itself; training runs
// the spm_train program. The tests check the ids against spm_encode / spm_decode.
#pragma once
#include <cstdint>
#include <optional>
#include <string>
#include <string_view>
#include <unordered_map>
#include <vector>

namespace hoi::lm {

class SentencePieceModel {
 public:
  // ModelProto.SentencePiece.Type.
  enum class PieceType : uint8_t { normal = 1, unknown = 2, control = 3, user_defined = 4, unused = 5, byte = 6 };

  // Parses a serialized ModelProto (the bytes of a spiece.model); `source` names it in errors.
  // Only unigram models are read (T5's); BPE/word/char models and whitespace-as-suffix are errors.
  static SentencePieceModel from_bytes(const std::string& bytes, const std::string& source);

  int64_t size() const { return static_cast<int64_t>(pieces_.size()); }
  // Id checks are the caller's: ids must lie in [0, size()).
  const std::string& piece(int64_t id) const { return pieces_[id].text; }
  PieceType type(int64_t id) const { return pieces_[id].type; }
  float score(int64_t id) const { return pieces_[id].score; }
  // The id of exactly this piece ("▁the", "<unk>"), if the model has it.
  std::optional<int64_t> piece_to_id(std::string_view piece) const;
  int64_t unk_id() const { return unk_id_; }

  // SentencePiece's normalised form of `text`: the precompiled rule (nmt_nfkc for T5), spaces
  // collapsed and trimmed, a "▁" prefix, spaces written as "▁".
  std::string normalize(std::string_view text) const;
  // The ids SentencePieceProcessor::Encode gives: the best-scoring segmentation of the
  // normalised text, a run of unknown characters as one unk (UTF-8 bytes with byte_fallback).
  std::vector<int64_t> encode(std::string_view text) const;
  std::vector<std::string> encode_pieces(std::string_view text) const;  // piece(id) of each id
  // SentencePieceProcessor::Decode: control pieces vanish, unk shows as the model's unk_surface
  // (" ⁇ "), "▁" becomes a space and the leading one goes. Throws hoi::Error for an id out of range.
  std::string decode(const std::vector<int64_t>& ids) const;

 private:
  struct Piece {
    std::string text;
    float score = 0.0f;
    PieceType type = PieceType::normal;
  };
  SentencePieceModel() = default;
  // The normalised form of the longest rule matching the start of `input`, and the bytes it
  // consumed (Normalizer::NormalizePrefix).
  std::pair<std::string_view, size_t> normalize_prefix(std::string_view input) const;
  int trie_child(int node, unsigned char byte) const;

  std::vector<Piece> pieces_;
  std::unordered_map<std::string, int64_t> piece_ids_;
  int64_t unk_id_ = -1;
  float min_score_ = 0.0f, max_score_ = 0.0f;  // over normal pieces, as SentencePiece sets them
  bool byte_fallback_ = false;
  int64_t byte_ids_[256] = {};
  std::string unk_surface_ = " \xE2\x81\x87 ";
  // NormalizerSpec.
  bool add_dummy_prefix_ = true, remove_extra_whitespaces_ = true, escape_whitespaces_ = true;
  std::vector<uint32_t> charsmap_units_;   // darts-clone double array of the precompiled rule
  std::string charsmap_normalized_;        // NUL-terminated replacement strings it points into
  std::vector<std::string> user_defined_;  // matched verbatim before normalisation
  // Byte trie over the normal, user-defined and unused pieces: (node << 8 | byte) → child.
  std::unordered_map<uint64_t, int> trie_edges_;
  std::vector<int64_t> trie_ids_{-1};  // piece id ending at each node, or -1
};

// Trains a unigram model with T5's ids (pad 0 "<pad>", eos 1 "</s>", unk 2 "<unk>", no bos) on the
// lines of `input_file` by running spm_train (Debian package sentencepiece) with one thread and
// `seed` (its low 32 bits), so the same input gives the same model; writes `model_path` (a
// .model file) atomically. spm_train's own message names what failed (a vocabulary that does not
// fit the text names the --vocab flag).
void train_unigram(const std::string& input_file, int vocab_size, const std::string& model_path, uint64_t seed = 0);

}  // namespace hoi::lm
