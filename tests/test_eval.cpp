// Evaluation metrics (src/hoi/eval/metrics.h) against values worked out independently: closed
// forms, hand computations and one NumPy computation, each derived in a comment.
#include <gtest/gtest.h>
#include <torch/torch.h>

#include <cmath>
#include <limits>

#include "hoi/core/error.h"
#include "hoi/data/hoi_sequence.h"
#include "hoi/eval/metrics.h"
#include "hoi/eval/protocol.h"
#include "hoi/measure/contact.h"
#include "hoi/objects/library.h"
#include "test_support.h"

using namespace hoi::eval;
using hoi::hand::Side;
using hoi::test_support::message_of;
using hoi::test_support::webxr;

namespace {

GaussianStats gaussian(std::vector<double> mean, std::vector<double> cov) {
  const auto d = static_cast<int64_t>(mean.size());
  GaussianStats s;
  s.mean = torch::tensor(mean, torch::kFloat64);
  s.cov = torch::tensor(cov, torch::kFloat64).view({d, d});
  return s;
}

bool contains(const std::string& haystack, const std::string& needle) {
  return haystack.find(needle) != std::string::npos;
}

}  // namespace

// ---- FID -----------------------------------------------------------------------------------

TEST(Fid, GaussianFitIsTheSampleMeanAndUnbiasedCovariance) {
  // Corners of a 2 x 2 square: mean (1, 1); deviations ±1 on each axis, uncorrelated, so the
  // covariance is diag(4/3, 4/3) with the n - 1 = 3 denominator (diag(1, 1) with n).
  auto s = gaussian_fit(torch::tensor({0., 0., 2., 0., 0., 2., 2., 2.}).view({4, 2}));
  EXPECT_EQ(s.n, 4);
  EXPECT_TRUE(torch::allclose(s.mean, torch::tensor({1., 1.}, torch::kFloat64)));
  EXPECT_TRUE(torch::allclose(s.cov, torch::eye(2, torch::kFloat64) * (4.0 / 3.0)));
}

TEST(Fid, DiagonalGaussiansMatchTheClosedForm) {
  // Commuting (diagonal) covariances: tr(Σa + Σb − 2(ΣaΣb)^½) = Σ (σa,i − σb,i)², so
  // FID = |(1,2) − (4,−2)|² + (1 − 3)² + (2 − 0.5)² = 25 + 4 + 2.25 = 31.25.
  auto a = gaussian({1, 2}, {1, 0, 0, 4}), b = gaussian({4, -2}, {9, 0, 0, 0.25});
  EXPECT_NEAR(fid(a, b), 31.25, 1e-10);
  EXPECT_NEAR(fid(a, a), 0.0, 1e-12);
  // The two terms: the means' 25 and the spreads' 4 + 2.25.
  const auto t = fid_terms(a, b);
  EXPECT_NEAR(t.mean, 25.0, 1e-10);
  EXPECT_NEAR(t.cov, 6.25, 1e-10);
}

TEST(Fid, NonCommutingCovariancesMatchNumPy) {
  // /usr/bin/python3, numpy:
  //   Sa = [[2, .5], [.5, 1]], Sb = [[1, -.3], [-.3, .5]], ma = [1, 2], mb = [0, -1]
  //   |ma - mb|² + tr(Sa) + tr(Sb) - 2 Σ sqrt(eigvals(Sa @ Sb))  ->  10.553301412770546
  // (eigvals 1.80178344, 0.39821656). The shortcut tr(Sa^½ Sb^½) would give 10.5630782.
  auto a = gaussian({1, 2}, {2, .5, .5, 1}), b = gaussian({0, -1}, {1, -.3, -.3, .5});
  EXPECT_NEAR(fid(a, b), 10.553301412770546, 1e-10);
  EXPECT_NEAR(fid(b, a), 10.553301412770546, 1e-10);
}

