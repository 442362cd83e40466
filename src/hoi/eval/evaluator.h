// The text–HOI evaluator (paper §4.3, after Guo et al. 2022): a caption encoder and an HOI motion
// encoder that map into one 512-d space, in which matched pairs are close in Euclidean distance.
// Every later metric (FID, R-Precision, MM-Dist, Diversity) is read through these embeddings.
#pragma once
#include <torch/nn/module.h>
#include <torch/nn/modules/conv.h>
#include <torch/nn/modules/dropout.h>
#include <torch/nn/modules/embedding.h>
#include <torch/nn/modules/linear.h>
#include <torch/nn/modules/rnn.h>
#include <torch/types.h>

#include <nlohmann/json.hpp>

#include <map>
#include <string>
#include <vector>

#include "hoi/data/dataset.h"

namespace hoi::eval {

// ---- captions -------------------------------------------------------------------------------

// Lower-cased words of a caption with punctuation split off: runs of letters, digits and inner
// apostrophes are words, every other non-space character is a token of its own.
// "The hand, then it." -> {"the", "hand", ",", "then", "it", "."}.
std::vector<std::string> caption_words(const std::string& caption);

// Word ids: 0 = <pad>, 1 = <unk>, then the training captions' words (sorted, so a vocabulary
// built twice from the same captions is the same).
class Vocabulary {
 public:
  static constexpr int64_t kPad = 0, kUnk = 1;
  Vocabulary() = default;
  explicit Vocabulary(std::vector<std::string> words);  // words[0..1] must be <pad>, <unk>
  static Vocabulary from_captions(const std::vector<std::string>& captions);

  int64_t size() const { return static_cast<int64_t>(words_.size()); }
  const std::vector<std::string>& words() const { return words_; }
  int64_t id(const std::string& word) const;  // kUnk for a word not in the vocabulary
  // Ids of caption_words(caption); throws hoi::Error when the caption has no word.
  std::vector<int64_t> encode(const std::string& caption) const;

 private:
  std::vector<std::string> words_;
  std::map<std::string, int64_t> index_;
};

// ---- the networks ---------------------------------------------------------------------------

struct EvaluatorConfig {
  int64_t vocab = 2;          // words incl. <pad>, <unk> (set from the vocabulary)
  int word_dim = 128;         // learned word embeddings (Guo et al.: GloVe 300 + POS one-hot)
  int text_hidden = 192;      // bidirectional GRU state per direction over words
  int motion_channels = 256;  // 1D convolutional movement encoder width
  int motion_hidden = 256;    // bidirectional GRU state per direction over the T/4 movement codes
  int embed_dim = 512;        // the shared embedding space
  double dropout = 0.1;       // on word embeddings and movement features, training only
};
nlohmann::json to_json(const EvaluatorConfig& c);
// Unknown keys and wrong types are errors naming `source` and the key.
EvaluatorConfig evaluator_config_from_json(const nlohmann::json& j, const std::string& source);
// The model settings of evaluator folder `dir` (config.json: format, model, train); throws hoi::Error naming the file
// when the folder lacks config.json or model.safetensors or the config is not an evaluator's.
EvaluatorConfig load_evaluator_config(const std::string& dir);

// Words -> bidirectional GRU -> both final states -> linear -> unit-length embedding.
struct TextEncoderImpl : torch::nn::Module {
  explicit TextEncoderImpl(const EvaluatorConfig& c);
  // ids [B, L] (0-padded), lengths [B] (>= 1, CPU int64) -> [B, embed_dim], unit length.
  torch::Tensor forward(const torch::Tensor& ids, const torch::Tensor& lengths);

  torch::nn::Embedding words{nullptr};
  torch::nn::Dropout drop{nullptr};
  torch::nn::GRU gru{nullptr};
  torch::nn::Linear out{nullptr};
};
TORCH_MODULE(TextEncoder);

// Normalised frames -> two stride-2 convolutions (4x down-sampling, LeakyReLU) -> bidirectional
// GRU over the T/4 codes -> both final states -> linear -> unit-length embedding.
struct MotionEncoderImpl : torch::nn::Module {
  explicit MotionEncoderImpl(const EvaluatorConfig& c);
  // x [B, T, 208] normalised and zero-padded after each sequence's end, lengths [B] (>= 4, CPU
  // int64) -> [B, embed_dim], unit length. A sequence's embedding does not depend on the others
  // in its batch: zero padding is what the convolution pads with anyway, and the first
  // convolution's output is zeroed past each sequence's end before the second reads it.
  torch::Tensor forward(const torch::Tensor& x, const torch::Tensor& lengths);

