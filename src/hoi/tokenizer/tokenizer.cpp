#include "hoi/tokenizer/tokenizer.h"

#include <torch/torch.h>

#include <filesystem>
#include <set>

#include "hoi/core/error.h"
#include "hoi/core/files.h"
#include "hoi/hand/hand_model.h"
#include "hoi/io/module_tensors.h"
#include "hoi/io/safetensors.h"
#include "hoi/objects/library.h"

namespace hoi::tokenizer {

namespace fs = std::filesystem;

void save_model_folder(const std::string& dir, const TokenizerConfig& config, const HoiVqVae& model,
                       const std::map<std::string, std::string>& metadata) {
  fs::create_directories(dir);
  auto meta = metadata;
  meta["format"] = "hoigpt-tokenizer-1";
  meta["variant"] = to_string(config.model.variant);
  io::save_safetensors((fs::path(dir) / "model.safetensors").string(), io::module_tensors(*model), meta);
  hoi::write_file_atomic((fs::path(dir) / "config.json").string(), to_json(config).dump(2) + "\n");
}

Tokenizer::Tokenizer(TokenizerConfig config, HoiVqVae model)
    : config_(std::move(config)), model_(std::move(model)), library_(std::make_shared<objects::ObjectLibrary>()) {
  model_->eval();
  if (config_.decode.refine_steps > 0) {
    RefineOptions o;
    o.steps = config_.decode.refine_steps;
    set_refinement(o);
  }
  SearchOptions so;
  so.sweeps = config_.encode.search_sweeps;
  so.candidates = config_.encode.search_candidates;
  so.penetration_weight = config_.encode.search_penetration;
  set_search(so);
}

TokenizerConfig load_config(const std::string& dir) {
  const auto cfg_path = (fs::path(dir) / "config.json").string();
  if (!fs::is_directory(dir))
    throw Error("tokenizer: '" + dir + "' is not a model folder (train one with `hoigpt tokenizer train`)");
  if (!fs::exists(cfg_path) || !fs::exists(fs::path(dir) / "model.safetensors"))
    throw Error("tokenizer: '" + dir + "' needs config.json and model.safetensors");
  nlohmann::json j;
  try {
    j = nlohmann::json::parse(hoi::read_file(cfg_path));
  } catch (const nlohmann::json::exception& e) {
    throw Error(cfg_path + ": not valid JSON (" + e.what() + ")");
  }
  return config_from_json(j, cfg_path);
}

void Tokenizer::use_objects_of(const std::string& dataset_dir) {
  library_ = std::make_shared<objects::ObjectLibrary>(objects::dataset_library_options(dataset_dir));
  std::lock_guard<std::mutex> lock(*mu_);
  points_.clear();
}

Tokenizer Tokenizer::load(const std::string& dir) {
  auto cfg = load_config(dir);
  const auto model_path = (fs::path(dir) / "model.safetensors").string();
  HoiVqVae model(cfg.model);
  auto file = io::load_safetensors(model_path);
  io::load_module_tensors(*model, file.tensors, model_path);
  return Tokenizer(std::move(cfg), std::move(model));
}

torch::Tensor Tokenizer::object_points(const std::string& object) const {
  std::lock_guard<std::mutex> lock(*mu_);
  auto it = points_.find(object);
  if (it != points_.end()) return it->second;
  auto obj = library_->get(object);  // throws, listing the names, for an unknown object
  auto p = subsample_points(obj->points(), config_.model.points);
  points_[object] = p;
  return p;
}

torch::Tensor pad_frames(const torch::Tensor& frames, int multiple) {
  const int64_t T = frames.size(0);
  const int64_t padded = (T + multiple - 1) / multiple * multiple;
  if (padded == T) return frames;
  return torch::cat({frames, frames.narrow(0, T - 1, 1).expand({padded - T, frames.size(1)})}, 0);
}

torch::Tensor Tokenizer::encode(const data::HoiSequence& seq, SearchReport* report) const {
  seq.validate("tokenizer encode: sequence");
  auto frames = pad_frames(seq.frames, frames_per_code());
  auto x = model_->normalize(frames).unsqueeze(0);
  auto points = object_points(seq.object).unsqueeze(0);
  if (search_.sweeps > 0)
    return search_codes(*model_, x, points, frames, *library_->get(seq.object), search_hands_, search_, report);
  return model_->encode(x, points).squeeze(0);
}

data::HoiSequence Tokenizer::decode(const torch::Tensor& codes, const std::string& object, int64_t n_frames,
                                    const torch::Tensor& origin, double fps) const {
  check(codes.dim() == 2 && codes.size(1) == num_streams() && codes.size(0) > 0,
        "tokenizer decode: expects token ids [windows, " + std::to_string(num_streams()) + "], got " +
            c10::str(codes.sizes()));
  const int64_t full = codes.size(0) * frames_per_code();
  check(n_frames >= 0 && n_frames <= full, "tokenizer decode: n_frames " + std::to_string(n_frames) +
                                               " is more than the " + std::to_string(full) + " frames the ids hold");
  auto x = model_->decode(codes.unsqueeze(0), object_points(object).unsqueeze(0)).squeeze(0);
  data::HoiSequence s;
  s.frames = model_->denormalize(x).narrow(0, 0, n_frames > 0 ? n_frames : full).contiguous();
  s.object = object;
  s.fps = fps;
  s.origin = origin.defined() ? origin.clone() : torch::zeros({3});
  if (refine_.steps > 0) s.frames = refine_penetration(s.frames, *library_->get(object), refine_hands_, refine_);
  return s;
}

void Tokenizer::set_refinement(const RefineOptions& options) {
  check(options.steps >= 0 && options.vertices > 0, "tokenizer: refinement steps must be >= 0 and vertices > 0 (got " +
                                                        std::to_string(options.steps) + ", " +
                                                        std::to_string(options.vertices) + ")");
  refine_ = options;
  if (options.steps > 0)
    for (int s = 0; s < 2; ++s)
      refine_hands_[s] =
          hand::make_hand_subset(*hand::load_chosen_hand(static_cast<hand::Side>(s)), options.vertices);
}

void Tokenizer::set_search(const SearchOptions& options) {
  check(options.sweeps >= 0 && options.candidates > 0 && options.penetration_weight >= 0,
        "tokenizer: code search sweeps and penetration weight must be >= 0 and candidates > 0 (got " +
            std::to_string(options.sweeps) + ", " + std::to_string(options.penetration_weight) + ", " +
            std::to_string(options.candidates) + ")");
  search_ = options;
  // The keypoints alone measure the error; the penetration term needs vertices too: kSearchVertices of the
  // WebXR hand's 1360, evenly strided (the refinement uses 778, but the search poses K decodes
  // of the whole sequence for every token it tries).
  const int64_t vertices = options.penetration_weight > 0 ? kSearchVertices : 16;
  if (options.sweeps > 0 &&
      (!search_hands_[0].rest_joints.defined() || search_hands_[0].rest_vertices.size(0) != vertices))
    for (int s = 0; s < 2; ++s)
      search_hands_[s] = hand::make_hand_subset(*hand::load_chosen_hand(static_cast<hand::Side>(s)),
                                                static_cast<int>(vertices));
}

data::HoiSequence Tokenizer::reconstruct(const data::HoiSequence& seq) const {
  return decode(encode(seq), seq.object, seq.n_frames(), seq.origin, seq.fps);
}

}  // namespace hoi::tokenizer