TEST(Fid, SamplesMatchNumPy) {
  // /usr/bin/python3, numpy, i = 0..49 rows, d = 0..3 columns:
  //   a = sin(0.7 i + 1.3 d) + 0.1 d        (rank-2 covariance: sin(0.7 i) and cos(0.7 i) span it)
  //   b = cos(0.45 i (d + 1)) (1 + 0.5 d) + 0.2
  //   Sa, Sb = np.cov(a, rowvar=False), np.cov(b, rowvar=False)
  //   |ma - mb|² + tr(Sa) + tr(Sb) - 2 Σ sqrt(eigvals(Sa @ Sb).real.clip(0))  ->  3.882037752726241
  // (eigvals 2.2247, 1.2255, ~5e-16, ~2e-16: the zeros of Sa's null space, whose roots ~2e-8
  // are the tolerance).
  auto i = torch::arange(50, torch::kFloat64).unsqueeze(1), d = torch::arange(4, torch::kFloat64).unsqueeze(0);
  auto a = torch::sin(0.7 * i + 1.3 * d) + 0.1 * d;               // [50, 4]
  auto b = torch::cos(0.45 * i * (d + 1)) * (1 + 0.5 * d) + 0.2;  // [50, 4]
  EXPECT_NEAR(fid(a, b), 3.882037752726241, 1e-6);
}

TEST(Fid, SingularCovariancesAreFinite) {
  // Exactly singular parameters: only the first axis varies, σ 1 against 2, means equal:
  // FID = (1 − 2)² = 1.
  EXPECT_NEAR(fid(gaussian({0, 0}, {1, 0, 0, 0}), gaussian({0, 0}, {4, 0, 0, 0})), 1.0, 1e-10);

  // Samples of 3 points in 8-D (N < D, rank 1) on the first axis: {−1, 0, 1} (mean 0, variance 1)
  // against {0, 2, 4} (mean 2, variance 8/2 = 4): FID = 2² + (1 − 2)² = 5.
  auto a = torch::zeros({3, 8}, torch::kFloat64), b = torch::zeros({3, 8}, torch::kFloat64);
  a.select(1, 0).copy_(torch::tensor({-1., 0., 1.}));
  b.select(1, 0).copy_(torch::tensor({0., 2., 4.}));
  EXPECT_NEAR(fid(a, b), 5.0, 1e-9);

  // Random rank-deficient samples (5 rows in 16-D): finite, non-negative, ~0 against themselves.
  torch::manual_seed(3);
  auto x = torch::randn({5, 16}), y = torch::randn({5, 16}) + 1;
  const double d = fid(x, y);
  EXPECT_TRUE(std::isfinite(d));
  // The covariance term is a squared (Bures) distance, >= 0, so FID >= |Δμ|² (≈ 16 here).
  const double mean_term = (x.mean(0) - y.mean(0)).pow(2).sum().item<double>();
  EXPECT_GE(d, mean_term * (1 - 1e-6));
  EXPECT_GT(mean_term, 5.0);
  EXPECT_NEAR(fid(x, x), 0.0, 1e-9);
}

TEST(Fid, SampleAgainstItselfIsZeroAndArgumentsCommute) {
  torch::manual_seed(0);
  // Correlated samples, so that the two covariances do not commute.
  auto a = torch::matmul(torch::randn({400, 6}), torch::randn({6, 6}));
  auto b = torch::matmul(torch::randn({300, 6}), torch::randn({6, 6})) + 0.5;
  EXPECT_NEAR(fid(a, a), 0.0, 1e-9);
  const double ab = fid(a, b), ba = fid(b, a);
  EXPECT_GT(ab, 1.0);
  EXPECT_NEAR(ab, ba, 1e-9 * ab);
  // The tensor form is the fit-then-distance form.
  EXPECT_NEAR(ab, fid(gaussian_fit(a), gaussian_fit(b)), 1e-12 * ab);
}

