// The evaluation metrics of the paper's tables (§4.3): FID, Diversity, MultiModality,
// R-Precision and MM-Dist over evaluator embeddings (Guo et al.'s HumanML3D protocol), ADE/FDE
// over keypoints, hand-object geometry (interpenetration volume, depth, contact) and the 95%
// confidence interval over repeats. Definitions and protocol choices: docs/eval_metrics.md.
//
// All arithmetic is in float64 on the CPU whatever the inputs' dtype and device. Bad input
// (wrong rank, mismatched sizes, NaN/Inf, too few rows) throws hoi::Error naming the argument.
#pragma once
#include <torch/types.h>

#include <cstdint>
#include <string>
#include <vector>

#include "hoi/data/hoi_sequence.h"
#include "hoi/hand/hand_model.h"
#include "hoi/measure/contact.h"
#include "hoi/objects/object.h"

namespace hoi::eval {

// ---- distribution metrics over embeddings [N, D] -------------------------------------------

// A Gaussian fitted to embeddings: the sample mean and the unbiased (n - 1) covariance, as
// numpy.cov(rowvar=False) computes them in Guo et al.'s evaluation.
struct GaussianStats {
  torch::Tensor mean;  // [D] float64
  torch::Tensor cov;   // [D, D] float64, symmetric positive semi-definite
  int64_t n = 0;       // rows fitted (0 when built from known parameters)
};

// Fits x [N, D] (N >= 2).
GaussianStats gaussian_fit(const torch::Tensor& x);

// Fréchet distance between two Gaussians: |μa − μb|² + tr(Σa + Σb − 2 (Σa Σb)^½). The trace of
// the square root is taken as Σ √λ over the eigenvalues of the symmetric PSD Σa^½ Σb Σa^½ (same
// spectrum as Σa Σb), so singular covariances (N <= D) give a finite value, never NaN.
double fid(const GaussianStats& a, const GaussianStats& b);
// The same between the Gaussian fits of a [Na, D] and b [Nb, D].
double fid(const torch::Tensor& a, const torch::Tensor& b);

// FID's two terms: where the embeddings sit and how they spread. fid() = max(mean + cov, 0).
struct FidTerms {
  double mean = 0;  // |μa − μb|²
  double cov = 0;   // tr(Σa + Σb − 2 (Σa Σb)^½)
};
FidTerms fid_terms(const GaussianStats& a, const GaussianStats& b);
FidTerms fid_terms(const torch::Tensor& a, const torch::Tensor& b);

// Mean Euclidean distance between x[i_k] and x[j_k], k < pairs, where i and j are two
// independent draws of `pairs` distinct rows (Guo et al.; 300 pairs). Needs 2 <= pairs <= N.
double diversity(const torch::Tensor& x, int pairs = 300, uint64_t seed = 0);

// Guo et al.'s MultiModality of x [T, R, D] (R generations for each of T texts): per text, the
// mean distance over `pairs` pairs drawn as in diversity() among its R generations; averaged
// over texts. Needs 2 <= pairs <= R (the protocol: R = 30 generations, 10 pairs).
double multimodality(const torch::Tensor& x, int pairs = 10, uint64_t seed = 0);

// ---- retrieval: R-Precision and MM-Dist -----------------------------------------------------

struct RPrecision {
  double top1 = 0, top2 = 0, top3 = 0;  // fraction of motions whose own text is within the 1/2/3 nearest
  std::vector<double> top;              // [top_k]: top[k-1] = fraction within the k nearest
  double mm_dist = 0;                   // mean |text_i − motion_i| over all N pairs
  int64_t batches = 0;                  // complete batches ranked (an incomplete last one is dropped)
};

// text and motion [N, D], row i a matched pair. The pairs are split into consecutive batches of
// `batch` (32 in the protocol); in each, the batch's texts are ranked by Euclidean distance to
// each motion, ties broken by row order. Needs N >= batch and 1 <= top_k.
RPrecision r_precision(const torch::Tensor& text, const torch::Tensor& motion, int batch = 32, int top_k = 3);

// ---- prediction and interpolation: ADE / FDE ------------------------------------------------

struct AdeFde {
  double ade = 0;      // metres: mean Euclidean error over evaluated frames and joints
  double fde = 0;      // metres: mean over sequences of the error at the last evaluated frame
  int64_t frames = 0;  // evaluated frames, all sequences together
  int64_t sequences = 0;
};

// pred and truth [T, J, 3] or [B, T, J, 3] keypoints in metres; mask [T] or [B, T] bool (every
// frame when undefined) selects the evaluated frames (the predicted span), and each sequence
// needs at least one. ADE pools every evaluated (frame, joint); FDE takes each sequence's last
// evaluated frame. Only evaluated frames need to be finite.
AdeFde ade_fde(const torch::Tensor& pred, const torch::Tensor& truth, const torch::Tensor& mask = {});

// ---- hand-object geometry of a sequence -----------------------------------------------------

struct GeometryOptions {
  measure::ContactOptions contact;  // what counts as touching (5 mm, 8 vertices)
  int iv_frames = 32;               // frames spread evenly over the sequence whose volume is measured; 0 = all
  float near_m = 0.005f;            // a hand farther than this from the object has no volume (measure::StatsOptions)
  float iv_pitch_m = 0.005f;        // voxel pitch of the interpenetration volume
};

struct GeometryMeasures {
  double iv_cm3 = 0;         // mean over the sampled frames of both hands' interpenetration volume
  double max_depth_mm = 0;   // deepest hand vertex inside the object, over all frames and both hands
  double contact_ratio = 0;  // fraction of frames where either hand touches the object
  int64_t frames = 0;        // frames of the sequence
  int64_t iv_sampled = 0;    // frames whose volume was sampled
};

// Measures a sequence posed with measure::pose_sequence: depth and contact from measure::measure_frames
// on every frame, the volume from measure::interpenetration_volume on the sampled frames.
GeometryMeasures hand_object_geometry(const measure::PosedSequence& posed, const hand::HandModel& left,
                                      const hand::HandModel& right, const objects::Object& object,
                                      const GeometryOptions& options = {});
// Poses `seq` (left hand model first) and measures it; `object` must be the sequence's object.
GeometryMeasures hand_object_geometry(const data::HoiSequence& seq, const hand::HandModel& left,
                                      const hand::HandModel& right, const objects::Object& object,
                                      const GeometryOptions& options = {});

// ---- repeats --------------------------------------------------------------------------------

// mean ± half_width, the 95% confidence interval of a metric over repeated evaluations.
struct Interval {
  double mean = 0;
  double half_width = 0;
  int64_t n = 0;
};

// mean ± 1.96 · s / √n with s the sample standard deviation (n − 1); the paper reports 20
// repeats. Needs n >= 2 finite values.
Interval mean_ci95(const std::vector<double>& repeats);

// "12.34 ± 0.56" with `decimals` digits after the point, for Markdown tables.
std::string format_interval(const Interval& interval, int decimals = 2);

}  // namespace hoi::eval
