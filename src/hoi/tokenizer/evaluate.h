// Reconstruction quality of a tokenizer on a dataset split (`hoigpt tokenizer eval`): every
// sequence encoded and decoded, then compared with the ground truth through the hand model and
// the object's geometry.
#pragma once
#include <nlohmann/json.hpp>

#include <cstdint>
#include <map>
#include <optional>
#include <string>
#include <vector>

#include "hoi/data/dataset.h"

namespace hoi::tokenizer {

class Tokenizer;

struct ReconEvalOptions {
  std::string split = "test";
  int max_sequences = 0;  // 0 = the whole split
  int iv_frames = 2000;   // hand-frames whose interpenetration volume is measured (both recon and truth);
                          // 300 left the ratio to chance (docs/benchmarks.md, "The volume ratio on
                          // 2000 hand-frames")
  float iv_pitch_m = 0.005f;
  int workers = 0;
};

// A part of a split (a hand state, an action): its share of the hand-frames and their mean wrist
// translation error (none when no hand-frame falls in it).
struct ErrorShare {
  double share = 0;
  std::optional<double> mm;
};

// Use of one codebook over the split's tokens.
struct CodebookUse {
  std::string name;  // "hand", "object" or "joint"
  int64_t codes = 0, used = 0;
  double usage = 0;       // used / codes
  double perplexity = 0;  // exp of the entropy of the code histogram
};

// What a tokenizer's reconstruction of a split measures (the tokenizer table of the docs).
struct ReconScores {
  std::string split;
  int64_t sequences = 0, frames = 0;
  double seconds = 0;                      // wall time of the evaluation
  double hand_mpjpe_mm = 0;                // mean over frames, both hands, 21 keypoints (world frame)
  double hand_mpjpe_root_relative_mm = 0;  // the same after moving each hand's wrist keypoint onto the truth's
  double hand_translation_mm = 0;          // mean wrist-translation error
  double object_translation_mm = 0;
  double object_rotation_deg = 0;          // geodesic
  std::optional<double> articulation_deg;  // articulated objects only
  double depth_mean_mm[2] = {0, 0};        // deepest vertex per hand-frame, mean: {recon, truth}
  double depth_max_mm[2] = {0, 0};         // and its maximum
  int64_t iv_frames = 0;                   // hand-frames whose interpenetration volume was measured
  double iv_cm3[2] = {0, 0};               // their mean volume: {recon, truth}
  std::optional<double> iv_ratio;          // recon / truth, when the truth's is above 0
  double contact_agreement = 0;            // share of hand-frames whose contact label matches the truth's
  std::map<std::string, ErrorShare> translation_by_state;   // held, free_still, free_moving
  std::map<std::string, ErrorShare> translation_by_action;  // manifest action under way, "none" between
  std::vector<CodebookUse> codebooks;
  // {"split", "sequences", "frames", "seconds", "hand_mpjpe_mm", "hand_mpjpe_root_relative_mm",
  // "hand_translation_mm", "object_translation_mm", "object_rotation_deg", "articulation_deg"
  // (null when absent), "penetration_depth_mm": {"recon": {"mean", "max"}, "truth": {…}},
  // "interpenetration_cm3": {"frames", "recon", "truth", "ratio"}, "contact_agreement",
  // "hand_translation_by_state" / "_by_action": {name: {"share", "mm"}}, "codebooks": [{"name",
  // "codes", "used", "usage", "perplexity"}]}.
  nlohmann::json to_json() const;
};

// Encodes and decodes the split's sequences (the folder's search and refinement) and measures the
// reconstructions. `reconstructions`, when given, receives the decoded sequences in split order, so
// a later measure (the evaluator's FID) need not decode, and refine, them again.
ReconScores evaluate_reconstruction(const Tokenizer& tok, const data::Dataset& dataset,
                                    const ReconEvalOptions& options = {},
                                    std::vector<data::HoiSequence>* reconstructions = nullptr);

}  // namespace hoi::tokenizer