TEST(Fid, BadInputNamesTheArgument) {
  auto ok = torch::randn({10, 4});
  EXPECT_TRUE(contains(message_of([&] { fid(torch::randn({10}), ok); }), "argument 'a'"));
  EXPECT_TRUE(contains(message_of([&] { fid(ok, torch::randn({10, 5})); }), "embedding width"));
  EXPECT_TRUE(contains(message_of([&] { fid(ok, torch::randn({1, 4})); }), "needs at least 2"));
  auto bad = ok.clone();
  bad[3][1] = std::numeric_limits<float>::quiet_NaN();
  EXPECT_TRUE(contains(message_of([&] { fid(ok, bad); }), "argument 'b' holds NaN or Inf"));
  EXPECT_TRUE(contains(message_of([&] {
                         fid(gaussian({0, 0}, {1, 2, 0, 1}), gaussian({0, 0}, {1, 0, 0, 1}));
                       }),
                       "not symmetric"));
  EXPECT_TRUE(contains(message_of([&] { fid(GaussianStats{}, gaussian({0}, {1})); }), "GaussianStats 'a'"));
}

// ---- Diversity and MultiModality -----------------------------------------------------------

TEST(Diversity, EqualPointsGiveZero) { EXPECT_EQ(diversity(torch::ones({50, 7}) * 3, 20), 0.0); }

TEST(Diversity, RegularSimplexGivesItsEdgeLength) {
  // The points 3·e_i of R^300 are all 3√2 apart. With pairs = N both index sets are permutations
  // and a pair is (i, i) only where they agree: about 1 of 300 positions (Poisson(1)), each
  // taking 1/300 of 3√2 off the mean. So diversity ∈ 3√2 · [1 − 6/300, 1]. Squared distances
  // would give 18, coordinate-wise means 3√2/√300.
  const double edge = 3 * std::sqrt(2.0);
  const double d = diversity(torch::eye(300) * 3, 300, 7);
  EXPECT_LE(d, edge + 1e-12);
  EXPECT_GE(d, edge * (1 - 6.0 / 300));
}

TEST(Diversity, TwoClustersAverageTheirSeparation) {
  // 1000 points at the origin and 1000 at (6, 8): a pair is 10 apart when its ends are in
  // different clusters, which happens for half of the pairs in expectation (binomial, sd of
  // the fraction ~ 0.011 for 2000 pairs): diversity ≈ 5 ± 0.11.
  auto x = torch::zeros({2000, 2});
  x.narrow(0, 1000, 1000).copy_(torch::tensor({6.f, 8.f}).expand({1000, 2}));
  EXPECT_NEAR(diversity(x, 2000, 1), 5.0, 0.4);
  // The same seed draws the same pairs; a different one other pairs.
  EXPECT_EQ(diversity(x, 300, 5), diversity(x, 300, 5));
  EXPECT_NE(diversity(x, 300, 5), diversity(x, 300, 6));
}

TEST(Diversity, BadInput) {
  EXPECT_TRUE(contains(message_of([&] { diversity(torch::randn({1, 3}), 1); }), "needs at least 2"));
  EXPECT_TRUE(contains(message_of([&] {
                         diversity(torch::randn({10, 3}), 300);
                       }),
                       "pairs = 300 must be in [1, N = 10]"));
  EXPECT_TRUE(contains(message_of([&] { diversity(torch::randn({10, 3, 2}), 3); }), "must be embeddings [N, D]"));
  auto inf = torch::randn({10, 3});
  inf[0][0] = std::numeric_limits<float>::infinity();
  EXPECT_TRUE(contains(message_of([&] { diversity(inf, 5); }), "NaN or Inf"));
}

TEST(MultiModality, AveragesWithinTextSpreadOverTexts) {
  // Text 0: 100 equal generations (spread 0). Text 1: the simplex 3·e_r of R^100 (edge 3√2),
  // shifted by 100 so that pairs mixing texts would show (~100). Text 2: the simplex 6·e_r (6√2).
  // With pairs = R = 100 each text loses a Poisson(1) number of (r, r) pairs, 1/100 each:
  // MModality ∈ (0 + 3√2 + 6√2)/3 · [1 − 6/100, 1] = 3√2 · [0.94, 1].
  auto x = torch::zeros({3, 100, 100});
  x[0] = torch::ones({100, 100});
  x[1] = torch::eye(100) * 3 + 100;
  x[2] = torch::eye(100) * 6;
  const double expected = 3 * std::sqrt(2.0);
  const double mm = multimodality(x, 100, 2);
  EXPECT_LE(mm, expected + 1e-12);
  EXPECT_GE(mm, expected * 0.94);
  EXPECT_EQ(multimodality(x.narrow(0, 0, 1), 10), 0.0);
}

