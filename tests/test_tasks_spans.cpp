// T5 span corruption: the noise mask's counts (T5's rounding and clamps), its statistics over many
// seeds, examples that hold only the given tokens, sentinels and eos with sentinels in order, the
// inverse giving the tokens back, seeds that repeat, and clear errors for bad inputs and options.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdint>
#include <limits>
#include <random>
#include <set>
#include <string>
#include <vector>

#include "hoi/tasks/span_corruption.h"
#include "test_support.h"

using hoi::tasks::CorruptedExample;
using hoi::tasks::random_spans_noise_mask;
using hoi::tasks::span_corrupt;
using hoi::tasks::span_uncorrupt;
using hoi::tasks::SpanCorruptionOptions;
using hoi::test_support::message_of;

namespace {

// T5's layout: <extra_id_k> = 32099 - k, 100 of them, eos = 1.
constexpr int kSentinels = 100;
constexpr int64_t kEos = 1;
int64_t sentinel(int k) { return 32099 - k; }
bool is_sentinel(int64_t id) { return id > 32099 - kSentinels && id <= 32099; }

bool contains(const std::string& s, const std::string& part) { return s.find(part) != std::string::npos; }

int64_t count_noise(const std::vector<bool>& mask) {
  int64_t n = 0;
  for (bool b : mask) n += b;
  return n;
}

// Lengths of the runs of noise, in order.
std::vector<int64_t> span_lengths(const std::vector<bool>& mask) {
  std::vector<int64_t> spans;
  for (size_t i = 0; i < mask.size(); ++i) {
    if (!mask[i]) continue;
    if (i == 0 || !mask[i - 1]) spans.push_back(0);
    ++spans.back();
  }
  return spans;
}

// `n` token ids in [2, 500), repeats allowed (no eos, no sentinel).
std::vector<int64_t> random_tokens(int64_t n, std::mt19937_64& rng) {
  std::vector<int64_t> t(static_cast<size_t>(n));
  for (auto& x : t) x = 2 + static_cast<int64_t>(rng() % 498);
  return t;
}

SpanCorruptionOptions options(double density, double mean) {
  SpanCorruptionOptions o;
  o.noise_density = density;
  o.mean_span = mean;
  return o;
}

}  // namespace

TEST(SpanMask, NoiseCountIsTheRoundedDensityClamped) {
  // {length, density, noise positions}: T5 rounds half to even (30 * 0.15 = 4.5 -> 4) and keeps at
  // least one noise and one kept position.
  const struct {
    int64_t length;
    double density;
    int64_t noise;
  } cases[] = {{2, 0.15, 1},    {3, 0.15, 1},    {5, 0.15, 1},    {10, 0.15, 2}, {20, 0.15, 3}, {30, 0.15, 4},
               {100, 0.15, 15}, {101, 0.15, 15}, {512, 0.15, 77}, {10, 0.99, 9}, {4, 0.01, 1},  {2, 0.9, 1}};
  for (const auto& c : cases) {
    std::mt19937_64 rng(7);
    const auto mask = random_spans_noise_mask(c.length, options(c.density, 3.0), rng);
    ASSERT_EQ(static_cast<int64_t>(mask.size()), c.length);
    EXPECT_EQ(count_noise(mask), c.noise) << "length " << c.length << ", density " << c.density;
  }
}

TEST(SpanMask, SpanCountIsTheRoundedNoiseOverMeanSpan) {
  // {length, density, mean span, spans}
  const struct {
    int64_t length;
    double density, mean;
    size_t spans;
  } cases[] = {{100, 0.15, 3.0, 5},
               {512, 0.15, 3.0, 26},
               {10, 0.15, 3.0, 1},
               {20, 0.15, 3.0, 1},
               {50, 0.15, 3.0, 3},
               {2, 0.15, 3.0, 1},
               {100, 0.3, 1.0, 30},
               {100, 0.15, 10.0, 2},
               // as many spans as kept positions at most: 9 noise, 1 kept -> one span
               {10, 0.9, 1.0, 1}};
  for (const auto& c : cases) {
    for (uint64_t seed = 0; seed < 20; ++seed) {
      std::mt19937_64 rng(seed);
      const auto mask = random_spans_noise_mask(c.length, options(c.density, c.mean), rng);
      EXPECT_EQ(span_lengths(mask).size(), c.spans) << "length " << c.length << ", seed " << seed;
    }
  }
  // Half noise in spans of one: the mask can only alternate.
  std::mt19937_64 rng(3);
  EXPECT_EQ(random_spans_noise_mask(10, options(0.5, 1.0), rng),
            std::vector<bool>({false, true, false, true, false, true, false, true, false, true}));
  // 9 noise positions after the one kept position.
  const auto mask = random_spans_noise_mask(10, options(0.9, 1.0), rng);
  EXPECT_EQ(mask, std::vector<bool>({false, true, true, true, true, true, true, true, true, true}));
}

