// Reconstruction quality of a tokenizer on a dataset split (`hoigpt tokenizer eval`): every
// sequence encoded and decoded, then compared with the ground truth through the hand model and
// the object's geometry.
#pragma once
#include <nlohmann/json.hpp>

#include <string>

#include "hoi/data/dataset.h"

namespace hoi::tokenizer {

class Tokenizer;

struct ReconEvalOptions {
  std::string split = "test";
  int max_sequences = 0;   // 0 = the whole split
  int iv_frames = 2000;    // hand-frames whose interpenetration volume is measured (both recon and truth);
                           // 300 left the ratio to chance (docs/benchmarks.md, "The volume ratio on
                           // 2000 hand-frames")
  float iv_pitch_m = 0.005f;
  int workers = 0;
};

// Returns {"split", "sequences", "frames", "seconds",
//   "hand_mpjpe_mm"            mean over frames, both hands, 21 keypoints (world frame)
//   "hand_mpjpe_root_relative_mm"  the same after moving each hand's wrist keypoint onto the truth's
//   "hand_translation_mm"      mean wrist-translation error
//   "object_translation_mm", "object_rotation_deg" (geodesic), "articulation_deg" (articulated objects)
//   "penetration_depth_mm": {"recon": {"mean","max"}, "truth": {...}}  deepest vertex per hand-frame
//   "interpenetration_cm3": {"frames", "recon", "truth", "ratio"}  mean over the same hand-frames
//   "contact_agreement"        share of hand-frames whose contact label matches the truth's
//   "codebooks": [{"name", "codes", "used", "usage", "perplexity"}]}
// `reconstructions`, when given, receives the decoded sequences in split order, so a later
// measure (the evaluator's FID) need not decode, and refine, them again.
nlohmann::json evaluate_reconstruction(const Tokenizer& tok, const data::Dataset& dataset,
                                       const ReconEvalOptions& options = {},
                                       std::vector<data::HoiSequence>* reconstructions = nullptr);

}  // namespace hoi::tokenizer
