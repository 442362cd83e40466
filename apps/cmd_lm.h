// What the `lm` command files share: comma-separated id lists and a model folder's tokenizer with
// the HOI tokens of --hoi-codes added.
#pragma once
#include <cstdint>
#include <string>
#include <vector>

#include "hoi/lm/text_tokenizer.h"

namespace hoi::cli {

// "1,2,3" as numbers; an empty or non-numeric item is an error naming `flag` and `example`.
std::vector<int64_t> parse_numbers(const std::string& text, const std::string& flag, const std::string& example);

// The tokenizer of `dir`, with the HOI tokens of --hoi-codes H,O added when given (tokens the
// folder already holds keep their ids).
lm::TextTokenizer load_tokenizer(const std::string& dir, const std::string& hoi_codes);

}  // namespace hoi::cli