TEST(SpanMask, StartsWithAGapAndEndsWithASpan) {
  std::mt19937_64 lengths(11);
  for (uint64_t seed = 0; seed < 500; ++seed) {
    const int64_t length = 2 + static_cast<int64_t>(lengths() % 299);
    std::mt19937_64 rng(seed);
    const auto mask = random_spans_noise_mask(length, SpanCorruptionOptions{}, rng);
    ASSERT_FALSE(mask.front()) << "length " << length << ", seed " << seed;
    ASSERT_TRUE(mask.back()) << "length " << length << ", seed " << seed;
  }
}

TEST(SpanMask, DensityAndMeanSpanOverManySeeds) {
  const SpanCorruptionOptions o;
  std::mt19937_64 rng(2024);
  int64_t noise = 0;
  for (int draw = 0; draw < 1000; ++draw) noise += count_noise(random_spans_noise_mask(100, o, rng));
  EXPECT_NEAR(static_cast<double>(noise) / (1000.0 * 100.0), 0.15, 0.005);

  // Random lengths 2..300: the rounding averages out.
  int64_t positions = 0, spans = 0;
  noise = 0;
  for (int draw = 0; draw < 2000; ++draw) {
    const int64_t length = 2 + static_cast<int64_t>(rng() % 299);
    const auto mask = random_spans_noise_mask(length, o, rng);
    positions += length;
    noise += count_noise(mask);
    spans += static_cast<int64_t>(span_lengths(mask).size());
  }
  EXPECT_NEAR(static_cast<double>(noise) / static_cast<double>(positions), 0.15, 0.005);
  EXPECT_NEAR(static_cast<double>(noise) / static_cast<double>(spans), 3.0, 0.05);
}

TEST(SpanMask, SpanLengthsAreUniformCompositions) {
  // Length 100: 15 noise positions in 5 spans. Every composition of 15 into 5 positive parts is
  // equally likely, so each span is 3 long on average wherever it sits, and a span is 1 long with
  // probability C(13, 3) / C(14, 4) = 2/7. The 85 kept positions form 5 gaps of 17 on average.
  const SpanCorruptionOptions o;
  std::mt19937_64 rng(99);
  const int draws = 4000;
  double first = 0, last = 0, first_gap = 0;
  int64_t ones = 0, all = 0;
  for (int draw = 0; draw < draws; ++draw) {
    const auto mask = random_spans_noise_mask(100, o, rng);
    const auto spans = span_lengths(mask);
    ASSERT_EQ(spans.size(), 5u);
    first += static_cast<double>(spans.front());
    last += static_cast<double>(spans.back());
    for (int64_t s : spans) ones += s == 1;
    all += static_cast<int64_t>(spans.size());
    int64_t gap = 0;
    while (!mask[gap]) ++gap;
    first_gap += static_cast<double>(gap);
  }
  EXPECT_NEAR(first / draws, 3.0, 0.1);
  EXPECT_NEAR(last / draws, 3.0, 0.1);
  EXPECT_NEAR(static_cast<double>(ones) / static_cast<double>(all), 2.0 / 7.0, 0.02);
  EXPECT_NEAR(first_gap / draws, 17.0, 0.6);
}

TEST(SpanMask, SameSeedSameMaskOtherSeedsOtherMasks) {
  const SpanCorruptionOptions o;
  std::mt19937_64 a(5), b(5);
  for (int draw = 0; draw < 20; ++draw)
    ASSERT_EQ(random_spans_noise_mask(200, o, a), random_spans_noise_mask(200, o, b));

  std::set<std::vector<bool>> masks;
  for (uint64_t seed = 0; seed < 50; ++seed) {
    std::mt19937_64 rng(seed);
    masks.insert(random_spans_noise_mask(100, o, rng));
  }
  EXPECT_EQ(masks.size(), 50u);
}

TEST(SpanMask, SeedGivesTheSameMaskWithEveryStandardLibrary) {
  // mt19937_64 is fully specified and the mask draws through our own helpers, so this holds for
  // libstdc++, libc++ and MSVC alike.
  std::mt19937_64 rng(42);
  const auto mask = random_spans_noise_mask(40, SpanCorruptionOptions{}, rng);
  std::string s;
  for (bool b : mask) s += b ? '1' : '0';
  EXPECT_EQ(s, "0000000000000001111000000000000000000011");
}

