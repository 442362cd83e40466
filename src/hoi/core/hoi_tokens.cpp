#include "hoi/core/hoi_tokens.h"

#include <ATen/ATen.h>

#include <sstream>

#include "hoi/core/error.h"

namespace hoi {

std::string hand_token(int64_t code) { return "<hand_" + std::to_string(code) + ">"; }
std::string object_token(int64_t code) { return "<obj_" + std::to_string(code) + ">"; }

std::vector<std::string> hoi_token_names(int64_t hand_codes, int64_t object_codes) {
  check(hand_codes >= 0 && object_codes >= 0, "HOI token counts " + std::to_string(hand_codes) + "," +
                                                  std::to_string(object_codes) + " must not be negative");
  std::vector<std::string> t = {kHoiOpen, kHoiClose, kHoiMask};
  for (int64_t i = 0; i < hand_codes; ++i) t.push_back(hand_token(i));
  for (int64_t i = 0; i < object_codes; ++i) t.push_back(object_token(i));
  return t;
}

std::string hoi_text(const torch::Tensor& ids) {
  check(ids.dim() == 2 && ids.size(1) == 3, "hoi_text: expects ids [windows, 3] (left, right, object)");
  auto a = ids.to(torch::kLong).contiguous();
  auto acc = a.accessor<int64_t, 2>();
  std::string s = "<hoi>";
  for (int64_t t = 0; t < a.size(0); ++t) {
    for (int k = 0; k < kWindowStreams; ++k) {
      const int64_t code = acc[t][k];
      s += " " + (code < 0 ? std::string(kHoiMask) : k == kObjectStream ? object_token(code) : hand_token(code));
    }
  }
  return s + " </hoi>";
}

torch::Tensor parse_hoi_text(const std::string& text, int64_t hand_codes, int64_t object_codes) {
  std::istringstream in(text);
  std::vector<std::string> toks;
  for (std::string t; in >> t;) toks.push_back(t);
  auto where = [&](size_t i) {
    return "HOI token " + std::to_string(i) + " ('" + (i < toks.size() ? toks[i] : "") + "')";
  };
  if (toks.empty() || toks.front() != "<hoi>")
    throw Error("HOI token stream must start with <hoi>" +
                (toks.empty() ? std::string(" (it is empty)") : ", not '" + toks.front() + "'"));
  std::vector<int64_t> ids;
  size_t i = 1;
  for (; i < toks.size() && toks[i] != "</hoi>"; ++i) {
    const int pos = static_cast<int>(ids.size() % 3);
    const std::string prefix = pos == 2 ? "<obj_" : "<hand_";
    const auto& t = toks[i];
    if (t.rfind(prefix, 0) != 0 || t.back() != '>')
      throw Error(where(i) + ": expected a " + prefix + "N> token (windows are left hand, right hand, object)");
    const std::string num = t.substr(prefix.size(), t.size() - prefix.size() - 1);
    if (num.empty() || num.size() > 9 || num.find_first_not_of("0123456789") != std::string::npos)
      throw Error(where(i) + ": the code id is not a number");
    const int64_t id = std::stoll(num), limit = pos == 2 ? object_codes : hand_codes;
    if (id >= limit)
      throw Error(where(i) + ": code " + num + " is outside the codebook of " + std::to_string(limit) + " codes");
    ids.push_back(id);
  }
  if (i >= toks.size()) throw Error("HOI token stream has no closing </hoi>");
  if (i + 1 != toks.size()) throw Error(where(i + 1) + ": nothing may follow </hoi>");
  if (ids.empty()) throw Error("HOI token stream holds no window between <hoi> and </hoi>");
  if (ids.size() % 3 != 0)
    throw Error("HOI token stream ends inside a window: " + std::to_string(ids.size()) +
                " ids, not a multiple of 3 (left hand, right hand, object)");
  return torch::tensor(ids, torch::kLong).view({-1, 3});
}

HoiVocab HoiVocab::lookup(const std::function<std::optional<int64_t>(const std::string&)>& id_of, int64_t eos) {
  HoiVocab v;
  v.eos = eos;
  auto need = [&](const std::string& t) {
    auto id = id_of(t);
    check(id.has_value(),
          "the text tokenizer has no '" + t + "' token; add the HOI tokens (TextTokenizer::hoi_tokens) first");
    return *id;
  };
  v.open = need("<hoi>");
  v.close = need("</hoi>");
  v.mask = need("<hoi_mask>");
  auto run = [&](const std::string& stem, int64_t& first, int64_t& count) {
    first = need("<" + stem + "_0>");
    count = 0;
    while (auto id = id_of("<" + stem + "_" + std::to_string(count) + ">")) {
      check(*id == first + count, "HOI token <" + stem + "_" + std::to_string(count) + "> has id " +
                                      std::to_string(*id) + ", expected " + std::to_string(first + count) +
                                      ": the code tokens must be consecutive");
      ++count;
    }
  };
  run("hand", v.hand_first, v.hand_count);
  run("obj", v.object_first, v.object_count);
  return v;
}

std::vector<int64_t> HoiVocab::stream(const torch::Tensor& codes) const {
  check(codes.dim() == 2 && codes.size(1) == kWindowStreams,
        "HOI stream: expects codes [windows, 3] (left, right, object)");
  auto c = codes.to(torch::kLong).contiguous();
  auto a = c.accessor<int64_t, 2>();
  std::vector<int64_t> ids{open};
  for (int64_t t = 0; t < c.size(0); ++t) {
    for (int k = 0; k < kWindowStreams; ++k) {
      const int64_t code = a[t][k];
      const int64_t count = k == kObjectStream ? object_count : hand_count;
      check(code < count, "HOI stream: code " + std::to_string(code) + " of window " + std::to_string(t) +
                              " is outside the codebook of " + std::to_string(count));
      ids.push_back(code < 0 ? mask : (k == kObjectStream ? object_first : hand_first) + code);
    }
  }
  ids.push_back(close);
  return ids;
}

torch::Tensor HoiVocab::codes(const std::vector<int64_t>& ids) const {
  std::vector<int64_t> out;
  for (size_t i = 0; i < ids.size(); ++i) {
    const int64_t id = ids[i];
    if (id == open || id == close || id == eos) continue;
    const bool object_slot = out.size() % kWindowStreams == kObjectStream;
    if (object_slot ? is_object(id) : is_hand(id)) {
      out.push_back(id - (object_slot ? object_first : hand_first));
    } else {
      throw Error("HOI stream: token id " + std::to_string(id) + " at position " + std::to_string(i) + " is not a " +
                  (object_slot ? "object" : "hand") + " code token (windows are left hand, right hand, object)");
    }
  }
  check(!out.empty() && out.size() % kWindowStreams == 0,
        "HOI stream: " + std::to_string(out.size()) + " code tokens do not make whole windows of 3");
  return torch::tensor(out, torch::kLong).view({-1, kWindowStreams});
}

std::string hoi_stream_error(const std::vector<int64_t>& ids, const HoiVocab& v, HoiMode mode, bool complete) {
  bool inside = false;
  int64_t pos = 0, streams = 0;
  for (size_t i = 0; i < ids.size(); ++i) {
    const int64_t id = ids[i];
    const std::string at = " at position " + std::to_string(i);
    if (mode == HoiMode::kHoiOnly && i == 0 && id != v.open) return "the output must start with <hoi>";
    if (mode == HoiMode::kHoiOnly && streams == 1 && !inside)
      return "token " + std::to_string(id) + " after </hoi>" + at;
    if (id == v.open) {
      if (inside) return "nested <hoi>" + at;
      inside = true;
      pos = 0;
      ++streams;
    } else if (id == v.close) {
      if (!inside) return "</hoi> without <hoi>" + at;
      if (pos == 0 || pos % 3 != 0) return "</hoi>" + at + " closes a partial window (hand, hand, object)";
      inside = false;
    } else if (v.is_hand(id)) {
      if (!inside) return "hand token outside <hoi> … </hoi>" + at;
      if (pos % 3 == 2) return "hand token where the window's object token belongs" + at;
      ++pos;
    } else if (v.is_object(id)) {
      if (!inside) return "object token outside <hoi> … </hoi>" + at;
      if (pos % 3 != 2) return "object token where a hand token belongs" + at;
      ++pos;
    } else if (id == v.mask) {
      return "<hoi_mask>" + at + " (an input-only token)";
    } else if (id == v.eos) {
      return "eos before the end" + at;
    } else {
      if (inside) return "text token " + std::to_string(id) + " inside <hoi> … </hoi>" + at;
      if (mode == HoiMode::kHoiOnly) return "text token " + std::to_string(id) + " in an HOI-only output" + at;
    }
  }
  if (complete && inside) return "the HOI stream is not closed with </hoi>";
  if (complete && mode == HoiMode::kHoiOnly && streams == 0) return "the output holds no HOI stream";
  return "";
}

}  // namespace hoi
