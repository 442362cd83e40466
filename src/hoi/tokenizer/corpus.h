// Token corpora: a dataset turned into HOI token ids by a tokenizer (`hoigpt tokenizer encode`)
// and back (`decode`). A corpus is a folder:
//   tokens.safetensors  ids I32 [windows, S], offsets I64 [n + 1], n_frames I64 [n], origin F32 [n, 3];
//                       metadata format "hoigpt-tokens-1", variant, streams, frames_per_code,
//                       hand_codes, object_codes, tokenizer (the model folder it came from)
//   tokens.jsonl        one manifest line per sequence plus "tokens": the text form
//                       "<hoi> <hand_12> <hand_507> <obj_3> … </hoi>" (left, right, object per window)
#pragma once
#include <torch/types.h>

#include <string>
#include <vector>

#include "hoi/core/hoi_tokens.h"
#include "hoi/data/dataset.h"

namespace hoi::tokenizer {

class Tokenizer;

// The text form of a stream (hoi_text / parse_hoi_text) is the token contract of hoi/core/hoi_tokens.h.
using hoi::hoi_text;
using hoi::parse_hoi_text;

struct TokenCorpus {
  std::vector<data::SequenceInfo> infos;  // manifest fields of each sequence
  std::vector<torch::Tensor> ids;         // [T'_i, S] int64
  std::vector<torch::Tensor> origins;     // [3]
  std::string variant, tokenizer;
  int64_t streams = 3, frames_per_code = 4, hand_codes = 0, object_codes = 0;
  size_t size() const { return infos.size(); }
};

// Encodes the sequences of `split` ("" = all) on `workers` threads.
TokenCorpus encode_dataset(const Tokenizer& tok, const data::Dataset& dataset, const std::string& split,
                           const std::string& tokenizer_dir, int workers = 0);
void save_corpus(const std::string& dir, const TokenCorpus& corpus);
// Validates shapes, offsets and id ranges; errors name the file.
TokenCorpus load_corpus(const std::string& dir);
// Decodes every sequence into a dataset folder (manifest fields copied from the corpus).
void decode_corpus(const Tokenizer& tok, const TokenCorpus& corpus, const std::string& out_dir, int workers = 0);

}  // namespace hoi::tokenizer
