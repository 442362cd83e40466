// SentencePieceModel: a protobuf wire-format reader for ModelProto, the darts-clone double array
// of the precompiled normaliser and the unigram Viterbi search, each following SentencePiece
// 0.1.97 (normalizer.cc, unigram_model.cc EncodeOptimized, sentencepiece_processor.cc); and
// training through the spm_train program.
#include "hoi/lm/sentencepiece_model.h"

#include <fcntl.h>
#include <spawn.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cfloat>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <regex>
#include <sstream>

#include "hoi/core/error.h"
#include "hoi/core/files.h"

extern char** environ;

namespace hoi::lm {
namespace {

const char kSpaceSymbol[] = "\xe2\x96\x81";      // "▁", U+2581
const char kReplacementChar[] = "\xef\xbf\xbd";  // U+FFFD

// ---- UTF-8, as SentencePiece's util.h judges it ---------------------------------------------

// Bytes of the character a lead byte starts (string_util::OneCharLen): no validation.
size_t one_char_len(unsigned char lead) { return "\1\1\1\1\1\1\1\1\1\1\1\1\2\2\3\4"[lead >> 4]; }

bool is_trail(unsigned char c) { return (c & 0xC0) == 0x80; }
bool valid_codepoint(uint32_t c) { return c < 0xD800 || (c >= 0xE000 && c <= 0x10FFFF); }

// string_util::IsValidDecodeUTF8: whether `s` starts with a well-formed character (no
// overlong forms, surrogates or code points past U+10FFFF), and its length (1 when not).
bool valid_utf8_prefix(std::string_view s, size_t* len) {
  const auto* b = reinterpret_cast<const unsigned char*>(s.data());
  const size_t n = s.size();
  *len = 1;
  if (b[0] < 0x80) return true;
  if (n >= 2 && (b[0] & 0xE0) == 0xC0) {
    uint32_t cp = ((b[0] & 0x1Fu) << 6) | (b[1] & 0x3Fu);
    if (is_trail(b[1]) && cp >= 0x80 && valid_codepoint(cp)) return *len = 2, true;
  } else if (n >= 3 && (b[0] & 0xF0) == 0xE0) {
    uint32_t cp = ((b[0] & 0x0Fu) << 12) | ((b[1] & 0x3Fu) << 6) | (b[2] & 0x3Fu);
    if (is_trail(b[1]) && is_trail(b[2]) && cp >= 0x800 && valid_codepoint(cp)) return *len = 3, true;
  } else if (n >= 4 && (b[0] & 0xF8) == 0xF0) {
    uint32_t cp = ((b[0] & 0x07u) << 18) | ((b[1] & 0x3Fu) << 12) | ((b[2] & 0x3Fu) << 6) | (b[3] & 0x3Fu);
    if (is_trail(b[1]) && is_trail(b[2]) && is_trail(b[3]) && cp >= 0x10000 && valid_codepoint(cp))
      return *len = 4, true;
  }
  return false;
}

// ---- protobuf wire format -------------------------------------------------------------------

// Reads one message's fields; every length is checked against the end of the buffer, so a
// truncated or foreign file is an error naming the byte, never a read past the end.
class WireReader {
 public:
  WireReader(std::string_view data, size_t base, const std::string& source)
      : data_(data), base_(base), source_(source) {}
  bool done() const { return pos_ >= data_.size(); }

