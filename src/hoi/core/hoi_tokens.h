// The HOI token contract shared by the tokenizer and the language model: token names, the window
// order (left hand, right hand, object per 4-frame window), the text form "<hoi> <hand_12>
// <hand_507> <obj_3> … </hoi>" and its parser, the HOI vocabulary of an LM and the stream
// validator. One owner, so the tokenizer's corpora, the LM's added tokens and its grammar agree.
#pragma once
#include <torch/types.h>

#include <cstdint>
#include <functional>
#include <optional>
#include <string>
#include <vector>

namespace hoi {

inline constexpr const char* kHoiOpen = "<hoi>";
inline constexpr const char* kHoiClose = "</hoi>";
inline constexpr const char* kHoiMask = "<hoi_mask>";
// Streams of a window, in order.
inline constexpr int kWindowStreams = 3;
enum HoiStream : int { kLeftHand = 0, kRightHand = 1, kObjectStream = 2 };

std::string hand_token(int64_t code);    // "<hand_12>"
std::string object_token(int64_t code);  // "<obj_3>"
// <hoi>, </hoi>, <hoi_mask>, <hand_0>…<hand_{hand_codes-1}>, <obj_0>…<obj_{object_codes-1}>: the
// tokens an LM vocabulary adds, in this order.
std::vector<std::string> hoi_token_names(int64_t hand_codes, int64_t object_codes);

// The text form of ids [T', 3] (left hand, right hand, object per window); a code < 0 is written
// as <hoi_mask> (a prompt's hidden part).
std::string hoi_text(const torch::Tensor& ids);
// Parses the text form back into ids [T', 3]; a malformed stream (missing <hoi> or </hoi>, a
// token out of place or out of range, an incomplete window, an empty stream) is an error that
// names the token and its position.
torch::Tensor parse_hoi_text(const std::string& text, int64_t hand_codes, int64_t object_codes);

// Ids of the HOI tokens in an LM vocabulary.
struct HoiVocab {
  int64_t open = -1;        // <hoi>
  int64_t close = -1;       // </hoi>
  int64_t mask = -1;        // <hoi_mask> (an input-side token, never generated inside a stream)
  int64_t hand_first = -1;  // <hand_0>
  int64_t hand_count = 0;
  int64_t object_first = -1;  // <obj_0>
  int64_t object_count = 0;
  int64_t eos = 1;
  bool is_hand(int64_t id) const { return id >= hand_first && id < hand_first + hand_count; }
  bool is_object(int64_t id) const { return id >= object_first && id < object_first + object_count; }
  // Looks the tokens up by name (`<hoi>`, `<hand_0>` …); throws hoi::Error when one is missing or the
  // code tokens are not consecutive.
  static HoiVocab lookup(const std::function<std::optional<int64_t>(const std::string&)>& id_of, int64_t eos);

  // LM ids of a stream: <hoi>, then per window of codes [T', 3] the left, right and object
  // tokens, then </hoi>. A masked window (codes < 0 in every stream) becomes three <hoi_mask>;
  // a window with only its hand codes < 0 becomes <hoi_mask> <hoi_mask> <obj_k>.
  std::vector<int64_t> stream(const torch::Tensor& codes) const;
  // Codes [T', 3] of the stream tokens between <hoi> and </hoi> (both optional in `ids`); an
  // error names what is out of place (ids must pass hoi_stream_error first).
  torch::Tensor codes(const std::vector<int64_t>& ids) const;
};

// Where HOI streams may appear in an LM output.
enum class HoiMode {
  kFree,     // text with any number of <hoi> … </hoi> spans
  kHoiOnly,  // exactly one <hoi> … </hoi>, then eos (text -> HOI tasks)
};

// Why `ids` is not a valid HOI output ("" when it is): inside <hoi> … </hoi> the tokens go hand,
// hand, object per window, </hoi> closes only after a whole (and at least one) window, code tokens
// appear only inside a stream. A stream cut by the end of `ids` is valid unless `complete`.
std::string hoi_stream_error(const std::vector<int64_t>& ids, const HoiVocab& v, HoiMode mode, bool complete);

}  // namespace hoi
