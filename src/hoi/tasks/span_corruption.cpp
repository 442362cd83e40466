#include "hoi/tasks/span_corruption.h"

#include <algorithm>
#include <cmath>
#include <map>
#include <string>
#include <utility>

#include "hoi/core/error.h"

namespace hoi::tasks {

namespace {

// A uniform integer in [0, n) from rng() alone (std::uniform_int_distribution differs between
// standard libraries). Draws below 2^64 mod n are rejected so that r % n has no bias.
uint64_t uniform_below(std::mt19937_64& rng, uint64_t n) {
  const uint64_t rejected = (0 - n) % n;  // 2^64 mod n
  for (;;) {
    const uint64_t r = rng();
    if (r >= rejected) return r % n;
  }
}

// Fisher-Yates with uniform_below (std::shuffle differs between standard libraries).
template <class T>
void shuffle(std::vector<T>& v, std::mt19937_64& rng) {
  for (size_t i = v.size(); i > 1; --i) std::swap(v[i - 1], v[uniform_below(rng, i)]);
}

// Rounds half to even, as numpy and TensorFlow do (std::round rounds half away from zero).
int64_t round_half_even(double x) {
  double r = std::floor(x);
  const double frac = x - r;
  if (frac > 0.5 || (frac == 0.5 && std::fmod(r, 2.0) != 0)) r += 1;
  return static_cast<int64_t>(r);
}

// `items` split into `segments` positive lengths, every such split equally likely: segments - 1
// cuts placed at distinct random positions among the items - 1 gaps between items.
std::vector<int64_t> random_segmentation(int64_t items, int64_t segments, std::mt19937_64& rng) {
  std::vector<char> cut(static_cast<size_t>(items - 1), 0);
  std::fill(cut.begin(), cut.begin() + (segments - 1), 1);
  shuffle(cut, rng);
  std::vector<int64_t> lengths;
  lengths.reserve(static_cast<size_t>(segments));
  int64_t run = 1;
  for (char c : cut) {
    if (c) {
      lengths.push_back(run);
      run = 1;
    } else {
      ++run;
    }
  }
  lengths.push_back(run);
  return lengths;
}

}  // namespace

void SpanCorruptionOptions::validate() const {
  check(noise_density > 0 && noise_density < 1,
        "span corruption: noise_density = " + std::to_string(noise_density) + " must lie in (0, 1), e.g. 0.15");
  check(mean_span >= 1 && std::isfinite(mean_span),
        "span corruption: mean_span = " + std::to_string(mean_span) + " must be a finite number of at least 1, e.g. 3");
}

std::vector<bool> random_spans_noise_mask(int64_t length, const SpanCorruptionOptions& o, std::mt19937_64& rng) {
  o.validate();
  check(length >= 2, "random_spans_noise_mask: length " + std::to_string(length) +
                         " is below 2; a mask needs at least one noise and one kept position");
  const int64_t noise =
      std::clamp<int64_t>(round_half_even(static_cast<double>(length) * o.noise_density), 1, length - 1);
  const int64_t kept = length - noise;
  // Every span follows its own non-empty gap, so there are at most `kept` spans.
  const int64_t spans = std::min(std::max<int64_t>(1, round_half_even(static_cast<double>(noise) / o.mean_span)), kept);
  const std::vector<int64_t> span_lengths = random_segmentation(noise, spans, rng);
  const std::vector<int64_t> gap_lengths = random_segmentation(kept, spans, rng);

  std::vector<bool> mask;
  mask.reserve(static_cast<size_t>(length));
  for (int64_t s = 0; s < spans; ++s) {
    mask.insert(mask.end(), static_cast<size_t>(gap_lengths[s]), false);
    mask.insert(mask.end(), static_cast<size_t>(span_lengths[s]), true);
  }
  return mask;
}

CorruptedExample span_corrupt(const std::vector<int64_t>& tokens, const SpanCorruptionOptions& o, std::mt19937_64& rng,
                              const std::function<int64_t(int)>& sentinel, int max_sentinels, int64_t eos) {
  const int64_t n = static_cast<int64_t>(tokens.size());
  check(n >= 2, "span_corrupt: " + std::to_string(n) +
                    " token(s) leave nothing to corrupt; span corruption needs at least 2, skip shorter inputs");
  check(std::find(tokens.begin(), tokens.end(), eos) == tokens.end(),
        "span_corrupt: the tokens hold eos (" + std::to_string(eos) +
            "); pass the real tokens only, eos is appended here");
  const std::vector<bool> mask = random_spans_noise_mask(n, o, rng);

  int spans = 0;
  for (int64_t i = 0; i < n; ++i) spans += mask[i] && (i == 0 || !mask[i - 1]);
  check(spans <= max_sentinels, "span_corrupt: " + std::to_string(n) + " tokens give " + std::to_string(spans) +
                                    " noise spans but only " + std::to_string(max_sentinels) +
                                    " sentinels exist; shorten the input, raise mean_span or add sentinel tokens");

  CorruptedExample e;
  e.input.reserve(static_cast<size_t>(n - spans + 1));
  e.target.reserve(static_cast<size_t>(n + 1));
  int next = 0;
  for (int64_t i = 0; i < n; ++i) {
    if (!mask[i]) {
      e.input.push_back(tokens[i]);
      continue;
    }
    if (i == 0 || !mask[i - 1]) {
      const int64_t s = sentinel(next++);
      e.input.push_back(s);
      e.target.push_back(s);
    }
    e.target.push_back(tokens[i]);
  }
  e.input.push_back(eos);
  e.target.push_back(eos);
  return e;
}

std::vector<int64_t> span_uncorrupt(const CorruptedExample& e, const std::function<bool(int64_t)>& is_sentinel,
                                    int64_t eos) {
  check(!e.input.empty() && e.input.back() == eos, "span_uncorrupt: the input does not end with eos");
  check(!e.target.empty() && e.target.back() == eos, "span_uncorrupt: the target does not end with eos");
  const size_t input_end = e.input.size() - 1;
  const size_t target_end = e.target.size() - 1;
  check(std::find(e.input.begin(), e.input.begin() + input_end, eos) == e.input.begin() + input_end,
        "span_uncorrupt: the input holds eos before its end");
  check(std::find(e.target.begin(), e.target.begin() + target_end, eos) == e.target.begin() + target_end,
        "span_uncorrupt: the target holds eos before its end");
  check(target_end == 0 || is_sentinel(e.target[0]),
        "span_uncorrupt: the target starts with token " + std::to_string(e.target[0]) + ", not a sentinel");

  struct Span {
    size_t begin, end;  // e.target[begin, end)
    bool used = false;
  };
  std::map<int64_t, Span> spans;  // by sentinel id
  for (size_t i = 0; i < target_end;) {
    const int64_t s = e.target[i];
    size_t j = i + 1;
    while (j < target_end && !is_sentinel(e.target[j])) ++j;
    check(j > i + 1, "span_uncorrupt: sentinel " + std::to_string(s) + " in the target has no tokens after it");
    check(spans.emplace(s, Span{i + 1, j}).second,
          "span_uncorrupt: sentinel " + std::to_string(s) + " appears twice in the target");
    i = j;
  }

  std::vector<int64_t> tokens;
  tokens.reserve(input_end + target_end);
  for (size_t i = 0; i < input_end; ++i) {
    const int64_t t = e.input[i];
    if (!is_sentinel(t)) {
      tokens.push_back(t);
      continue;
    }
    const auto it = spans.find(t);
    check(it != spans.end(),
          "span_uncorrupt: sentinel " + std::to_string(t) + " of the input is missing from the target");
    check(!it->second.used, "span_uncorrupt: sentinel " + std::to_string(t) + " appears twice in the input");
    it->second.used = true;
    tokens.insert(tokens.end(), e.target.begin() + it->second.begin, e.target.begin() + it->second.end);
  }
  for (const auto& [s, span] : spans)
    check(span.used, "span_uncorrupt: sentinel " + std::to_string(s) + " of the target is missing from the input");
  return tokens;
}

}  // namespace hoi::tasks
