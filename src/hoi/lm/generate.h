// Decoding for the T5 model: greedy, temperature / top-k / top-p sampling and beam search with a
// length penalty, batched over padded inputs, with or without the decoder KV cache. Logits
// processors (the HOI grammar among them) see every step's scores before a token is chosen.
#pragma once
#include <torch/types.h>

#include <cstdint>
#include <functional>
#include <optional>
#include <string>
#include <vector>

#include "hoi/core/hoi_tokens.h"
#include "hoi/lm/t5.h"

namespace hoi::lm {

struct GenerationOptions {
  int max_new_tokens = 64;       // tokens generated after the start token, eos included
  int min_new_tokens = 0;        // eos is forbidden before this many tokens
  bool do_sample = false;        // sample instead of taking the most likely token
  double temperature = 1.0;      // sampling: logits are divided by it
  int top_k = 0;                 // sampling: keep the k most likely tokens (0 = all)
  double top_p = 1.0;            // sampling: keep the smallest set with this much probability (1 = all)
  int num_beams = 1;             // > 1: beam search
  double length_penalty = 1.0;   // beam search: a hypothesis scores sum(log p) / length^length_penalty
  int num_return_sequences = 1;  // outputs per input (<= num_beams for beam search)
  bool use_cache = true;         // decoder KV cache (false recomputes the whole prefix every step)
  uint64_t seed = 0;             // sampling
  double guidance = 1.0;         // != 1: classifier-free guidance, log p_u + guidance · (log p − log p_u)
  std::vector<int64_t> unconditional;  // guidance: the prompt p_u is conditioned on (the model's null prompt)
  // Throws hoi::Error naming the option when a value is out of range.
  void validate() const;
};

// Reshapes or masks the next-token scores. `prefixes[r]` holds the tokens row r has generated so
// far (without the start token); scores [R, V] are fp32 logits on the model's device.
class LogitsProcessor {
 public:
  virtual ~LogitsProcessor() = default;
  virtual void apply(const std::vector<std::vector<int64_t>>& prefixes, torch::Tensor& scores) const = 0;
};

// The HOI token contract (vocabulary, modes, validator) lives in hoi/core/hoi_tokens.h.
using hoi::hoi_stream_error;
using hoi::HoiMode;
using hoi::HoiVocab;

// The grammar as a logits processor: every token that would break hoi_stream_error gets -inf.
// With max_new_tokens it also closes a stream early enough that </hoi> (and eos in kHoiOnly) fit.
class HoiGrammar : public LogitsProcessor {
 public:
  HoiGrammar(HoiVocab vocab, int64_t vocab_size, HoiMode mode, int max_new_tokens);
  void apply(const std::vector<std::vector<int64_t>>& prefixes, torch::Tensor& scores) const override;
  // 1 where token may follow `prefix`, 0 where not: [V] bool on CPU.
  torch::Tensor allowed(const std::vector<int64_t>& prefix) const;

 private:
  enum State { kOutside, kOpenOnly, kHand, kObject, kHandOrClose, kCloseOnly, kEosOnly, kStates };
  State state(const std::vector<int64_t>& prefix) const;
  HoiVocab v_;
  HoiMode mode_;
  int max_new_;
  std::vector<torch::Tensor> masks_;  // [V] bool per state
};

// Hugging Face's no_repeat_ngram_size: a token that would complete an n-gram the row has already
// generated gets -inf (n = 3 stops a greedy caption from looping "and and and ...").
class NoRepeatNGram : public LogitsProcessor {
 public:
  explicit NoRepeatNGram(int n);  // n >= 1
  void apply(const std::vector<std::vector<int64_t>>& prefixes, torch::Tensor& scores) const override;

 private:
  int n_;
};

struct Generation {
  std::vector<int64_t> ids;  // generated tokens, without the start token and the final eos
  bool finished = false;     // ended with eos (false: stopped at max_new_tokens)
  double score = 0;          // beam search: length-penalised log-probability; else sum of log p
};

// For each input, num_return_sequences generations (best first for beam search). num_beams > 1
// runs beam_search; otherwise greedy or sampling.
std::vector<std::vector<Generation>> generate(T5ModelImpl& model, const std::vector<std::vector<int64_t>>& inputs,
                                              const GenerationOptions& options,
                                              const std::vector<const LogitsProcessor*>& processors = {});

// Beam search with options.num_beams beams (1 allowed: then it must agree with greedy decoding).
std::vector<std::vector<Generation>> beam_search(T5ModelImpl& model, const std::vector<std::vector<int64_t>>& inputs,
                                                 const GenerationOptions& options,
                                                 const std::vector<const LogitsProcessor*>& processors = {});

}  // namespace hoi::lm