TEST(MultiModality, BadInput) {
  EXPECT_TRUE(contains(message_of([&] { multimodality(torch::randn({4, 8}), 2); }), "must be [T, R, D]"));
  EXPECT_TRUE(contains(message_of([&] { multimodality(torch::randn({4, 5, 8}), 10); }), "1 <= pairs <= R"));
  auto nan = torch::randn({2, 5, 3});
  nan[1][2][0] = std::numeric_limits<float>::quiet_NaN();
  EXPECT_TRUE(contains(message_of([&] { multimodality(nan, 3); }), "NaN or Inf"));
}

// ---- R-Precision and MM-Dist ---------------------------------------------------------------

TEST(RPrecision, AlignedEmbeddingsRetrieveTheirOwnText) {
  auto e = torch::eye(64) * 10;  // 64 points 10√2 apart, text == motion
  auto r = r_precision(e, e);
  EXPECT_EQ(r.batches, 2);
  EXPECT_EQ(r.top1, 1.0);
  EXPECT_EQ(r.top3, 1.0);
  EXPECT_EQ(r.mm_dist, 0.0);
  ASSERT_EQ(r.top.size(), 3u);
}

TEST(RPrecision, IndependentEmbeddingsRetrieveAtChance) {
  // Independent text and motion: the own text's rank among 32 is uniform, so top-k = k/32.
  // 200 batches = 6400 motions: sd of the top-1 fraction sqrt(p(1 − p)/6400) = 0.0022, of
  // top-3 0.0036; the tolerances are ~3.6 sd, while an off-by-one rank would be 1/32 off.
  torch::manual_seed(11);
  auto r = r_precision(torch::randn({6400, 16}), torch::randn({6400, 16}));
  EXPECT_EQ(r.batches, 200);
  EXPECT_NEAR(r.top1, 1.0 / 32, 0.008);
  EXPECT_NEAR(r.top2, 2.0 / 32, 0.011);
  EXPECT_NEAR(r.top3, 3.0 / 32, 0.013);
  // MM-Dist of two independent N(0, I₁₆): E|x − y| = √2 · E|z|, E|z| = √2 Γ(8.5)/Γ(8) ≈ 3.938,
  // ≈ 5.569; the sd of |x − y| is ≈ 0.99, so of the mean over 6400 pairs 0.012 (tolerance ~5 sd).
  EXPECT_NEAR(r.mm_dist, std::sqrt(2.0) * std::sqrt(2.0) * std::tgamma(8.5) / std::tgamma(8.0), 0.06);
}

TEST(RPrecision, HandRankedBatchAndTheDroppedRemainder) {
  // Batch of 4 on a line (second coordinate 0). Texts 0, 1, 2, 3; motions 0.1, 2.2, 1.9, 2.45.
  // Distances of each motion to the texts, and the rank of its own text:
  //   motion 0 (0.1):  0.1, 0.9, 1.9, 2.9     own 0.1  -> rank 0
  //   motion 1 (2.2):  2.2, 1.2, 0.2, 0.8     own 1.2  -> rank 2 (texts 2 and 3 closer)
  //   motion 2 (1.9):  1.9, 0.9, 0.1, 1.1     own 0.1  -> rank 0
  //   motion 3 (2.45): 2.45, 1.45, 0.45, 0.55 own 0.55 -> rank 1 (text 2 closer)
  // top1 = 2/4, top2 = 3/4, top3 = 4/4. (Ranking motions for each text instead would give
  // top1 = 3/4.) Three more pairs (10, 21), (20, 11), (30, 31) make no complete batch and are
  // not ranked, but count in MM-Dist: (0.1 + 1.2 + 0.1 + 0.55 + 11 + 9 + 1) / 7 = 22.95 / 7.
  auto text = torch::zeros({7, 2}), motion = torch::zeros({7, 2});
  text.select(1, 0).copy_(torch::tensor({0.f, 1.f, 2.f, 3.f, 10.f, 20.f, 30.f}));
  motion.select(1, 0).copy_(torch::tensor({0.1f, 2.2f, 1.9f, 2.45f, 21.f, 11.f, 31.f}));
  auto r = r_precision(text, motion, 4, 5);
  EXPECT_EQ(r.batches, 1);
  EXPECT_DOUBLE_EQ(r.top1, 0.5);
  EXPECT_DOUBLE_EQ(r.top2, 0.75);
  EXPECT_DOUBLE_EQ(r.top3, 1.0);
  ASSERT_EQ(r.top.size(), 5u);
  EXPECT_EQ(r.top, (std::vector<double>{0.5, 0.75, 1.0, 1.0, 1.0}));
  EXPECT_NEAR(r.mm_dist, 22.95 / 7, 1e-6);  // float32 inputs: ~1e-7 relative
}

