// Evaluation metrics: Fréchet distance, diversity, multimodality, R-precision, ADE/FDE,
// hand-object geometry and confidence intervals (definitions in docs/eval_metrics.md).
#include "hoi/eval/metrics.h"

#include <torch/torch.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <limits>
#include <random>
#include <sstream>

#include "hoi/core/error.h"

namespace hoi::eval {

namespace {

std::string shape_of(const torch::Tensor& x) {
  std::ostringstream s;
  s << x.sizes();
  return s.str();
}

// Float64 on the CPU: every metric is a reduction whose float32 rounding would show in the
// digits the tables report (FID subtracts traces of similar size).
torch::Tensor f64(const torch::Tensor& x) { return x.detach().to(torch::kCPU, torch::kFloat64).contiguous(); }

void check_finite(const torch::Tensor& x, const std::string& fn, const std::string& arg) {
  if (!torch::isfinite(x).all().item<bool>())
    throw Error(fn + ": argument '" + arg + "' holds NaN or Inf: drop or fix the non-finite rows before evaluating");
}

// x must be [N, D] with N >= min_rows, D >= 1, a floating type and finite; returned as float64.
torch::Tensor embeddings(const torch::Tensor& x, const std::string& fn, const std::string& arg, int64_t min_rows) {
  if (!x.defined()) throw Error(fn + ": argument '" + arg + "' is an undefined tensor: pass embeddings [N, D]");
  if (x.dim() != 2 || x.size(1) < 1)
    throw Error(fn + ": argument '" + arg + "' is " + shape_of(x) +
                " but must be embeddings [N, D]: one row per sample");
  if (!x.is_floating_point())
    throw Error(fn + ": argument '" + arg + "' has an integer dtype: pass floating-point embeddings");
  if (x.size(0) < min_rows)
    throw Error(fn + ": argument '" + arg + "' has " + std::to_string(x.size(0)) + " rows but needs at least " +
                std::to_string(min_rows) + ": evaluate more samples");
  check_finite(x, fn, arg);
  return f64(x);
}

// An unbiased draw from [0, m): the plain modulo would favour small values, and
// std::uniform_int_distribution differs between standard libraries, which would make the same
// seed give different numbers on different machines.
uint64_t bounded(std::mt19937_64& rng, uint64_t m) {
  const uint64_t limit = std::numeric_limits<uint64_t>::max() - std::numeric_limits<uint64_t>::max() % m;
  uint64_t r;
  do r = rng();
  while (r >= limit);
  return r % m;
}

// k distinct indices of [0, n) in random order (partial Fisher-Yates): numpy's
// random.choice(n, k, replace=False), which Guo et al. draw both index sets with.
torch::Tensor distinct_indices(int64_t n, int64_t k, std::mt19937_64& rng) {
  std::vector<int64_t> idx(static_cast<size_t>(n));
  for (int64_t i = 0; i < n; ++i) idx[i] = i;
  for (int64_t i = 0; i < k; ++i)
    std::swap(idx[i], idx[i + static_cast<int64_t>(bounded(rng, static_cast<uint64_t>(n - i)))]);
  idx.resize(static_cast<size_t>(k));
  return torch::tensor(idx, torch::kInt64);
}

// Mean distance between rows i_k and j_k of x [N, D] over two draws of `pairs` distinct rows.
double mean_pair_distance(const torch::Tensor& x, int64_t pairs, std::mt19937_64& rng) {
  auto i = distinct_indices(x.size(0), pairs, rng);
  auto j = distinct_indices(x.size(0), pairs, rng);
  return (x.index_select(0, i) - x.index_select(0, j)).norm(2, 1).mean().item<double>();  // [pairs] -> 1
}

// Square root of a symmetric PSD matrix [D, D] by eigen-decomposition; eigenvalues that rounding
// made slightly negative are taken as 0 (the matrix is PSD by construction).
torch::Tensor psd_sqrt(const torch::Tensor& s) {
  auto [w, v] = torch::linalg_eigh(s);                                  // [D], [D, D]
  return torch::matmul(v * w.clamp_min(0).sqrt().unsqueeze(0), v.t());  // V diag(√w) Vᵀ
}

void check_stats(const GaussianStats& s, const std::string& arg) {
  if (!s.mean.defined() || !s.cov.defined() || s.mean.dim() != 1 || s.mean.size(0) < 1 ||
      s.cov.sizes() != c10::IntArrayRef{s.mean.size(0), s.mean.size(0)})
    throw Error("fid: GaussianStats '" + arg + "' has mean " + (s.mean.defined() ? shape_of(s.mean) : "undefined") +
                " and cov " + (s.cov.defined() ? shape_of(s.cov) : "undefined") +
                " but needs mean [D] and cov [D, D]: build it with gaussian_fit");
  check_finite(s.mean, "fid", arg + ".mean");
  check_finite(s.cov, "fid", arg + ".cov");
  auto c = f64(s.cov);
  const double scale = std::max(c.abs().max().item<double>(), 1e-300);
  if ((c - c.t()).abs().max().item<double>() > 1e-9 * scale)
    throw Error("fid: GaussianStats '" + arg + ".cov' is not symmetric: pass a covariance matrix");
}

}  // namespace

// ---- distribution metrics --------------------------------------------------------------------

GaussianStats gaussian_fit(const torch::Tensor& x) {
  auto e = embeddings(x, "gaussian_fit", "x", 2);  // [N, D]
  GaussianStats s;
  s.n = e.size(0);
  s.mean = e.mean(0);                                                          // [D]
  auto centred = e - s.mean;                                                   // [N, D]
  s.cov = torch::matmul(centred.t(), centred) / static_cast<double>(s.n - 1);  // [D, D]
  return s;
}

FidTerms fid_terms(const GaussianStats& a, const GaussianStats& b) {
  check_stats(a, "a");
  check_stats(b, "b");
  if (a.mean.size(0) != b.mean.size(0))
    throw Error("fid: the Gaussians have dimensions " + std::to_string(a.mean.size(0)) + " and " +
                std::to_string(b.mean.size(0)) + ": compare embeddings of the same evaluator");
  auto ma = f64(a.mean), mb = f64(b.mean);
  auto ca = f64(a.cov), cb = f64(b.cov);
  ca = (ca + ca.t()) / 2;
  cb = (cb + cb.t()) / 2;
  // tr((Σa Σb)^½) = Σ √λ(Σa Σb), and Σa Σb has the spectrum of the symmetric PSD Σa^½ Σb Σa^½
  // (similar matrices when Σa is invertible, by continuity otherwise): its eigenvalues are real
  // and non-negative up to rounding, unlike those of the non-symmetric product scipy's sqrtm sees.
  auto ra = psd_sqrt(ca);
  auto m = torch::matmul(torch::matmul(ra, cb), ra);  // [D, D]
  m = (m + m.t()) / 2;
  const double tr_sqrt = torch::linalg_eigvalsh(m).clamp_min(0).sqrt().sum().item<double>();
  FidTerms t;
  t.mean = (ma - mb).pow(2).sum().item<double>();
  t.cov = ca.trace().item<double>() + cb.trace().item<double>() - 2 * tr_sqrt;
  return t;
}

double fid(const GaussianStats& a, const GaussianStats& b) {
  const auto t = fid_terms(a, b);
  // A Fréchet distance is >= 0; for identical Gaussians rounding leaves ~1e-12 either side.
  return std::max(t.mean + t.cov, 0.0);
}

FidTerms fid_terms(const torch::Tensor& a, const torch::Tensor& b) {
  auto ea = embeddings(a, "fid", "a", 2), eb = embeddings(b, "fid", "b", 2);
  if (ea.size(1) != eb.size(1))
    throw Error("fid: arguments 'a' " + shape_of(a) + " and 'b' " + shape_of(b) +
                " differ in embedding width: compare embeddings of the same evaluator");
  return fid_terms(gaussian_fit(ea), gaussian_fit(eb));
}

double fid(const torch::Tensor& a, const torch::Tensor& b) {
  const auto t = fid_terms(a, b);
  return std::max(t.mean + t.cov, 0.0);
}

double diversity(const torch::Tensor& x, int pairs, uint64_t seed) {
  auto e = embeddings(x, "diversity", "x", 2);
  if (pairs < 1 || pairs > e.size(0))
    throw Error("diversity: pairs = " + std::to_string(pairs) + " must be in [1, N = " + std::to_string(e.size(0)) +
                "] (each index set is drawn without replacement): pass fewer pairs or more samples");
  std::mt19937_64 rng(seed);
  return mean_pair_distance(e, pairs, rng);
}

double multimodality(const torch::Tensor& x, int pairs, uint64_t seed) {
  if (!x.defined() || x.dim() != 3 || x.size(0) < 1 || x.size(2) < 1)
    throw Error("multimodality: argument 'x' is " + (x.defined() ? shape_of(x) : std::string("undefined")) +
                " but must be [T, R, D]: R generations of each of T texts");
  if (!x.is_floating_point())
    throw Error("multimodality: argument 'x' has an integer dtype: pass floating-point embeddings");
  const int64_t R = x.size(1);
  if (R < 2 || pairs < 1 || pairs > R)
    throw Error("multimodality: pairs = " + std::to_string(pairs) + " with R = " + std::to_string(R) +
                " generations per text; needs R >= 2 and 1 <= pairs <= R (pairs are drawn without replacement): "
                "generate more per text or pass fewer pairs");
  check_finite(x, "multimodality", "x");
  auto e = f64(x);  // [T, R, D]
  std::mt19937_64 rng(seed);
  double sum = 0;
  for (int64_t t = 0; t < e.size(0); ++t) sum += mean_pair_distance(e[t], pairs, rng);
  return sum / static_cast<double>(e.size(0));
}

// ---- retrieval -------------------------------------------------------------------------------

RPrecision r_precision(const torch::Tensor& text, const torch::Tensor& motion, int batch, int top_k) {
  if (batch < 1) throw Error("r_precision: batch = " + std::to_string(batch) + " must be >= 1 (the protocol uses 32)");
  if (top_k < 1) throw Error("r_precision: top_k = " + std::to_string(top_k) + " must be >= 1 (the protocol uses 3)");
  auto t = embeddings(text, "r_precision", "text", 1), m = embeddings(motion, "r_precision", "motion", 1);
  if (t.sizes() != m.sizes())
    throw Error("r_precision: 'text' " + shape_of(text) + " and 'motion' " + shape_of(motion) +
                " must have the same shape: row i of each is one matched pair");
  const int64_t N = t.size(0);
  if (N < batch)
    throw Error("r_precision: " + std::to_string(N) + " pairs make no complete batch of " + std::to_string(batch) +
                ": evaluate at least " + std::to_string(batch) + " pairs or pass a smaller batch");
  RPrecision r;
  r.batches = N / batch;
  // within[k] = motions whose own text has rank k among the batch's texts (0 = nearest).
  std::vector<int64_t> within(static_cast<size_t>(batch), 0);
  for (int64_t b = 0; b < r.batches; ++b) {
    auto tb = t.narrow(0, b * batch, batch), mb = m.narrow(0, b * batch, batch);  // [B, D]
    // Distances by differences, not cdist's |a|² + |b|² − 2ab, so that ties stay exact.
    auto d = (mb.unsqueeze(1) - tb.unsqueeze(0)).norm(2, -1).contiguous();  // [B motions, B texts]
    auto a = d.accessor<double, 2>();
    for (int64_t i = 0; i < batch; ++i) {
      int64_t rank = 0;
      for (int64_t j = 0; j < batch; ++j)
        rank += a[i][j] < a[i][i] || (a[i][j] == a[i][i] && j < i);  // a stable sort's rank
      ++within[rank];
    }
  }
  const double ranked = static_cast<double>(r.batches * batch);
  auto fraction_within = [&](int k) {
    int64_t hits = 0;
    for (int j = 0; j < std::min(k, batch); ++j) hits += within[j];
    return static_cast<double>(hits) / ranked;
  };
  for (int k = 1; k <= top_k; ++k) r.top.push_back(fraction_within(k));
  r.top1 = fraction_within(1);
  r.top2 = fraction_within(2);
  r.top3 = fraction_within(3);
  r.mm_dist = (t - m).norm(2, 1).mean().item<double>();
  return r;
}

// ---- ADE / FDE -------------------------------------------------------------------------------

AdeFde ade_fde(const torch::Tensor& pred, const torch::Tensor& truth, const torch::Tensor& mask) {
  if (!pred.defined() || (pred.dim() != 3 && pred.dim() != 4) || pred.size(-1) != 3)
    throw Error("ade_fde: argument 'pred' is " + (pred.defined() ? shape_of(pred) : std::string("undefined")) +
                " but must be keypoints [T, J, 3] or [B, T, J, 3]");
  if (!truth.defined() || truth.sizes() != pred.sizes())
    throw Error("ade_fde: argument 'truth' is " + (truth.defined() ? shape_of(truth) : std::string("undefined")) +
                " but must match 'pred' " + shape_of(pred) + ": compare the same frames and joints");
  if (!pred.is_floating_point() || !truth.is_floating_point())
    throw Error("ade_fde: 'pred' and 'truth' must be floating-point keypoints in metres");
  auto p = f64(pred.dim() == 3 ? pred.unsqueeze(0) : pred);  // [B, T, J, 3]
  auto g = f64(truth.dim() == 3 ? truth.unsqueeze(0) : truth);
  const int64_t B = p.size(0), T = p.size(1), J = p.size(2);
  if (B < 1 || T < 1 || J < 1)
    throw Error("ade_fde: 'pred' " + shape_of(pred) + " is empty: pass at least one frame and one joint");
  torch::Tensor valid;  // [B, T] bool
  if (!mask.defined()) {
    valid = torch::ones({B, T}, torch::kBool);
  } else {
    const auto want = pred.dim() == 3 ? std::vector<int64_t>{T} : std::vector<int64_t>{B, T};
    if (mask.scalar_type() != torch::kBool || mask.sizes() != c10::IntArrayRef(want))
      throw Error("ade_fde: argument 'mask' is " + shape_of(mask) + " of " +
                  std::string(c10::toString(mask.scalar_type())) + " but must be bool " +
                  (pred.dim() == 3 ? "[T]" : "[B, T]") + " matching 'pred' " + shape_of(pred) +
                  ": true on the frames to evaluate");
    valid = mask.to(torch::kCPU).reshape({B, T});
  }
  auto counts = valid.sum(1);  // [B]
  for (int64_t b = 0; b < B; ++b)
    if (counts[b].item<int64_t>() == 0)
      throw Error("ade_fde: 'mask' selects no frame of sequence " + std::to_string(b) +
                  ": every sequence needs at least one evaluated frame");
  auto pv = p.index({valid}), gv = g.index({valid});  // [M, J, 3]
  // Frames outside the mask may be padding; only those evaluated must be finite.
  check_finite(pv, "ade_fde", "pred");
  check_finite(gv, "ade_fde", "truth");
  AdeFde r;
  r.sequences = B;
  r.frames = pv.size(0);
  r.ade = (pv - gv).norm(2, -1).mean().item<double>();
  // The last true frame of each row: argmax of (t + 1) · valid.
  auto last = (valid.to(torch::kInt64) * torch::arange(1, T + 1, torch::kInt64)).argmax(1);  // [B]
  auto rows = torch::arange(B, torch::kInt64);
  auto pf = p.index({rows, last}), gf = g.index({rows, last});  // [B, J, 3]
  r.fde = (pf - gf).norm(2, -1).mean(1).mean().item<double>();
  return r;
}

// ---- hand-object geometry --------------------------------------------------------------------

GeometryMeasures hand_object_geometry(const measure::PosedSequence& posed, const hand::HandModel& left,
                                      const hand::HandModel& right, const objects::Object& object,
                                      const GeometryOptions& options) {
  if (left.side() != hand::Side::kLeft || right.side() != hand::Side::kRight)
    throw Error("hand_object_geometry: pass the left hand model first, then the right one");
  if (options.iv_frames < 0)
    throw Error("hand_object_geometry: iv_frames = " + std::to_string(options.iv_frames) +
                " must be >= 0 (0 = every frame)");
  if (!(options.iv_pitch_m > 0) || !(options.near_m >= 0))
    throw Error("hand_object_geometry: iv_pitch_m must be > 0 and near_m >= 0");
  if (!posed.angle.defined() || posed.angle.dim() != 1 || posed.angle.size(0) < 1)
    throw Error("hand_object_geometry: the posed sequence has no frames: pose it with measure::pose_sequence");
  torch::NoGradGuard no_grad;
  const int64_t T = posed.angle.size(0);
  const measure::FrameMeasures fm = measure::measure_frames(posed, object, options.contact);
  GeometryMeasures g;
  g.frames = T;
  for (int s = 0; s < 2; ++s)
    g.max_depth_mm = std::max(g.max_depth_mm, fm.penetration_m[s].max().item<double>() * 1000.0);
  g.contact_ratio = (fm.contact[0] | fm.contact[1]).to(torch::kFloat64).mean().item<double>();

  // Frames spread evenly (the centre of each of k equal spans). A hand not within near_m of the
  // object is given no volume without voxelising it: to overlap, the object's surface would have
  // to cross a hand triangle while keeping more than near_m from all three of its corners, and
  // the hand's triangles are smaller than that (the sampling rule of measure::dataset_stats).
  const int64_t k = options.iv_frames == 0 ? T : std::min<int64_t>(options.iv_frames, T);
  const hand::HandModel* models[2] = {&left, &right};
  double volume_m3 = 0;
  for (int64_t j = 0; j < k; ++j) {
    const int64_t t = (2 * j + 1) * T / (2 * k);
    for (int s = 0; s < 2; ++s)
      if (fm.distance_m[s][t].item<float>() < options.near_m)
        volume_m3 += measure::interpenetration_volume(posed, *models[s], static_cast<hand::Side>(s), t, object,
                                                      options.iv_pitch_m);
  }
  g.iv_sampled = k;
  g.iv_cm3 = volume_m3 * 1e6 / static_cast<double>(k);
  return g;
}

GeometryMeasures hand_object_geometry(const data::HoiSequence& seq, const hand::HandModel& left,
                                      const hand::HandModel& right, const objects::Object& object,
                                      const GeometryOptions& options) {
  if (seq.object != object.name())
    throw Error("hand_object_geometry: the sequence is of object '" + seq.object + "', not '" + object.name() +
                "': pass the sequence's own object from the library");
  seq.validate("hand_object_geometry: argument 'seq'");
  return hand_object_geometry(measure::pose_sequence(seq, left, right), left, right, object, options);
}

// ---- repeats ---------------------------------------------------------------------------------

Interval mean_ci95(const std::vector<double>& repeats) {
  const auto n = static_cast<int64_t>(repeats.size());
  if (n < 2)
    throw Error("mean_ci95: " + std::to_string(n) +
                " repeats give no confidence interval: run at least 2 (the "
                "protocol runs 20)");
  double sum = 0;
  for (size_t i = 0; i < repeats.size(); ++i) {
    if (!std::isfinite(repeats[i]))
      throw Error("mean_ci95: repeat " + std::to_string(i) + " is " + std::to_string(repeats[i]) +
                  ": every repeat must be finite");
    sum += repeats[i];
  }
  Interval ci;
  ci.n = n;
  ci.mean = sum / static_cast<double>(n);
  double ss = 0;
  for (double x : repeats) ss += (x - ci.mean) * (x - ci.mean);
  ci.half_width = 1.96 * std::sqrt(ss / static_cast<double>(n - 1)) / std::sqrt(static_cast<double>(n));
  return ci;
}

std::string format_interval(const Interval& interval, int decimals) {
  if (decimals < 0 || decimals > 12)
    throw Error("format_interval: decimals = " + std::to_string(decimals) + " must be in [0, 12]");
  char buf[128];
  std::snprintf(buf, sizeof buf, "%.*f \u00b1 %.*f", decimals, interval.mean, decimals, interval.half_width);
  return buf;
}

}  // namespace hoi::eval