TEST(SpanCorrupt, ExampleHoldsTheTokensSentinelsInOrderAndEos) {
  const SpanCorruptionOptions o;
  std::mt19937_64 rng(17);
  for (int draw = 0; draw < 300; ++draw) {
    const int64_t n = 2 + static_cast<int64_t>(rng() % 299);
    const auto tokens = random_tokens(n, rng);
    std::mt19937_64 same = rng;
    const auto mask = random_spans_noise_mask(n, o, same);
    const CorruptedExample e = span_corrupt(tokens, o, rng, sentinel, kSentinels, kEos);
    const int spans = static_cast<int>(span_lengths(mask).size());

    ASSERT_EQ(e.input.back(), kEos);
    ASSERT_EQ(e.target.back(), kEos);
    ASSERT_EQ(e.input.size(), static_cast<size_t>(n - count_noise(mask) + spans + 1));
    ASSERT_EQ(e.target.size(), static_cast<size_t>(count_noise(mask) + spans + 1));
    ASSERT_TRUE(is_sentinel(e.target.front()));

    // The input's kept tokens are the tokens outside the mask, in order; the target's the ones inside.
    std::vector<int64_t> kept, hidden;
    for (int64_t i = 0; i < n; ++i) (mask[i] ? hidden : kept).push_back(tokens[i]);
    std::vector<int64_t> input_kept, target_hidden, input_sentinels, target_sentinels;
    for (size_t i = 0; i + 1 < e.input.size(); ++i)
      (is_sentinel(e.input[i]) ? input_sentinels : input_kept).push_back(e.input[i]);
    for (size_t i = 0; i + 1 < e.target.size(); ++i)
      (is_sentinel(e.target[i]) ? target_sentinels : target_hidden).push_back(e.target[i]);
    EXPECT_EQ(input_kept, kept);
    EXPECT_EQ(target_hidden, hidden);

    // Sentinels 0, 1, 2 … in both, and no id from anywhere else.
    std::vector<int64_t> expected;
    for (int k = 0; k < spans; ++k) expected.push_back(sentinel(k));
    EXPECT_EQ(input_sentinels, expected);
    EXPECT_EQ(target_sentinels, expected);
    const std::set<int64_t> given(tokens.begin(), tokens.end());
    for (const auto* seq : {&input_kept, &target_hidden})
      for (int64_t id : *seq) ASSERT_TRUE(given.count(id)) << "id " << id << " is not among the tokens";
  }
}

TEST(SpanCorrupt, UncorruptGivesTheTokensBack) {
  const SpanCorruptionOptions o;
  std::mt19937_64 rng(31);
  for (int draw = 0; draw < 1000; ++draw) {
    const int64_t n = 2 + static_cast<int64_t>(rng() % 299);
    const auto tokens = random_tokens(n, rng);
    const auto e = span_corrupt(tokens, o, rng, sentinel, kSentinels, kEos);
    ASSERT_EQ(span_uncorrupt(e, is_sentinel, kEos), tokens) << "draw " << draw << ", " << n << " tokens";
  }
  // Denser, longer spans too.
  for (int draw = 0; draw < 200; ++draw) {
    const int64_t n = 2 + static_cast<int64_t>(rng() % 299);
    const auto tokens = random_tokens(n, rng);
    const auto e = span_corrupt(tokens, options(0.5, 8.0), rng, sentinel, kSentinels, kEos);
    ASSERT_EQ(span_uncorrupt(e, is_sentinel, kEos), tokens) << "draw " << draw << ", " << n << " tokens";
  }
}

TEST(SpanCorrupt, SameSeedSameExample) {
  std::mt19937_64 tokens_rng(1);
  const auto tokens = random_tokens(120, tokens_rng);
  std::mt19937_64 a(8), b(8), c(9);
  const auto ea = span_corrupt(tokens, {}, a, sentinel, kSentinels, kEos);
  const auto eb = span_corrupt(tokens, {}, b, sentinel, kSentinels, kEos);
  const auto ec = span_corrupt(tokens, {}, c, sentinel, kSentinels, kEos);
  EXPECT_EQ(ea.input, eb.input);
  EXPECT_EQ(ea.target, eb.target);
  EXPECT_NE(ea.input, ec.input);
}

TEST(SpanCorrupt, TwoTokens) {
  std::mt19937_64 rng(0);
  const auto e = span_corrupt({5, 6}, {}, rng, sentinel, kSentinels, kEos);
  EXPECT_EQ(e.input, std::vector<int64_t>({5, sentinel(0), kEos}));
  EXPECT_EQ(e.target, std::vector<int64_t>({sentinel(0), 6, kEos}));
  EXPECT_EQ(span_uncorrupt(e, is_sentinel, kEos), std::vector<int64_t>({5, 6}));
}