TEST(RPrecision, TiesCountInRowOrder) {
  // All texts equal: every motion is equally far from all 4, so a stable sort puts text j at
  // rank j and motion i's own text at rank i: top1 = 1/4, top2 = 2/4, top3 = 3/4.
  auto r = r_precision(torch::zeros({4, 3}), torch::ones({4, 3}), 4);
  EXPECT_DOUBLE_EQ(r.top1, 0.25);
  EXPECT_DOUBLE_EQ(r.top2, 0.5);
  EXPECT_DOUBLE_EQ(r.top3, 0.75);
  EXPECT_NEAR(r.mm_dist, std::sqrt(3.0), 1e-12);
}

TEST(RPrecision, BadInput) {
  auto t = torch::randn({40, 8});
  EXPECT_TRUE(contains(message_of([&] { r_precision(t, torch::randn({39, 8})); }), "must have the same shape"));
  EXPECT_TRUE(contains(message_of([&] { r_precision(t.narrow(0, 0, 31), t.narrow(0, 0, 31)); }),
                       "31 pairs make no complete batch of 32"));
  EXPECT_TRUE(contains(message_of([&] { r_precision(t, t, 0); }), "batch = 0"));
  EXPECT_TRUE(contains(message_of([&] { r_precision(t, t, 32, 0); }), "top_k = 0"));
  EXPECT_TRUE(contains(message_of([&] { r_precision(t.view({40, 2, 4}), t.view({40, 2, 4})); }), "argument 'text'"));
  auto nan = t.clone();
  nan[5][5] = std::numeric_limits<float>::quiet_NaN();
  EXPECT_TRUE(contains(message_of([&] { r_precision(t, nan); }), "argument 'motion' holds NaN"));
}

// ---- ADE / FDE -------------------------------------------------------------------------------

TEST(AdeFde, ConstantOffsetIsBothErrors) {
  torch::manual_seed(4);
  auto truth = torch::randn({10, 21, 3}, torch::kFloat64);
  auto pred = truth + torch::tensor({0.03, 0.04, 0.0}, torch::kFloat64);  // 5 cm off everywhere
  auto r = ade_fde(pred, truth);
  EXPECT_NEAR(r.ade, 0.05, 1e-12);
  EXPECT_NEAR(r.fde, 0.05, 1e-12);
  EXPECT_EQ(r.frames, 10);
  EXPECT_EQ(r.sequences, 1);
}

