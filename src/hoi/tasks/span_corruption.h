// T5 span corruption, the stage-1 pre-training task: random spans of a token sequence are replaced
// by sentinels in the input, and the target spells out each sentinel followed by the span it hid.
// Randomness comes only from std::mt19937_64 through our own helpers, so a seed gives the same
// examples with every standard library.
#pragma once
#include <cstdint>
#include <functional>
#include <random>
#include <vector>

namespace hoi::tasks {

struct SpanCorruptionOptions {
  double noise_density = 0.15;  // fraction of the tokens that are masked
  double mean_span = 3.0;       // mean length of a masked span
  // Throws hoi::Error naming the field when noise_density is outside (0, 1) or mean_span is below 1.
  void validate() const;
};

// T5's noise mask over `length` positions (true = noise). round(length * noise_density) positions
// are noise (rounded half to even as T5 does, then clamped to [1, length - 1]), in
// max(1, round(noise / mean_span)) spans, and never more spans than there are non-noise positions.
// Noise span lengths and the non-noise gaps before each span are uniformly random compositions into
// positive parts; the mask starts with a gap and, as in T5, ends with a span. Throws hoi::Error for
// length < 2 or invalid options.
std::vector<bool> random_spans_noise_mask(int64_t length, const SpanCorruptionOptions& o, std::mt19937_64& rng);

struct CorruptedExample {
  std::vector<int64_t> input;   // the tokens, each noise span replaced by its sentinel, then eos
  std::vector<int64_t> target;  // sentinel(0) span 0, sentinel(1) span 1, …, then eos
};

// One span-corruption example. `tokens` are the real tokens only (no padding, no eos, no sentinel
// ids). The k-th noise span becomes sentinel(k) (T5: <extra_id_0> = sentinel(0)). Throws hoi::Error
// when there are fewer than 2 tokens (nothing to corrupt: callers skip such inputs), when `tokens`
// holds eos, or when the mask needs more than max_sentinels spans.
CorruptedExample span_corrupt(const std::vector<int64_t>& tokens, const SpanCorruptionOptions& o, std::mt19937_64& rng,
                              const std::function<int64_t(int)>& sentinel, int max_sentinels, int64_t eos);

// The inverse, for tests and debugging: the original tokens, each sentinel of e.input replaced by
// the tokens that follow the same sentinel in e.target. Throws hoi::Error when the two do not fit
// together: a missing eos, a target that does not start with a sentinel, a sentinel missing from
// either side or given twice, or a sentinel with no tokens after it.
std::vector<int64_t> span_uncorrupt(const CorruptedExample& e, const std::function<bool(int64_t)>& is_sentinel,
                                    int64_t eos);

}  // namespace hoi::tasks