  torch::nn::Conv1d conv1{nullptr}, conv2{nullptr};
  torch::nn::Dropout drop{nullptr};
  torch::nn::GRU gru{nullptr};
  torch::nn::Linear out{nullptr};
};
TORCH_MODULE(MotionEncoder);

// Both encoders and the motion normalisation (buffers "motion_mean", "motion_std" [208]).
struct EvaluatorNetImpl : torch::nn::Module {
  explicit EvaluatorNetImpl(const EvaluatorConfig& c);
  TextEncoder text{nullptr};
  MotionEncoder motion{nullptr};
  torch::Tensor motion_mean, motion_std;
};
TORCH_MODULE(EvaluatorNet);

// Padded batches of what the encoders read.
struct TextBatch {
  torch::Tensor ids;      // [B, L] int64, 0-padded
  torch::Tensor lengths;  // [B] int64
};
TextBatch make_text_batch(const Vocabulary& vocab, const std::vector<std::string>& captions);
struct MotionBatch {
  torch::Tensor x;        // [B, T, 208] normalised, zero past each end
  torch::Tensor lengths;  // [B] int64 (sequences shorter than 4 frames are padded with their last frame to 4)
};
// Throws hoi::Error naming "motion <index>" unless `f` is a finite [T >= 1, 208] tensor.
void check_motion(const torch::Tensor& f, size_t index);
// Checks each [T, 208] tensor (check_motion), normalises with the net's statistics and pads.
MotionBatch make_motion_batch(const EvaluatorNet& net, const std::vector<torch::Tensor>& frames);

// ---- the evaluator a metric uses ------------------------------------------------------------

// A trained evaluator folder: config.json + model.safetensors (weights, normalisation, and the
// vocabulary as metadata "vocab", a JSON list). Inference only: no gradients, eval mode.
class Evaluator {
 public:
  Evaluator(EvaluatorConfig config, Vocabulary vocab, EvaluatorNet net);
  // Throws hoi::Error naming the file and the problem (missing, corrupt, wrong shapes, NaN).
  static Evaluator load(const std::string& dir);
  // Writes config.json and model.safetensors atomically; `metadata` goes into the safetensors,
  // `train` (the training settings, if any) into config.json.
  void save(const std::string& dir, const std::map<std::string, std::string>& metadata = {},
            const nlohmann::json& train = nullptr) const;

  // [N, embed_dim]; unknown words read as <unk>. Batched internally.
  torch::Tensor embed_texts(const std::vector<std::string>& captions) const;
  // frames[i] [T_i, 208] -> [N, embed_dim]. Batched internally (by length), deterministic.
  torch::Tensor embed_motions(const std::vector<torch::Tensor>& frames) const;

  const EvaluatorConfig& config() const { return config_; }
  const Vocabulary& vocab() const { return vocab_; }
  const EvaluatorNet& net() const { return net_; }
  int64_t dim() const { return config_.embed_dim; }

 private:
  EvaluatorConfig config_;
  Vocabulary vocab_;
  EvaluatorNet net_;
};

// The tensors of a model folder's model.safetensors, and loading them back with checks.
std::map<std::string, torch::Tensor> net_tensors(const EvaluatorNet& net);
void load_net_tensors(EvaluatorNet& net, const std::map<std::string, torch::Tensor>& tensors,
                      const std::string& source);
// The vocabulary stored in model.safetensors metadata "vocab".
Vocabulary vocabulary_from_metadata(const std::map<std::string, std::string>& metadata, const std::string& source);

// Text and motion embeddings of one split of a dataset (`hoigpt eval embed`).
struct SplitEmbeddings {
  std::vector<std::string> ids;  // sequence ids, manifest order
  torch::Tensor motion;          // [N, D]
  torch::Tensor text;            // [M, D], every caption of every sequence in order
  torch::Tensor text_offsets;    // [N + 1] int64: sequence i's captions are rows offsets[i]..offsets[i+1]
};
SplitEmbeddings embed_split(const Evaluator& evaluator, const data::Dataset& dataset, const std::string& split,
                            int workers = 0);
// tensors "motion", "text", "text_offsets"; metadata format "hoigpt-embeddings-1", split, ids (JSON list), …
void save_split_embeddings(const std::string& path, const SplitEmbeddings& e,
                           const std::map<std::string, std::string>& metadata);

}  // namespace hoi::eval