TEST(AdeFde, LinearlyGrowingErrorWithMasks) {
  // Frame t, joint j is off by 0.01 · t · (j + 1) m along x (J = 2: joint factors 1 and 2,
  // mean 1.5). Over frames 0..4: ADE = 0.015 · (0+1+2+3+4)/5 = 0.03, FDE = 0.015 · 4 = 0.06.
  const int64_t T = 5;
  auto truth = torch::zeros({T, 2, 3}, torch::kFloat64);
  auto pred = truth.clone();
  for (int64_t t = 0; t < T; ++t)
    for (int64_t j = 0; j < 2; ++j) pred[t][j][0] = 0.01 * t * (j + 1);
  auto all = ade_fde(pred, truth);
  EXPECT_NEAR(all.ade, 0.03, 1e-12);
  EXPECT_NEAR(all.fde, 0.06, 1e-12);

  // Frames 1..3: ADE = 0.015 · (1+2+3)/3 = 0.03, FDE = 0.015 · 3 = 0.045.
  auto mid = ade_fde(pred, truth, torch::tensor({false, true, true, true, false}));
  EXPECT_NEAR(mid.ade, 0.03, 1e-12);
  EXPECT_NEAR(mid.fde, 0.045, 1e-12);
  EXPECT_EQ(mid.frames, 3);

  // A batch: sequence 0 on frames 0..4, sequence 1 on frames 0..1. ADE pools the 7 frames:
  // 0.015 · (0+1+2+3+4 + 0+1)/7 = 0.015 · 11/7; FDE = (0.015 · 4 + 0.015 · 1)/2 = 0.0375.
  auto mask = torch::tensor({true, true, true, true, true, true, true, false, false, false}).view({2, T});
  auto batch = ade_fde(torch::stack({pred, pred}), torch::stack({truth, truth}), mask);
  EXPECT_NEAR(batch.ade, 0.015 * 11 / 7, 1e-12);
  EXPECT_NEAR(batch.fde, 0.0375, 1e-12);
  EXPECT_EQ(batch.frames, 7);
  EXPECT_EQ(batch.sequences, 2);

  // Frames outside the mask may hold padding, even NaN.
  auto padded = pred.clone();
  padded[4][0][0] = std::numeric_limits<double>::quiet_NaN();
  EXPECT_NEAR(ade_fde(padded, truth, torch::tensor({true, true, true, true, false})).fde, 0.045, 1e-12);
}

TEST(AdeFde, BadInput) {
  auto k = torch::zeros({5, 21, 3});
  EXPECT_TRUE(contains(message_of([&] { ade_fde(k, torch::zeros({5, 20, 3})); }), "argument 'truth'"));
  EXPECT_TRUE(contains(message_of([&] { ade_fde(torch::zeros({5, 21}), torch::zeros({5, 21})); }), "argument 'pred'"));
  EXPECT_TRUE(contains(message_of([&] { ade_fde(k, k, torch::ones({4}, torch::kBool)); }), "argument 'mask'"));
  EXPECT_TRUE(contains(message_of([&] { ade_fde(k, k, torch::ones({5})); }), "must be bool [T]"));
  EXPECT_TRUE(
      contains(message_of([&] { ade_fde(k, k, torch::zeros({5}, torch::kBool)); }), "selects no frame of sequence 0"));
  auto nan = k.clone();
  nan[2][3][1] = std::numeric_limits<float>::quiet_NaN();
  EXPECT_TRUE(contains(message_of([&] { ade_fde(nan, k); }), "argument 'pred' holds NaN"));
}

// ---- hand-object geometry --------------------------------------------------------------------

namespace {

// The right hand, flat and palm down over the 6 cm cube standing at the origin, its lowest
// vertex at height z per frame; the left hand 1 m away (the scene of tests/test_data.cpp).
struct CubeScene {
  std::shared_ptr<const hoi::objects::Object> cube;
  torch::Tensor palm_down = torch::tensor({1.f, 0.f, 0.f, 0.f, 0.f, -1.f, 0.f, 1.f, 0.f}).view({3, 3});

  CubeScene() { cube = hoi::objects::ObjectLibrary().get("cube"); }

