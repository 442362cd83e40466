// TextTokenizer: added tokens matched on a byte trie, the text between them encoded by the
// SentencePiece model (sentencepiece_model.h), and the Hugging Face T5Tokenizer folder format.
#include "hoi/lm/text_tokenizer.h"

#include <unistd.h>
#include <nlohmann/json.hpp>

#include <algorithm>
#include <atomic>
#include <filesystem>
#include <limits>

#include "hoi/core/error.h"
#include "hoi/core/files.h"
#include "hoi/core/hoi_tokens.h"
#include "hoi/core/json_file.h"

namespace fs = std::filesystem;

namespace hoi::lm {
namespace {

bool is_space(char c) { return c == ' ' || c == '\t' || c == '\n' || c == '\r' || c == '\f' || c == '\v'; }

std::string trim(const std::string& s) {
  size_t b = 0, e = s.size();
  while (b < e && is_space(s[b])) ++b;
  while (e > b && is_space(s[e - 1])) --e;
  return s.substr(b, e - b);
}

std::string extra_id_token(int i) { return "<extra_id_" + std::to_string(i) + ">"; }

const char* type_name(SentencePieceModel::PieceType t) {
  switch (t) {
    case SentencePieceModel::PieceType::normal: return "normal";
    case SentencePieceModel::PieceType::unknown: return "unknown";
    case SentencePieceModel::PieceType::control: return "control";
    case SentencePieceModel::PieceType::user_defined: return "user-defined";
    case SentencePieceModel::PieceType::unused: return "unused";
    case SentencePieceModel::PieceType::byte: return "byte";
  }
  return "?";
}

}  // namespace

// ---- construction ---------------------------------------------------------------------------

TextTokenizer TextTokenizer::from_serialized(const std::string& spiece_model_bytes, int extra_ids,
                                             const std::string& source) {
  check(extra_ids >= 0, "extra_ids " + std::to_string(extra_ids) + " of " + source + " is negative; use 0 or more");
  TextTokenizer t;
  t.sp_ = std::make_shared<const SentencePieceModel>(SentencePieceModel::from_bytes(spiece_model_bytes, source));
  t.model_bytes_ = spiece_model_bytes;
  t.extra_ids_ = extra_ids;
  const auto& sp = *t.sp_;
  // The LM and its data (padding masks, the end of a target, T5 checkpoints) assume T5's ids.
  using Type = SentencePieceModel::PieceType;
  const bool t5_ids =
      sp.size() > 3 && sp.type(0) == Type::control && sp.type(1) == Type::control && sp.type(2) == Type::unknown;
  if (!t5_ids) {
    std::string have;
    for (int id = 0; id < 3 && id < sp.size(); ++id)
      have += (id ? ", " : "") + std::to_string(id) + " '" + sp.piece(id) + "' (" + type_name(sp.type(id)) + ")";
    throw Error(source + " starts with pieces " + have + " of " + std::to_string(sp.size()) +
                "; hoigpt needs T5's layout: pad 0 and eos 1 (control), unk 2 (unknown), then the text pieces. "
                "Train one with `hoigpt lm train-spm`");
  }
  for (int id : {0, 1, 2}) t.index_token(sp.piece(id), id);
  for (int i = 0; i < extra_ids; ++i) {
    auto token = extra_id_token(i);
    t.index_token(token, t.extra_id(i));
    t.added_ids_[token] = t.extra_id(i);
  }
  return t;
}

TextTokenizer TextTokenizer::load(const std::string& dir) {
  check(fs::is_directory(dir),
        "text tokenizer folder " + dir +
            " does not exist; train one with `hoigpt lm train-spm` or download a T5 tokenizer folder");
  const auto model_path = (fs::path(dir) / "spiece.model").string();
  check(fs::exists(model_path), dir +
                                    " has no spiece.model, so it is not a text tokenizer folder; train one with "
                                    "`hoigpt lm train-spm` or download a T5 tokenizer folder");
  int extra_ids = 100;
  int64_t max_length = 512;
  // Every (token, id) the folder lists, by id: those beyond the base vocabulary become added
  // tokens, those inside it must match it (checked once the model is read).
  std::map<int64_t, std::pair<std::string, std::string>> listed;  // id → (token, file)
  auto list = [&](const std::string& token, int64_t id, const std::string& where) {
    auto [it, fresh] = listed.emplace(id, std::make_pair(token, where));
    check(fresh || it->second.first == token, where + ": tokens '" + it->second.first + "' and '" + token +
                                                  "' both have id " + std::to_string(id) +
                                                  "; give each token its own id");
  };

  const auto config_path = (fs::path(dir) / "tokenizer_config.json").string();
  if (fs::exists(config_path)) {
    auto c = read_json_file(config_path);
    check(c.is_object(), config_path + ": want a JSON object {\"extra_ids\": 100, …}");
    if (c.contains("extra_ids")) {
      const auto& e = c["extra_ids"];
      check(e.is_number_integer() && e.get<int64_t>() >= 0 && e.get<int64_t>() <= 100000,
            config_path + ": key \"extra_ids\" is " + e.dump() + "; want a whole number of sentinel tokens (T5: 100)");
      extra_ids = e.get<int>();
    }
    if (c.contains("model_max_length")) {
      const auto& m = c["model_max_length"];
      check(m.is_number() && m.get<double>() > 0,
            config_path + ": key \"model_max_length\" is " + m.dump() + "; want a positive number of tokens");
      // Hugging Face writes 1e30 for "no limit"; it does not fit an int64.
      max_length = m.get<double>() >= 9e18 ? std::numeric_limits<int64_t>::max() : m.get<int64_t>();
    }
    if (c.contains("added_tokens_decoder")) {  // newer Hugging Face folders: {"32100": {"content": "<hoi>", …}}
      const auto& d = c["added_tokens_decoder"];
      check(d.is_object(), config_path + ": key \"added_tokens_decoder\" is not an object {\"id\": {\"content\": …}}");
      for (const auto& [key, v] : d.items()) {
        const std::string where = config_path + " (key \"added_tokens_decoder\"." + key + ")";
        int64_t id = -1;
        try {
          size_t used = 0;
          id = std::stoll(key, &used);
          if (used != key.size()) id = -1;
        } catch (const std::exception&) {}
        check(id >= 0, where + ": the key is not a token id; want {\"32100\": {\"content\": \"<hoi>\"}}");
        check(v.is_object() && v.contains("content") && v["content"].is_string(),
              where + ": want an object with a string \"content\"");
        list(v["content"].get<std::string>(), id, config_path);
      }
    }
  }

  const auto added_path = (fs::path(dir) / "added_tokens.json").string();
  if (fs::exists(added_path)) {
    auto a = read_json_file(added_path);
    check(a.is_object(), added_path + ": want a JSON object {\"token\": id, …}");
    for (const auto& [token, v] : a.items()) {
      check(v.is_number_integer() && v.get<int64_t>() >= 0,
            added_path + ": key \"" + token + "\" has " + v.dump() + "; want a token id (a whole number >= 0)");
      list(token, v.get<int64_t>(), added_path);
    }
  }

  auto t = from_serialized(hoi::read_file(model_path), extra_ids, model_path);
  t.model_max_length_ = max_length;
  const int64_t base = t.sp_size() + extra_ids;
  for (const auto& [id, entry] : listed) {
    const auto& [token, where] = entry;
    auto have = t.token_id(token);
    if (id < base) {
      // Hugging Face also lists the specials and extra ids; they must be where T5 puts them.
      check(have && *have == id, where + ": token '" + token + "' has id " + std::to_string(id) +
                                     ", which collides with '" + t.id_to_token(id) + "' of the base vocabulary (" +
                                     std::to_string(t.sp_size()) + " pieces + " + std::to_string(extra_ids) +
                                     " extra ids); added tokens start at " + std::to_string(base));
      continue;
    }
    check(!have, where + ": token '" + token + "' has id " + std::to_string(id) + " but is already id " +
                     (have ? std::to_string(*have) : "") + "; list each token once");
    check(id == t.size(), where + ": token '" + token + "' has id " + std::to_string(id) + " but the next free id is " +
                              std::to_string(t.size()) + "; added tokens' ids follow one another from " +
                              std::to_string(base));
    t.add_tokens({token});
  }
  return t;
}

// ---- vocabulary -----------------------------------------------------------------------------

void TextTokenizer::index_token(const std::string& token, int64_t id) {
  int node = 0;
  for (unsigned char c : token) {
    auto it = trie_[node].next.find(c);
    if (it == trie_[node].next.end()) {
      trie_.emplace_back();
      it = trie_[node].next.emplace(c, static_cast<int>(trie_.size()) - 1).first;
    }
    node = it->second;
  }
  trie_[node].id = id;
}

int64_t TextTokenizer::sp_size() const { return sp_->size(); }

int64_t TextTokenizer::size() const { return sp_size() + extra_ids_ + static_cast<int64_t>(added_.size()); }

int64_t TextTokenizer::extra_id(int i) const {
  check(i >= 0 && i < extra_ids_, "<extra_id_" + std::to_string(i) + "> does not exist: this tokenizer has " +
                                      std::to_string(extra_ids_) + " extra ids (<extra_id_0> to <extra_id_" +
                                      std::to_string(extra_ids_ - 1) + ">)");
  return sp_size() + extra_ids_ - 1 - i;
}

std::optional<int64_t> TextTokenizer::token_id(const std::string& token) const {
  auto it = added_ids_.find(token);
  if (it != added_ids_.end()) return it->second;
  return sp_->piece_to_id(token);
}

std::string TextTokenizer::id_to_token(int64_t id) const {
  check(id >= 0 && id < size(),
        "token id " + std::to_string(id) + " is outside this tokenizer's vocabulary [0, " + std::to_string(size()) +
            ") (" + std::to_string(sp_size()) + " SentencePiece pieces + " + std::to_string(extra_ids_) +
            " extra ids + " + std::to_string(added_.size()) +
            " added tokens); decode with the tokenizer (and HOI tokens) the ids were made with");
  if (id < sp_size()) return sp_->piece(id);
  if (id < sp_size() + extra_ids_) return extra_id_token(static_cast<int>(sp_size() + extra_ids_ - 1 - id));
  return added_[id - sp_size() - extra_ids_];
}

int TextTokenizer::add_tokens(const std::vector<std::string>& tokens) {
  int added = 0;
  for (const auto& token : tokens) {
    // Whitespace next to an added token is dropped by encode, so it could never be matched.
    check(!token.empty() && trim(token) == token,
          "cannot add the token '" + token + "': a token must be non-empty and not start or end with whitespace");
    if (token_id(token)) continue;
    const int64_t id = size();
    added_.push_back(token);
    added_ids_[token] = id;
    index_token(token, id);
    ++added;
  }
  return added;
}

std::vector<std::string> TextTokenizer::hoi_tokens(int hand_codes, int object_codes) {
  return hoi_token_names(hand_codes, object_codes);
}

std::optional<HoiVocab> TextTokenizer::hoi_vocab() const {
  if (!token_id(kHoiOpen)) return std::nullopt;
  return HoiVocab::lookup([&](const std::string& t) { return token_id(t); }, eos_id());
}

// ---- encode / decode ------------------------------------------------------------------------

std::vector<int64_t> TextTokenizer::encode(const std::string& text, bool add_eos) const {
  std::vector<int64_t> ids;
  // Each stretch of text between added tokens is stripped at both ends and encoded on its own,
  // so SentencePiece starts it with "▁" as Hugging Face's (legacy) T5Tokenizer does.
  auto flush = [&](size_t from, size_t to) {
    auto segment = trim(text.substr(from, to - from));
    if (segment.empty()) return;
    for (int64_t id : sp_->encode(segment)) ids.push_back(id);
  };
  size_t segment_start = 0, pos = 0;
  while (pos < text.size()) {
    int node = 0;
    size_t match_len = 0;
    int64_t match_id = -1;
    for (size_t k = pos; k < text.size(); ++k) {  // longest match first
      auto it = trie_[node].next.find(static_cast<unsigned char>(text[k]));
      if (it == trie_[node].next.end()) break;
      node = it->second;
      if (trie_[node].id >= 0) {
        match_len = k + 1 - pos;
        match_id = trie_[node].id;
      }
    }
    if (match_id < 0) {
      ++pos;
      continue;
    }
    flush(segment_start, pos);
    ids.push_back(match_id);
    pos += match_len;
    segment_start = pos;
  }
  flush(segment_start, text.size());
  if (add_eos) ids.push_back(eos_id());
  return ids;
}

std::vector<std::string> TextTokenizer::encode_pieces(const std::string& text, bool add_eos) const {
  std::vector<std::string> pieces;
  for (int64_t id : encode(text, add_eos)) pieces.push_back(id_to_token(id));
  return pieces;
}

std::string TextTokenizer::decode(const std::vector<int64_t>& ids, bool skip_special) const {
  std::vector<std::string> parts;
  std::vector<int64_t> run;  // consecutive SentencePiece ids, decoded together
  auto push = [&](const std::string& s) {
    auto t = trim(s);
    if (!t.empty()) parts.push_back(t);
  };
  auto flush = [&] {
    if (!run.empty()) push(sp_->decode(run));
    run.clear();
  };
  const int64_t sp_n = sp_size();
  for (int64_t id : ids) {
    auto token = id_to_token(id);  // checks the range
    if (id < sp_n) {
      if (sp_->type(id) != SentencePieceModel::PieceType::control) run.push_back(id);
      continue;
    }
    if (id < sp_n + extra_ids_ && skip_special) continue;
    flush();
    push(token);
  }
  flush();
  std::string out;
  for (const auto& p : parts) out += (out.empty() ? "" : " ") + p;
  return out;
}

// ---- folders --------------------------------------------------------------------------------

void TextTokenizer::save(const std::string& dir) const {
  std::error_code ec;
  fs::create_directories(dir, ec);
  check(!ec, "cannot create the tokenizer folder " + dir + ": " + ec.message());
  std::vector<std::string> extras;
  for (int i = 0; i < extra_ids_; ++i) extras.push_back(extra_id_token(i));
  const auto pad = sp_->piece(0), eos = sp_->piece(1), unk = sp_->piece(2);
  // Hugging Face's T5Tokenizer keys, so transformers' AutoTokenizer reads the folder too.
  nlohmann::ordered_json config = {{"tokenizer_class", "T5Tokenizer"},
                                   {"model_max_length", model_max_length_},
                                   {"extra_ids", extra_ids_},
                                   {"eos_token", eos},
                                   {"pad_token", pad},
                                   {"unk_token", unk},
                                   {"additional_special_tokens", extras},
                                   {"sp_model_kwargs", nlohmann::json::object()}};
  nlohmann::ordered_json special = {
      {"eos_token", eos}, {"pad_token", pad}, {"unk_token", unk}, {"additional_special_tokens", extras}};
  nlohmann::ordered_json added = nlohmann::ordered_json::object();
  for (size_t i = 0; i < added_.size(); ++i) added[added_[i]] = sp_size() + extra_ids_ + static_cast<int64_t>(i);
  hoi::write_file_atomic((fs::path(dir) / "spiece.model").string(), model_bytes_);
  hoi::write_file_atomic((fs::path(dir) / "tokenizer_config.json").string(), config.dump(2) + "\n");
  hoi::write_file_atomic((fs::path(dir) / "special_tokens_map.json").string(), special.dump(2) + "\n");
  hoi::write_file_atomic((fs::path(dir) / "added_tokens.json").string(), added.dump(2) + "\n");
}

// ---- training -------------------------------------------------------------------------------

void train_sentencepiece(const std::string& input_file, int vocab_size, const std::string& out_dir, int extra_ids,
                         uint64_t seed) {
  check(extra_ids >= 0, "--extra-ids " + std::to_string(extra_ids) + " is negative; use 0 or more (T5: 100)");
  // Trained into a temporary file first, so that a failure leaves out_dir as it was.
  static std::atomic<int> calls{0};
  const auto tmp = (fs::temp_directory_path() /
                    ("hoigpt-spiece-" + std::to_string(::getpid()) + "-" + std::to_string(calls++) + ".model"))
                       .string();
  train_unigram(input_file, vocab_size, tmp, seed);
  auto bytes = hoi::read_file(tmp);
  fs::remove(tmp);
  TextTokenizer::from_serialized(bytes, extra_ids, (fs::path(out_dir) / "spiece.model").string()).save(out_dir);
}

}  // namespace hoi::lm