TEST(SpanCorrupt, Errors) {
  std::mt19937_64 rng(0);
  EXPECT_TRUE(contains(message_of([&] { span_corrupt({5}, {}, rng, sentinel, kSentinels, kEos); }), "at least 2"));
  EXPECT_TRUE(contains(message_of([&] { span_corrupt({}, {}, rng, sentinel, kSentinels, kEos); }), "at least 2"));
  EXPECT_TRUE(contains(message_of([&] { random_spans_noise_mask(1, {}, rng); }), "below 2"));
  EXPECT_TRUE(contains(message_of([&] { span_corrupt({5, kEos, 6}, {}, rng, sentinel, kSentinels, kEos); }), "eos"));

  // 100 tokens give 5 spans: 5 sentinels are enough, 4 are not.
  std::mt19937_64 tokens_rng(2);
  const auto tokens = random_tokens(100, tokens_rng);
  EXPECT_EQ(message_of([&] { span_corrupt(tokens, {}, rng, sentinel, 5, kEos); }), "");
  const std::string too_many = message_of([&] { span_corrupt(tokens, {}, rng, sentinel, 4, kEos); });
  EXPECT_TRUE(contains(too_many, "5 noise spans")) << too_many;
  EXPECT_TRUE(contains(too_many, "only 4 sentinels")) << too_many;
}

TEST(SpanCorrupt, OptionsAreValidated) {
  EXPECT_EQ(message_of([] { SpanCorruptionOptions{}.validate(); }), "");
  const double nan = std::numeric_limits<double>::quiet_NaN();
  const double inf = std::numeric_limits<double>::infinity();
  for (double d : {0.0, 1.0, -0.1, 1.5, nan}) {
    const std::string m = message_of([&] { options(d, 3.0).validate(); });
    EXPECT_TRUE(contains(m, "noise_density")) << "density " << d << ": " << m;
  }
  for (double mean : {0.0, 0.5, -3.0, nan, inf}) {
    const std::string m = message_of([&] { options(0.15, mean).validate(); });
    EXPECT_TRUE(contains(m, "mean_span")) << "mean_span " << mean << ": " << m;
  }
  std::mt19937_64 rng(0);
  EXPECT_TRUE(contains(message_of([&] {
                         span_corrupt({5, 6, 7}, options(0, 3), rng, sentinel, kSentinels, kEos);
                       }),
                       "noise_density"));
}

TEST(SpanUncorrupt, ErrorsWhenInputAndTargetDoNotFit) {
  const int64_t s0 = sentinel(0), s1 = sentinel(1);
  const auto fails = [](const CorruptedExample& e, const std::string& part) {
    const std::string m = message_of([&] { span_uncorrupt(e, is_sentinel, kEos); });
    return contains(m, part) ? ::testing::AssertionSuccess() : ::testing::AssertionFailure() << "message: " << m;
  };
  EXPECT_EQ(span_uncorrupt({{5, s0, 7, s1, kEos}, {s0, 6, s1, 8, 9, kEos}}, is_sentinel, kEos),
            std::vector<int64_t>({5, 6, 7, 8, 9}));
  EXPECT_TRUE(fails({{5, s0}, {s0, 6, kEos}}, "input does not end with eos"));
  EXPECT_TRUE(fails({{5, s0, kEos}, {s0, 6}}, "target does not end with eos"));
  EXPECT_TRUE(fails({{5, s0, kEos}, {}}, "target does not end with eos"));
  EXPECT_TRUE(fails({{5, kEos, s0, kEos}, {s0, 6, kEos}}, "input holds eos before its end"));
  EXPECT_TRUE(fails({{5, s0, kEos}, {6, s0, 7, kEos}}, "not a sentinel"));
  EXPECT_TRUE(fails({{5, s0, s1, kEos}, {s0, 6, kEos}}, "sentinel " + std::to_string(s1) + " of the input is missing"));
  EXPECT_TRUE(
      fails({{5, s0, kEos}, {s0, 6, s1, 7, kEos}}, "sentinel " + std::to_string(s1) + " of the target is missing"));
  EXPECT_TRUE(fails({{5, s0, 6, s0, kEos}, {s0, 7, kEos}}, "appears twice in the input"));
  EXPECT_TRUE(fails({{5, s0, kEos}, {s0, 6, s0, 7, kEos}}, "appears twice in the target"));
  EXPECT_TRUE(fails({{5, s0, s1, kEos}, {s0, s1, 7, kEos}}, "has no tokens after it"));
}