  // One frame per lowest-vertex height; a height of 1 m or more puts the hand far from the cube.
  hoi::data::HoiSequence sequence(const std::vector<float>& lowest_z) const {
    const auto T = static_cast<int64_t>(lowest_z.size());
    auto v = torch::matmul(webxr(Side::kRight).template_vertices(), palm_down.t());  // [V,3], wrist at 0
    auto lowest = v[v.select(1, 2).argmin()];                                        // [3]
    auto rrot = torch::eye(3).expand({T, 16, 3, 3}).clone();
    rrot.select(1, 0).copy_(palm_down.expand({T, 3, 3}));
    auto wrist = torch::zeros({T, 3});
    for (int64_t t = 0; t < T; ++t)
      wrist[t] = lowest_z[t] >= 1 ? torch::tensor({0.5f, 0.5f, 0.5f}) : torch::tensor({0.f, 0.f, lowest_z[t]}) - lowest;
    auto eye = torch::eye(3).expand({T, 16, 3, 3}).clone();
    auto ct = torch::tensor({0.f, 0.f, cube->rest_height()}).expand({T, 3});
    return hoi::data::HoiSequence::from_components(eye, torch::ones({T, 3}), rrot, wrist, torch::zeros({T}),
                                                   torch::eye(3).expand({T, 3, 3}), ct, "cube");
  }
};

}  // namespace

TEST(Geometry, VolumeGrowsAsTheHandSinksIn) {
  REQUIRE_WEBXR_ASSETS();
  CubeScene scene;
  const auto& left = webxr(Side::kLeft);
  const auto& right = webxr(Side::kRight);
  // The cube's top is at z = 0.06: far away, resting 2 mm above it, then 1, 2 and 3 cm deep.
  std::vector<double> iv;
  for (float z : {5.f, 0.062f, 0.05f, 0.04f, 0.03f})
    iv.push_back(hand_object_geometry(scene.sequence({z}), left, right, *scene.cube).iv_cm3);
  EXPECT_EQ(iv[0], 0.0);
  EXPECT_EQ(iv[1], 0.0);
  EXPECT_GT(iv[2], 0.0);
  EXPECT_GT(iv[3], iv[2]);
  EXPECT_GT(iv[4], iv[3]);
  EXPECT_LT(iv[4], 6 * 6 * 3.0);  // less than the 6 x 6 x 3 cm slab the hand sank into
}

TEST(Geometry, SequenceMeasuresAgreeWithTheFrameFunctions) {
  REQUIRE_WEBXR_ASSETS();
  CubeScene scene;
  const auto& left = webxr(Side::kLeft);
  const auto& right = webxr(Side::kRight);
  // Far, touching (2 mm above), 1 cm, 2 cm and 0.5 cm deep: the right hand touches the cube in
  // frames 1..4 and never the left, so the contact ratio is 4/5; the deepest vertex is 20 mm in.
  auto seq = scene.sequence({5.f, 0.062f, 0.05f, 0.04f, 0.055f});
  GeometryOptions every;
  every.iv_frames = 0;
  auto g = hand_object_geometry(seq, left, right, *scene.cube, every);
  EXPECT_EQ(g.frames, 5);
  EXPECT_EQ(g.iv_sampled, 5);
  EXPECT_DOUBLE_EQ(g.contact_ratio, 0.8);
  EXPECT_NEAR(g.max_depth_mm, 20.0, 2.0);

  // The volume is the mean over frames of both hands' measure::interpenetration_volume, computed
  // here on every hand and frame (no distance filter) in m³ -> cm³.
  auto posed = hoi::measure::pose_sequence(seq, left, right);
  std::vector<double> frame_cm3(5, 0.0);
  for (int64_t t = 0; t < 5; ++t)
    frame_cm3[t] = (hoi::measure::interpenetration_volume(posed, left, Side::kLeft, t, *scene.cube) +
                    hoi::measure::interpenetration_volume(posed, right, Side::kRight, t, *scene.cube)) *
                   1e6;
  double sum = 0;
  for (double v : frame_cm3) sum += v;
  ASSERT_GT(frame_cm3[3], 0.0);
  EXPECT_NEAR(g.iv_cm3, sum / 5, 1e-9);

  // Two sampled frames of five: the centres of [0, 2.5) and [2.5, 5), frames 1 and 3.
  GeometryOptions two;
  two.iv_frames = 2;
  auto g2 = hand_object_geometry(posed, left, right, *scene.cube, two);
  EXPECT_EQ(g2.iv_sampled, 2);
  EXPECT_NEAR(g2.iv_cm3, (frame_cm3[1] + frame_cm3[3]) / 2, 1e-9);
  EXPECT_DOUBLE_EQ(g2.contact_ratio, g.contact_ratio);
}