  // The next field's number and wire type.
  std::pair<uint32_t, int> tag() {
    const uint64_t t = varint();
    const int wire = static_cast<int>(t & 7);
    if (wire != 0 && wire != 1 && wire != 2 && wire != 5) fail("a field of unknown wire type " + std::to_string(wire));
    if ((t >> 3) == 0) fail("a field numbered 0");
    return {static_cast<uint32_t>(t >> 3), wire};
  }
  uint64_t varint() {
    uint64_t v = 0;
    for (int shift = 0; shift < 64; shift += 7) {
      if (done()) fail("a truncated number");
      const auto byte = static_cast<unsigned char>(data_[pos_++]);
      v |= static_cast<uint64_t>(byte & 0x7F) << shift;
      if (!(byte & 0x80)) return v;
    }
    fail("a number longer than 10 bytes");
  }
  std::string_view bytes() {
    const uint64_t n = varint();
    if (n > data_.size() - pos_) fail("a field of " + std::to_string(n) + " bytes running past the end of the file");
    auto v = data_.substr(pos_, n);
    pos_ += n;
    return v;
  }
  float fixed32_float() {
    if (data_.size() - pos_ < 4) fail("a truncated 4-byte field");
    uint32_t bits = 0;
    for (int i = 0; i < 4; ++i) bits |= static_cast<uint32_t>(static_cast<unsigned char>(data_[pos_ + i])) << (8 * i);
    pos_ += 4;
    float f;
    std::memcpy(&f, &bits, 4);
    return f;
  }
  void skip(int wire) {
    if (wire == 0)
      varint();
    else if (wire == 2)
      bytes();
    else {
      const size_t n = wire == 1 ? 8 : 4;
      if (data_.size() - pos_ < n) fail("a truncated field");
      pos_ += n;
    }
  }
  // The byte offset in the whole file of `inner`, a view into this reader's data.
  size_t offset_of(std::string_view inner) const { return base_ + static_cast<size_t>(inner.data() - data_.data()); }
  void expect(int wire, int want, uint32_t field, const char* message) {
    if (wire != want)
      fail(std::string(message) + " field " + std::to_string(field) + " with wire type " + std::to_string(wire) +
           " (want " + std::to_string(want) + ")");
  }
  [[noreturn]] void fail(const std::string& what) const {
    throw Error(source_ + " is not a valid SentencePiece model: " + what + " at byte " + std::to_string(base_ + pos_) +
                "; download the tokenizer folder again or train one with `hoigpt lm train-spm`");
  }

