// A trained tokenizer as users hold it: the VQ-VAE, its config, and the canonical object points
// it conditions on; sequences in, token ids out, and back. Model folders (DIR/config.json +
// DIR/model.safetensors, written atomically) are saved and loaded here.
#pragma once
#include <torch/types.h>

#include <map>
#include <memory>
#include <mutex>
#include <string>

#include "hoi/data/hoi_sequence.h"
#include "hoi/tokenizer/config.h"
#include "hoi/tokenizer/model.h"
#include "hoi/tokenizer/refine.h"
#include "hoi/tokenizer/search.h"

namespace hoi::objects {
class ObjectLibrary;
}

namespace hoi::tokenizer {

// DIR/config.json of a model folder; errors name the folder and what is wrong or missing.
TokenizerConfig load_config(const std::string& dir);

// Writes DIR/model.safetensors and DIR/config.json (each atomically; creates DIR).
void save_model_folder(const std::string& dir, const TokenizerConfig& config, const HoiVqVae& model,
                       const std::map<std::string, std::string>& metadata = {});

class Tokenizer {
 public:
  Tokenizer(TokenizerConfig config, HoiVqVae model);
  // Loads a model folder; errors name the folder and what is wrong or missing.
  static Tokenizer load(const std::string& dir);

  const TokenizerConfig& config() const { return config_; }
  HoiVqVae& model() { return model_; }
  int frames_per_code() const { return config_.model.frames_per_code(); }
  int num_streams() const { return model_->num_streams(); }

  // Also knows the objects imported into a dataset (DATASET/objects/), for encoding and decoding
  // its sequences; call before encoding a dataset that has them.
  void use_objects_of(const std::string& dataset_dir);

  // The PointNet input for an object of the library: [P, 3] canonical points (cached).
  torch::Tensor object_points(const std::string& object) const;

  // Token ids [ceil(T / 4), S] of a sequence (the last frame repeated up to a multiple of 4).
  // With the code search on, `report` (when given) receives its search_codes report.
  torch::Tensor encode(const data::HoiSequence& seq, SearchReport* report = nullptr) const;
  // The sequence decoded from ids [T', S], cut to n_frames (<= T' * 4; 0 = all), for `object`.
  data::HoiSequence decode(const torch::Tensor& codes, const std::string& object, int64_t n_frames = 0,
                           const torch::Tensor& origin = {}, double fps = 20.0) const;
  // encode then decode.
  data::HoiSequence reconstruct(const data::HoiSequence& seq) const;

  // Decode-time penetration refinement (refine.h) applied by every later decode; steps 0 = off.
  // A model folder's config sets its default (decode.refine_steps).
  void set_refinement(const RefineOptions& options);
  int refine_steps() const { return refine_.steps; }
  // Analysis-by-synthesis code search (search.h) run by every later encode; sweeps 0 = nearest
  // codes. A model folder's config sets its default (encode.search_sweeps).
  void set_search(const SearchOptions& options);
  // Hand vertices the search poses for its penetration term (of the WebXR hand's 1360).
  static constexpr int kSearchVertices = 128;
  const SearchOptions& search() const { return search_; }

 private:
  TokenizerConfig config_;
  mutable HoiVqVae model_;
  std::shared_ptr<objects::ObjectLibrary> library_;
  std::shared_ptr<std::mutex> mu_ = std::make_shared<std::mutex>();
  mutable std::map<std::string, torch::Tensor> points_;
  RefineOptions refine_;
  hand::HandSubset refine_hands_[2];
  SearchOptions search_;
  hand::HandSubset search_hands_[2];
};

// Frames [T, 208] padded with copies of the last frame to a multiple of `multiple`.
torch::Tensor pad_frames(const torch::Tensor& frames, int multiple);

}  // namespace hoi::tokenizer