TEST(Geometry, BadInput) {
  REQUIRE_WEBXR_ASSETS();
  CubeScene scene;
  const auto& left = webxr(Side::kLeft);
  const auto& right = webxr(Side::kRight);
  auto seq = scene.sequence({5.f});
  auto mug = hoi::objects::ObjectLibrary().get("mug");
  EXPECT_TRUE(
      contains(message_of([&] { hand_object_geometry(seq, left, right, *mug); }), "of object 'cube', not 'mug'"));
  EXPECT_TRUE(
      contains(message_of([&] { hand_object_geometry(seq, right, left, *scene.cube); }), "left hand model first"));
  GeometryOptions bad;
  bad.iv_frames = -1;
  EXPECT_TRUE(
      contains(message_of([&] { hand_object_geometry(seq, left, right, *scene.cube, bad); }), "iv_frames = -1"));
}

// ---- confidence intervals --------------------------------------------------------------------

TEST(Interval, MeanAndHalfWidthOfAKnownVector) {
  // {1, 2, 3, 4, 5}: mean 3, sample variance 10/4 = 2.5, half width 1.96 · √2.5 / √5 =
  // 1.96 · √0.5 = 1.3859292911256331 (the population sd, √2, would give 1.2396).
  auto ci = mean_ci95({1, 2, 3, 4, 5});
  EXPECT_DOUBLE_EQ(ci.mean, 3.0);
  EXPECT_NEAR(ci.half_width, 1.3859292911256331, 1e-14);
  EXPECT_EQ(ci.n, 5);
  EXPECT_EQ(format_interval(ci), "3.00 \u00b1 1.39");
  EXPECT_EQ(format_interval(ci, 3), "3.000 \u00b1 1.386");
  EXPECT_EQ(format_interval(mean_ci95({7, 7, 7})), "7.00 \u00b1 0.00");
}

TEST(Interval, BadInput) {
  EXPECT_TRUE(contains(message_of([] { mean_ci95({1.0}); }), "run at least 2"));
  EXPECT_TRUE(contains(message_of([] { mean_ci95({1.0, std::nan("")}); }), "repeat 1"));
  EXPECT_TRUE(contains(message_of([] { format_interval({}, -1); }), "decimals = -1"));
}

// ---- typed protocol results ------------------------------------------------------------------

TEST(ProtocolScores, JsonHasTheTableKeysAndNullForWhatWasNotMeasured) {
  hoi::eval::MotionScores m;
  m.sequences = 500;
  m.repeats = 20;
  m.fid = {0.5, 0.0};
  m.r_precision[2] = {0.7, 0.01};
  auto j = m.to_json();
  EXPECT_EQ(j["sequences"], 500);
  EXPECT_DOUBLE_EQ(j["r_precision_top3"]["mean"].get<double>(), 0.7);
  EXPECT_DOUBLE_EQ(j["r_precision_top3"]["ci95"].get<double>(), 0.01);
  EXPECT_TRUE(j["multimodality"].is_null());
  EXPECT_TRUE(j["iv_cm3"].is_null());
  m.multimodality = hoi::eval::Estimate{0.3, 0.02};
  m.iv_cm3 = hoi::eval::Estimate{1.5, 0.0};
  m.iv_sequences = 32;
  j = m.to_json();
  EXPECT_DOUBLE_EQ(j["multimodality"]["mean"].get<double>(), 0.3);
  EXPECT_EQ(j["iv_cm3"]["sequences"], 32);
  // The tables read the JSON: every column of Table 1 is filled.
  const auto row = hoi::eval::motion_table({{"x", j}});
  EXPECT_NE(row.find("70.00"), std::string::npos) << row;

  hoi::eval::TextScores t;
  t.sequences = 100;
  EXPECT_FALSE(t.to_json().contains("bleu1"));  // no references: no overlap columns
  t.overlap = hoi::eval::CaptionScores{0.5, 0.2, 0.4, 1.1};
  EXPECT_DOUBLE_EQ(t.to_json()["cider"]["mean"].get<double>(), 1.1);
}
