// A whole number read from text the way every reader of hoigpt checks one: all of `text` must be
// the number (std::stoll's syntax: leading blanks and a sign allowed), or there is none.
#pragma once
#include <cstdint>
#include <optional>
#include <stdexcept>
#include <string>

namespace hoi {

inline std::optional<int64_t> whole_number(const std::string& text) {
  size_t used = 0;
  int64_t v = 0;
  try {
    v = std::stoll(text, &used);
  } catch (const std::exception&) {
    return std::nullopt;
  }
  if (used == 0 || used != text.size()) return std::nullopt;
  return v;
}

}  // namespace hoi
