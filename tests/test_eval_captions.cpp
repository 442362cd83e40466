// Caption overlap scores (BLEU, ROUGE-L, CIDEr-D) against values worked out by hand.
#include <gtest/gtest.h>

#include <cmath>

#include "hoi/core/error.h"
#include "hoi/eval/caption_metrics.h"

using namespace hoi::eval;

namespace {
Words w(const std::string& s) { return metric_words(s); }
}  // namespace

TEST(CaptionMetrics, WordsAreLowerCasedWithoutPunctuation) {
  EXPECT_EQ(metric_words("The hand, then it's done."), (Words{"the", "hand", "then", "it's", "done"}));
  EXPECT_TRUE(metric_words(" , . ").empty());
}

// Candidate "the hand lifts the mug" (5 words) against "the right hand lifts the mug" (6):
// 1-4-gram precisions 5/5, 3/4, 2/3, 1/2; brevity penalty exp(1 - 6/5).
TEST(CaptionMetrics, BleuByHand) {
  const std::vector<Words> c{w("the hand lifts the mug")};
  const std::vector<std::vector<Words>> r{{w("the right hand lifts the mug")}};
  const double bp = std::exp(-0.2);
  EXPECT_NEAR(corpus_bleu(c, r, 1), bp, 1e-9);
  EXPECT_NEAR(corpus_bleu(c, r, 4), bp * std::pow(1.0 * 0.75 * (2.0 / 3) * 0.5, 0.25), 1e-9);
  // Clipping: four "the" against one in the reference; the reference is shorter, so no penalty.
  EXPECT_NEAR(corpus_bleu({w("the the the the")}, {{w("the cat")}}, 1), 0.25, 1e-12);
  // The closest reference length, the shorter on a tie (4 and 6 around 5: 4, no penalty).
  EXPECT_NEAR(corpus_bleu({w("a b c d e")}, {{w("a b c d"), w("a b c d e f")}}, 1), 1.0, 1e-12);
  // Corpus level: counts pooled over candidates before the ratio.
  EXPECT_NEAR(corpus_bleu({w("a b"), w("c d")}, {{w("a b")}, {w("c x")}}, 1), 0.75, 1e-12);
  EXPECT_EQ(corpus_bleu({w("a b c")}, {{w("a b d")}}, 4), 0.0);  // no 3-gram matches
  EXPECT_NEAR(corpus_bleu({w("one two three four")}, {{w("one two three four")}}, 4), 1.0, 1e-12);
}

TEST(CaptionMetrics, RougeLByHand) {
  // LCS 5; precision 5/5, recall 5/6; F with beta 1.2.
  const double p = 1.0, r = 5.0 / 6, b2 = 1.44;
  EXPECT_NEAR(rouge_l(w("the hand lifts the mug"), {w("the right hand lifts the mug")}),
              (1 + b2) * p * r / (r + b2 * p), 1e-12);
  // Best precision and best recall over the references, each on its own.
  // vs "a b": LCS 2, P 2/3, R 1; vs "a c b x y": LCS 3, P 1, R 3/5 -> P 1, R 1.
  EXPECT_NEAR(rouge_l(w("a c b"), {w("a b"), w("a c b x y")}), 1.0, 1e-12);
  EXPECT_EQ(rouge_l(w("x y"), {w("a b")}), 0.0);
  EXPECT_EQ(rouge_l({}, {w("a b")}), 0.0);
}

// Two candidates. A: "a b" against "a b"; B: "c d" against "c e". Every n-gram of the references
// is in one set only, so idf = log 2 for each (and for "d", which no reference has: df 0 -> 1).
// A: orders 1 and 2 have cosine 1, orders 3 and 4 are empty: (1 + 1 + 0 + 0) / 4 * 10 = 5.
// B: order 1 shares "c" of two unit-weight words each: 1/2; order 2 shares nothing: 0.5/4*10 = 1.25.
TEST(CaptionMetrics, CiderByHand) {
  const std::vector<Words> c{w("a b"), w("c d")};
  const std::vector<std::vector<Words>> r{{w("a b")}, {w("c e")}};
  EXPECT_NEAR(cider_d(c, r), (5.0 + 1.25) / 2, 1e-9);
  // A length difference of one word costs exp(-1 / 72) on every order.
  const std::vector<Words> c2{w("a b"), w("c d f")};
  const std::vector<std::vector<Words>> r2{{w("a b")}, {w("c e")}};
  // B: order 1 now shares "c" with three words of weight log 2 against two: 1 / sqrt(3 * 2).
  const double b = 1.0 / std::sqrt(6.0) / 4 * 10 * std::exp(-1.0 / 72);
  EXPECT_NEAR(cider_d(c2, r2), (5.0 + b) / 2, 1e-9);
  // An n-gram every reference set holds has idf 0 and counts for nothing.
  EXPECT_NEAR(cider_d({w("x"), w("x")}, {{w("x")}, {w("x")}}), 0.0, 1e-12);
}

TEST(CaptionMetrics, ScoresOfCaptionsAndBadInput) {
  auto s = caption_scores(
      {"The right hand lifts the mug.", "Both hands open the box."},
      {{"The right hand lifts the mug.", "The right hand picks up the mug."}, {"Both hands open the box."}});
  EXPECT_NEAR(s.bleu1, 1.0, 1e-12);
  EXPECT_NEAR(s.bleu4, 1.0, 1e-12);
  EXPECT_NEAR(s.rouge_l, 1.0, 1e-12);
  EXPECT_GT(s.cider, 5.0);
  EXPECT_THROW(caption_scores({"a"}, {}), hoi::Error);
  EXPECT_THROW(caption_scores({"a"}, {{}}), hoi::Error);
  EXPECT_THROW(caption_scores({}, {}), hoi::Error);
}
