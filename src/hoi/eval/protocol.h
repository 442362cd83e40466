// The evaluation protocol of Guo et al. as the paper adapts it (§4.3): generated HOI sequences or
// captions read through the evaluator against the test split, over repeats with different seeds,
// reported as mean ± 95% interval; and the baselines that bound the metrics (real data, random
// training sequences, caption retrieval, noisy copies of the truth).
#pragma once
#include <nlohmann/json.hpp>

#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include "hoi/data/dataset.h"
#include "hoi/eval/caption_metrics.h"
#include "hoi/eval/evaluator.h"
#include "hoi/eval/metrics.h"

namespace hoi::eval {

// A folder of generated motion is a dataset folder whose sequence ids name the test sequence they
// answer: `<test id>` or `<test id>__<k>` for the k-th of several generations (MultiModality).
std::string generated_source_id(const std::string& generated_id);

struct MotionProtocolOptions {
  std::string split = "test";    // the real sequences the generations answer
  int repeats = 20;              // seeds 0 … repeats-1: caption choice, batch order, diversity pairs
  int batch = 32;                // R-Precision batch size
  int diversity_pairs = 300;     // capped at the number of generations
  int multimodality_pairs = 10;  // capped at the generations per text; needs >= 2 per text
  int iv_sequences = 32;         // generated sequences whose interpenetration volume is measured (0 = none)
  int iv_frames = 8;             // frames per sequence for the volume
  uint64_t seed = 0;
};

// A metric over the repeats: the mean and the half-width of its 95% interval (0 where the inputs
// fix the value, e.g. FID of fixed generations). JSON {"mean", "ci95"}.
struct Estimate {
  double mean = 0;
  double ci95 = 0;
  nlohmann::json to_json() const { return {{"mean", mean}, {"ci95", ci95}}; }
};

// Table 1's measures of generated motion.
struct MotionScores {
  int64_t sequences = 0;  // matched test sequences
  int repeats = 0;
  Estimate fid;                           // generations against the real split (fixed: ci95 0)
  FidTerms fid_terms;                     // its mean and covariance terms
  Estimate diversity;                     // of the generations
  double diversity_real = 0;              // of the real split, the value Diversity should approach
  Estimate r_precision[3];                // top-1/2/3, captions against generations, batches of `batch`
  Estimate mm_dist;                       // mean distance of matched caption and generation
  std::optional<Estimate> multimodality;  // only with several generations per text
  std::optional<Estimate> iv_cm3;         // interpenetration volume, when measured
  int64_t iv_sequences = 0;               // the generations iv_cm3 was measured on
  // {"sequences", "repeats", "fid", "fid_mean_term", "fid_cov_term", "diversity", "diversity_real",
  // "r_precision_top1/2/3", "mm_dist", "multimodality" (null when absent), "iv_cm3" (null, or with "sequences")}.
  nlohmann::json to_json() const;
};

MotionScores evaluate_motion(const Evaluator& evaluator, const data::Dataset& real, const data::Dataset& generated,
                             const MotionProtocolOptions& options);

// Generated captions: one per test id (JSON lines {"id", "text"}).
struct GeneratedText {
  std::string id, text;
};
std::vector<GeneratedText> load_generated_text(const std::string& path);
// Table 4's measures of generated captions.
struct TextScores {
  int64_t sequences = 0;  // test sequences with a generated caption
  int repeats = 0;
  Estimate r_precision[3];  // top-1/2/3, captions against the real motions
  Estimate mm_dist;
  std::optional<CaptionScores> overlap;  // against the reference captions, when every sequence has some
  // {"sequences", "repeats", "r_precision_top1/2/3", "mm_dist"} and, with overlap, "bleu1",
  // "bleu4", "rouge_l", "cider" as {"mean", "ci95": 0}.
  nlohmann::json to_json() const;
};

// R-Precision top-1/2/3 and MM-Dist of the generated captions against the real motions (Table 4),
// and, when every sequence has reference captions, BLEU-1/4, ROUGE-L and CIDEr-D against them.
TextScores evaluate_text(const Evaluator& evaluator, const data::Dataset& real, const std::vector<GeneratedText>& texts,
                         const MotionProtocolOptions& options);

// Baseline "generations" for a split, written as a generated folder (or text file for captions):
// "real" (the sequences themselves), "random" (a random training sequence per test sequence),
// "retrieval" (the training sequence whose captions share the most words), "noise" (the truth plus
// Gaussian noise of `sigma` feature standard deviations), "mean" (the mean motion of the object's
// training sequences, each resampled to the test length, rotations re-orthonormalised).
// Captions: "real" (the first caption), "random" (a random training caption), "nearest" (the first
// caption of the training sequence nearest in the evaluator's motion space; needs `evaluator`).
void write_motion_baseline(const data::Dataset& dataset, const std::string& kind, double sigma, const std::string& out,
                           const std::string& split = "test", uint64_t seed = 0);
void write_text_baseline(const data::Dataset& dataset, const std::string& kind, const std::string& out,
                         const std::string& split = "test", uint64_t seed = 0, const Evaluator* evaluator = nullptr);

// A Markdown table row per result: Table 1's columns (FID, Diversity, R-Precision top-3, MM-Dist,
// MModality, IV) or Table 4's (R-Precision top-1/2/3, MM-Dist).
std::string motion_table(const std::vector<std::pair<std::string, nlohmann::json>>& rows);
std::string text_table(const std::vector<std::pair<std::string, nlohmann::json>>& rows);

}  // namespace hoi::eval