 private:
  std::string_view data_;
  size_t base_;
  const std::string& source_;
  size_t pos_ = 0;
};

// ---- darts-clone double array ---------------------------------------------------------------

// Darts::DoubleArray::commonPrefixSearch over `units`: the value and length of every key that is a
// prefix of `key`, shortest first. Bounds-checked, as the units come from a file.
template <typename Fn>
void common_prefix_search(const std::vector<uint32_t>& units, std::string_view key, Fn&& on_match) {
  auto offset = [](uint32_t u) { return (u >> 10) << ((u & (1u << 9)) >> 6); };
  auto label = [](uint32_t u) { return u & ((1u << 31) | 0xFFu); };
  auto has_leaf = [](uint32_t u) { return ((u >> 8) & 1) == 1; };
  if (units.empty()) return;
  size_t node = offset(units[0]);
  for (size_t i = 0; i < key.size(); ++i) {
    const auto c = static_cast<unsigned char>(key[i]);
    node ^= c;
    if (node >= units.size()) return;
    const uint32_t unit = units[node];
    if (label(unit) != c) return;
    node ^= offset(unit);
    if (node >= units.size()) return;
    if (has_leaf(unit)) on_match(units[node] & ((1u << 31) - 1), i + 1);
  }
}

}  // namespace

// ---- parsing --------------------------------------------------------------------------------

SentencePieceModel SentencePieceModel::from_bytes(const std::string& bytes, const std::string& source) {
  SentencePieceModel m;
  std::string_view charsmap;
  int model_type = 1;
  bool whitespace_as_suffix = false;
  WireReader model(bytes, 0, source);
  while (!model.done()) {
    auto [field, wire] = model.tag();
    if (field == 1) {  // repeated SentencePiece pieces
      model.expect(wire, 2, field, "a piece");
      auto body = model.bytes();
      WireReader r(body, model.offset_of(body), source);
      Piece p;
      while (!r.done()) {
        auto [f, w] = r.tag();
        if (f == 1)
          r.expect(w, 2, f, "a piece's text"), p.text = std::string(r.bytes());
        else if (f == 2)
          r.expect(w, 5, f, "a piece's score"), p.score = r.fixed32_float();
        else if (f == 3) {
          r.expect(w, 0, f, "a piece's type");
          const auto t = r.varint();
          if (t < 1 || t > 6)
            r.fail("piece " + std::to_string(m.pieces_.size()) + " of unknown type " + std::to_string(t));
          p.type = static_cast<PieceType>(t);
        } else
          r.skip(w);
      }
      m.pieces_.push_back(std::move(p));
    } else if (field == 2) {  // TrainerSpec
      model.expect(wire, 2, field, "the trainer spec");
      auto body = model.bytes();
      WireReader r(body, model.offset_of(body), source);
      while (!r.done()) {
        auto [f, w] = r.tag();
        if (f == 3)
          r.expect(w, 0, f, "model_type"), model_type = static_cast<int>(r.varint());
        else if (f == 24)
          r.expect(w, 0, f, "treat_whitespace_as_suffix"), whitespace_as_suffix = r.varint() != 0;
        else if (f == 35)
          r.expect(w, 0, f, "byte_fallback"), m.byte_fallback_ = r.varint() != 0;
        else if (f == 44)
          r.expect(w, 2, f, "unk_surface"), m.unk_surface_ = std::string(r.bytes());
        else
          r.skip(w);
      }
    } else if (field == 3 || field == 5) {  // NormalizerSpec, denormalizer NormalizerSpec
      model.expect(wire, 2, field, "a normalizer spec");
      auto body = model.bytes();
      WireReader r(body, model.offset_of(body), source);
      std::string_view map;
      bool prefix = true, extra = true, escape = true;
      while (!r.done()) {
        auto [f, w] = r.tag();
        if (f == 2)
          r.expect(w, 2, f, "precompiled_charsmap"), map = r.bytes();
        else if (f == 3)
          r.expect(w, 0, f, "add_dummy_prefix"), prefix = r.varint() != 0;
        else if (f == 4)
          r.expect(w, 0, f, "remove_extra_whitespaces"), extra = r.varint() != 0;
        else if (f == 5)
          r.expect(w, 0, f, "escape_whitespaces"), escape = r.varint() != 0;
        else
          r.skip(w);
      }
      if (field == 3) {
        charsmap = map;
        m.add_dummy_prefix_ = prefix;
        m.remove_extra_whitespaces_ = extra;
        m.escape_whitespaces_ = escape;
      } else if (!map.empty()) {
        throw Error(source +
                    " has a denormalization rule, which hoigpt does not apply; use a model without one (T5's "
                    "spiece.model or `hoigpt lm train-spm`)");
      }
    } else {
      model.skip(wire);
    }
  }

  const char* const fix = "; download the tokenizer folder again or train one with `hoigpt lm train-spm`";
  static const char* const kTypes[] = {"", "unigram", "BPE", "word", "char"};
  check(model_type == 1, source + " is a " + (model_type >= 1 && model_type <= 4 ? kTypes[model_type] : "unknown") +
                             " SentencePiece model; hoigpt reads unigram models (T5's) only");
  check(!whitespace_as_suffix,
        source + " treats whitespace as a suffix, which hoigpt does not support; use a model with the default");
  check(!m.pieces_.empty(), source + " is not a valid SentencePiece model: it has no pieces" + fix);

  m.min_score_ = FLT_MAX;
  // SentencePiece starts the maximum at FLT_MIN (the smallest positive float), not at -FLT_MAX;
  // user-defined pieces score length * max - 0.1, so the same start gives the same segmentation.
  m.max_score_ = FLT_MIN;
  std::fill(std::begin(m.byte_ids_), std::end(m.byte_ids_), -1);
  for (int i = 0; i < m.size(); ++i) {
    const auto& p = m.pieces_[i];
    const std::string where = source + " piece " + std::to_string(i);
    check(!p.text.empty() && p.text.find('\0') == std::string::npos,
          where + " is empty or holds a NUL byte, which SentencePiece forbids" + fix);
    check(m.piece_ids_.emplace(p.text, i).second, where + " '" + p.text + "' is defined twice" + fix);
    switch (p.type) {
      case PieceType::normal:
        m.min_score_ = std::min(m.min_score_, p.score);
        m.max_score_ = std::max(m.max_score_, p.score);
        break;
      case PieceType::unknown:
        check(m.unk_id_ < 0, where + " is a second unknown piece" + fix);
        m.unk_id_ = i;
        break;
      case PieceType::user_defined: m.user_defined_.push_back(p.text); break;
      case PieceType::byte: {
        unsigned byte = 0;
        char tail = 0;
        check(m.byte_fallback_, where + " is a byte piece but byte_fallback is off" + fix);
        check(p.text.size() == 6 && std::sscanf(p.text.c_str(), "<0x%2X%c", &byte, &tail) == 2 && tail == '>',
              where + " '" + p.text + "' is not a byte piece <0xXX>" + fix);
        m.byte_ids_[byte] = i;
        break;
      }
      default: break;
    }
  }
  check(m.unk_id_ >= 0, source + " is not a valid SentencePiece model: it has no unknown piece" + fix);
  if (m.byte_fallback_)
    check(std::find(std::begin(m.byte_ids_), std::end(m.byte_ids_), -1) == std::end(m.byte_ids_),
          source + " uses byte_fallback but lacks some of the 256 byte pieces" + fix);

  // Normal, user-defined and unused pieces are found in text (unused ones then skipped).
  for (int i = 0; i < m.size(); ++i) {
    const auto t = m.pieces_[i].type;
    if (t != PieceType::normal && t != PieceType::user_defined && t != PieceType::unused) continue;
    int node = 0;
    for (unsigned char c : m.pieces_[i].text) {
      const uint64_t key = (static_cast<uint64_t>(node) << 8) | c;
      auto it = m.trie_edges_.find(key);
      if (it == m.trie_edges_.end()) {
        it = m.trie_edges_.emplace(key, static_cast<int>(m.trie_ids_.size())).first;
        m.trie_ids_.push_back(-1);
      }
      node = it->second;
    }
    m.trie_ids_[node] = i;
  }

  // precompiled_charsmap: <uint32 little-endian size of the trie><double array><replacements>.
  if (!charsmap.empty()) {
    uint32_t trie_size = 0;
    for (int i = 0; i < 4 && i < static_cast<int>(charsmap.size()); ++i)
      trie_size |= static_cast<uint32_t>(static_cast<unsigned char>(charsmap[i])) << (8 * i);
    check(
        charsmap.size() > 4 && trie_size < charsmap.size() - 4 && trie_size % 4 == 0,
        source + " is not a valid SentencePiece model: its normalization rule (precompiled_charsmap) is broken" + fix);
    m.charsmap_units_.resize(trie_size / 4);
    for (size_t u = 0; u < m.charsmap_units_.size(); ++u) {
      uint32_t v = 0;
      for (int i = 0; i < 4; ++i)
        v |= static_cast<uint32_t>(static_cast<unsigned char>(charsmap[4 + 4 * u + i])) << (8 * i);
      m.charsmap_units_[u] = v;
    }
    m.charsmap_normalized_ = std::string(charsmap.substr(4 + trie_size));
  }
  return m;
}

std::optional<int64_t> SentencePieceModel::piece_to_id(std::string_view piece) const {
  auto it = piece_ids_.find(std::string(piece));
  if (it == piece_ids_.end()) return std::nullopt;
  return it->second;
}

int SentencePieceModel::trie_child(int node, unsigned char byte) const {
  auto it = trie_edges_.find((static_cast<uint64_t>(node) << 8) | byte);
  return it == trie_edges_.end() ? -1 : it->second;
}

// ---- normalisation --------------------------------------------------------------------------

std::pair<std::string_view, size_t> SentencePieceModel::normalize_prefix(std::string_view input) const {
  // User-defined pieces pass through unnormalised, longest first.
  size_t user_len = 0;
  for (const auto& s : user_defined_)
    if (s.size() > user_len && input.substr(0, s.size()) == s) user_len = s.size();
  if (user_len > 0) return {input.substr(0, user_len), user_len};

  size_t longest = 0;
  uint32_t value = 0;
  common_prefix_search(charsmap_units_, input, [&](uint32_t v, size_t len) {
    if (len > longest) longest = len, value = v;
  });
  if (longest > 0) {
    if (value >= charsmap_normalized_.size()) return {std::string_view(), longest};  // a broken rule maps to nothing
    const char* s = charsmap_normalized_.data() + value;
    return {std::string_view(s, strnlen(s, charsmap_normalized_.size() - value)), longest};
  }
  size_t len = 1;
  // A malformed byte becomes U+FFFD and is consumed alone.
  if (!valid_utf8_prefix(input, &len)) return {std::string_view(kReplacementChar, 3), 1};
  return {input.substr(0, len), len};
}

std::string SentencePieceModel::normalize(std::string_view input) const {
  std::string out;
  if (remove_extra_whitespaces_) {  // leading characters that normalise to a space
    while (!input.empty()) {
      auto p = normalize_prefix(input);
      if (p.first != " ") break;
      input.remove_prefix(p.second);
    }
  }
  if (input.empty()) return out;
  const std::string_view space = escape_whitespaces_ ? std::string_view(kSpaceSymbol, 3) : std::string_view(" ");
  if (add_dummy_prefix_) out += space;
  bool prev_space = remove_extra_whitespaces_;
  while (!input.empty()) {
    auto [sp, consumed] = normalize_prefix(input);
    while (prev_space && !sp.empty() && sp.front() == ' ') sp.remove_prefix(1);
    if (!sp.empty()) {
      for (char c : sp) {
        if (c == ' ' && escape_whitespaces_)
          out += kSpaceSymbol;
        else
          out += c;
      }
      prev_space = sp.back() == ' ';
    }
    input.remove_prefix(consumed);
    if (!remove_extra_whitespaces_) prev_space = false;
  }
  if (remove_extra_whitespaces_)
    while (out.size() >= space.size() && std::string_view(out).substr(out.size() - space.size()) == space)
      out.resize(out.size() - space.size());
  return out;
}

// ---- encode / decode ------------------------------------------------------------------------

std::vector<int64_t> SentencePieceModel::encode(std::string_view text) const {
  const std::string normalized = normalize(text);
  const int n = static_cast<int>(normalized.size());
  if (n == 0) return {};
  // Best path ending at each byte position (EncodeOptimized): the pieces starting at every
  // character, an unk of one character where no single-character piece exists. Scores are floats
  // and a later path must be strictly better, as in SentencePiece, so ties resolve the same way.
  struct Best {
    int64_t id = -1;
    float score = 0.0f;
    int starts_at = -1;
  };
  std::vector<Best> best(n + 1);
  const float unk_score = min_score_ - 10.0f;  // kUnkPenalty
  auto offer = [&](int end, int start, int64_t id, float score) {
    auto& b = best[end];
    if (b.starts_at == -1 || score > b.score) b = {id, score, start};
  };
  for (int start = 0; start < n;) {
    const int mblen =
        std::min<int>(static_cast<int>(one_char_len(static_cast<unsigned char>(normalized[start]))), n - start);
    const float here = best[start].score;
    bool has_single = false;
    int node = 0;
    for (int k = start; k < n; ++k) {
      node = trie_child(node, static_cast<unsigned char>(normalized[k]));
      if (node < 0) break;
      const int64_t id = trie_ids_[node];
      if (id < 0 || pieces_[id].type == PieceType::unused) continue;
      const int length = k + 1 - start;
      const float s = pieces_[id].type == PieceType::user_defined ? static_cast<float>(length * max_score_ - 0.1)
                                                                  : pieces_[id].score;
      offer(k + 1, start, id, s + here);
      if (length == mblen) has_single = true;
    }
    if (!has_single) offer(start + mblen, start, unk_id_, unk_score + here);
    start += mblen;
  }
  std::vector<std::pair<int64_t, int>> path;  // (id, start)
  for (int end = n; end > 0; end = best[end].starts_at) path.emplace_back(best[end].id, best[end].starts_at);
  std::reverse(path.begin(), path.end());

  std::vector<int64_t> ids;
  bool prev_unk = false;
  for (size_t i = 0; i < path.size(); ++i) {
    const auto [id, start] = path[i];
    const bool unk = id == unk_id_;
    if (unk && byte_fallback_) {
      const int end = i + 1 < path.size() ? path[i + 1].second : n;
      for (int k = start; k < end; ++k) ids.push_back(byte_ids_[static_cast<unsigned char>(normalized[k])]);
    } else if (!(unk && prev_unk)) {  // a run of unknown characters is one unk
      ids.push_back(id);
    }
    prev_unk = unk;
  }
  return ids;
}

std::string SentencePieceModel::decode(const std::vector<int64_t>& ids) const {
  std::string text, bytes;
  // Byte pieces gather into UTF-8; a malformed byte shows as U+FFFD.
  auto flush_bytes = [&] {
    for (size_t at = 0; at < bytes.size();) {
      size_t len = 1;
      if (valid_utf8_prefix(std::string_view(bytes).substr(at), &len))
        text.append(bytes, at, len);
      else
        text += kReplacementChar;
      at += len;
    }
    bytes.clear();
  };
  // A leading "▁" is the dummy prefix (or a space the encoder would have removed) and is dropped:
  // the first one only, or every one before the first character when extra whitespace is removed.
  bool at_start = true, prefix_dropped = false;
  for (int64_t id : ids) {
    check(id >= 0 && id < size(),
          "SentencePiece id " + std::to_string(id) + " is outside [0, " + std::to_string(size()) + ")");
    const auto& p = pieces_[id];
    if (p.type == PieceType::byte) {
      unsigned byte = 0;
      std::sscanf(p.text.c_str(), "<0x%2X>", &byte);
      bytes += static_cast<char>(byte);
      continue;
    }
    flush_bytes();
    if (prefix_dropped || !text.empty()) at_start = false;
    prefix_dropped = false;
    if (p.type == PieceType::control) continue;
    if (p.type == PieceType::unknown) {
      text += unk_surface_;
      continue;
    }
    std::string_view piece = p.text;
    if (at_start && (add_dummy_prefix_ || remove_extra_whitespaces_) && piece.substr(0, 3) == kSpaceSymbol) {
      piece.remove_prefix(3);
      prefix_dropped = !remove_extra_whitespaces_;
    }
    for (size_t at = 0; at < piece.size();) {
      if (piece.substr(at, 3) == kSpaceSymbol)
        text += ' ', at += 3;
      else
        text += piece[at++];
    }
  }
  flush_bytes();
  return text;
}

std::vector<std::string> SentencePieceModel::encode_pieces(std::string_view text) const {
  std::vector<std::string> out;
  for (int64_t id : encode(text)) out.push_back(pieces_[id].text);
  return out;
}

// ---- training -------------------------------------------------------------------------------

namespace {

// spm_train's error without the source locations it prefixes ("spm_train_main.cc(275)
// [_status.ok()] Internal: ./src/trainer_interface.cc(660) [...] "), which say nothing to a user.
std::string spm_train_message(const std::string& log) {
  std::string line;
  std::istringstream in(log);
  for (std::string l; std::getline(in, l);)
    if (!l.empty() && l.rfind("Program terminated", 0) != 0) line = l;  // the last line is the error
  static const std::regex location(R"(^\S+\(\d+\) \[[^\]]*\] )"), code(R"(^[A-Z][A-Za-z ]*: )");
  for (int i = 0; i < 3; ++i) line = std::regex_replace(std::regex_replace(line, location, ""), code, "");
  return line.empty() ? "it exited without a message" : line;
}

// Removes a temporary folder however the function leaves.
struct TempDir {
  std::string path;
  ~TempDir() {
    std::error_code ec;
    std::filesystem::remove_all(path, ec);
  }
};

}  // namespace

void train_unigram(const std::string& input_file, int vocab_size, const std::string& model_path, uint64_t seed) {
  namespace fs = std::filesystem;
  check(fs::is_regular_file(input_file),
        "SentencePiece training input " + input_file + " does not exist; give a text file with one sentence per line");
  {
    std::ifstream in(input_file);
    bool any = false;
    for (std::string line; !any && std::getline(in, line);)
      any = line.find_first_not_of(" \t\r\f\v") != std::string::npos;
    check(any, "SentencePiece training input " + input_file + " has no text; give a file with one sentence per line");
  }
  check(input_file.find(',') == std::string::npos, "SentencePiece training input " + input_file +
                                                       " has a comma in its path, which spm_train reads as a list of "
                                                       "files; move or rename the file");
  check(vocab_size > 3, "--vocab " + std::to_string(vocab_size) +
                            " is too small: the vocabulary needs <pad>, </s>, <unk> and at least one piece");
  check(model_path.size() > 6 && model_path.compare(model_path.size() - 6, 6, ".model") == 0,
        "train_unigram: the output must end in .model, got " + model_path);

  std::string dir = (fs::temp_directory_path() / "hoigpt-spm-XXXXXX").string();
  check(::mkdtemp(dir.data()) != nullptr,
        "cannot create a temporary folder in " + fs::temp_directory_path().string() + ": " + std::strerror(errno));
  TempDir cleanup{dir};
  // spm_train records its --input and --model_prefix in the model, so it runs inside the
  // temporary folder on a copy of the input with fixed names: the same text gives byte-identical
  // models wherever it lies, and no model names a folder of the machine that trained it.
  const std::string log = dir + "/spm_train.log";
  {
    std::error_code ec;
    fs::copy_file(input_file, fs::path(dir) / "input.txt", ec);
    check(!ec, "cannot copy the SentencePiece training input " + input_file + " to " + dir + ": " + ec.message());
  }
  // T5's special pieces and ids; every character of the text kept (no <unk> for rare letters);
  // one thread, because the unigram EM sums per-thread statistics and the model would depend on
  // the count.
  std::vector<std::string> args = {"spm_train",
                                   "--input=input.txt",
                                   "--model_prefix=spm",
                                   "--model_type=unigram",
                                   "--vocab_size=" + std::to_string(vocab_size),
                                   "--pad_id=0",
                                   "--eos_id=1",
                                   "--unk_id=2",
                                   "--bos_id=-1",
                                   "--pad_piece=<pad>",
                                   "--eos_piece=</s>",
                                   "--unk_piece=<unk>",
                                   "--character_coverage=1.0",
                                   "--hard_vocab_limit=true",
                                   "--num_threads=1",
                                   "--random_seed=" + std::to_string(static_cast<uint32_t>(seed)),
                                   "--minloglevel=1"};
  std::vector<char*> argv;
  for (auto& a : args) argv.push_back(a.data());
  argv.push_back(nullptr);
  posix_spawn_file_actions_t actions;
  posix_spawn_file_actions_init(&actions);
  posix_spawn_file_actions_addchdir_np(&actions, dir.c_str());
  posix_spawn_file_actions_addopen(&actions, 1, "/dev/null", O_WRONLY, 0);
  posix_spawn_file_actions_addopen(&actions, 2, log.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
  pid_t pid = 0;
  const int rc = posix_spawnp(&pid, "spm_train", &actions, nullptr, argv.data(), environ);
  posix_spawn_file_actions_destroy(&actions);
  check(rc != ENOENT, "spm_train (Debian package `sentencepiece`) is not installed; run `make setup`");
  check(rc == 0, std::string("cannot run spm_train: ") + std::strerror(rc));
  int status = 0;
  while (::waitpid(pid, &status, 0) < 0 && errno == EINTR) {}
  if (!WIFEXITED(status) || WEXITSTATUS(status) != 0) {
    const auto msg = spm_train_message(fs::exists(log) ? hoi::read_file(log) : "");
    const bool vocab = msg.find("ocabulary size") != std::string::npos;
    throw Error("spm_train could not train a vocabulary of " + std::to_string(vocab_size) + " pieces on " + input_file +
                ": " + msg + (vocab ? " Choose a --vocab that fits the text." : ""));
  }
  hoi::write_file_atomic(model_path, hoi::read_file(dir + "/spm.model"));
}

}  // namespace hoi::lm
