#include "hoi/eval/evaluator.h"

#include <torch/nn/functional/activation.h>
#include <torch/nn/functional/normalization.h>
#include <torch/nn/utils/rnn.h>
#include <torch/torch.h>

#include <cctype>
#include <filesystem>
#include <numeric>
#include <set>

#include "hoi/core/error.h"
#include "hoi/core/files.h"
#include "hoi/core/parallel.h"
#include "hoi/data/hoi_sequence.h"
#include "hoi/io/module_tensors.h"
#include "hoi/io/safetensors.h"

namespace hoi::eval {

namespace fs = std::filesystem;
namespace F = torch::nn::functional;
namespace rnn = torch::nn::utils::rnn;
constexpr int64_t kFrameDim = data::layout::kFrameDim;
constexpr const char* kFormat = "hoigpt-evaluator-1";
// Sequences shorter than this are padded with their last frame: two stride-2 convolutions need
// four frames to leave one movement code.
constexpr int64_t kMinFrames = 4;
// Internal batch of embed_texts / embed_motions: large enough to amortise the GRU's per-step
// overhead, small enough that a batch of 196-frame sequences stays a few MB.
constexpr size_t kEmbedBatch = 128;

// ---- captions -------------------------------------------------------------------------------

std::vector<std::string> caption_words(const std::string& caption) {
  std::vector<std::string> out;
  std::string word;
  auto is_word = [](unsigned char c) { return std::isalnum(c) != 0; };
  auto flush = [&] {
    if (!word.empty()) out.push_back(word);
    word.clear();
  };
  for (size_t i = 0; i < caption.size(); ++i) {
    const auto c = static_cast<unsigned char>(caption[i]);
    if (is_word(c) || c >= 0x80) {  // bytes of UTF-8 letters stay inside the word
      word += static_cast<char>(std::tolower(c));
    } else if (c == '\'' && !word.empty() && i + 1 < caption.size() &&
               is_word(static_cast<unsigned char>(caption[i + 1]))) {
      word += '\'';  // "object's", "don't": an inner apostrophe
    } else {
      flush();
      if (!std::isspace(c)) out.emplace_back(1, static_cast<char>(c));
    }
  }
  flush();
  return out;
}

Vocabulary::Vocabulary(std::vector<std::string> words) : words_(std::move(words)) {
  check(words_.size() >= 2 && words_[0] == "<pad>" && words_[1] == "<unk>",
        "evaluator vocabulary: must start with <pad>, <unk>");
  for (size_t i = 0; i < words_.size(); ++i) {
    check(index_.emplace(words_[i], static_cast<int64_t>(i)).second,
          "evaluator vocabulary: word '" + words_[i] + "' appears twice");
  }
}

Vocabulary Vocabulary::from_captions(const std::vector<std::string>& captions) {
  std::set<std::string> seen;
  for (const auto& c : captions)
    for (auto& w : caption_words(c)) seen.insert(w);
  seen.erase("<pad>");
  seen.erase("<unk>");
  std::vector<std::string> words{"<pad>", "<unk>"};
  words.insert(words.end(), seen.begin(), seen.end());
  return Vocabulary(std::move(words));
}

int64_t Vocabulary::id(const std::string& word) const {
  auto it = index_.find(word);
  return it == index_.end() ? kUnk : it->second;
}

std::vector<int64_t> Vocabulary::encode(const std::string& caption) const {
  auto words = caption_words(caption);
  check(!words.empty(), "evaluator: caption '" + caption + "' has no words; give a non-empty caption");
  std::vector<int64_t> ids;
  ids.reserve(words.size());
  for (const auto& w : words) ids.push_back(id(w));
  return ids;
}

// ---- config ---------------------------------------------------------------------------------

nlohmann::json to_json(const EvaluatorConfig& c) {
  return {{"vocab", c.vocab},
          {"word_dim", c.word_dim},
          {"text_hidden", c.text_hidden},
          {"motion_channels", c.motion_channels},
          {"motion_hidden", c.motion_hidden},
          {"embed_dim", c.embed_dim},
          {"dropout", c.dropout}};
}

EvaluatorConfig evaluator_config_from_json(const nlohmann::json& j, const std::string& source) {
  check(j.is_object(), source + ": the evaluator model config must be a JSON object");
  EvaluatorConfig c;
  auto positive = [&](const std::string& key, auto& field) {
    const auto& v = j.at(key);
    check(v.is_number_integer() && v.get<int64_t>() > 0, source + ": '" + key + "' must be a positive integer");
    field = v.get<std::decay_t<decltype(field)>>();
  };
  for (auto it = j.begin(); it != j.end(); ++it) {
    const auto& k = it.key();
    if (k == "vocab")
      positive(k, c.vocab);
    else if (k == "word_dim")
      positive(k, c.word_dim);
    else if (k == "text_hidden")
      positive(k, c.text_hidden);
    else if (k == "motion_channels")
      positive(k, c.motion_channels);
    else if (k == "motion_hidden")
      positive(k, c.motion_hidden);
    else if (k == "embed_dim")
      positive(k, c.embed_dim);
    else if (k == "dropout") {
      check(it->is_number() && it->get<double>() >= 0 && it->get<double>() < 1,
            source + ": 'dropout' must be in [0, 1)");
      c.dropout = it->get<double>();
    } else {
      throw Error(source + ": unknown evaluator model key '" + k +
                  "' (known: vocab, word_dim, text_hidden, motion_channels, motion_hidden, embed_dim, dropout)");
    }
  }
  check(c.vocab >= 2, source + ": 'vocab' must count at least <pad> and <unk>");
  return c;
}

// ---- networks -------------------------------------------------------------------------------

namespace {
// [2, B, H] final states of a bidirectional GRU (original batch order) -> [B, 2H].
torch::Tensor both_directions(const torch::Tensor& h) { return torch::cat({h[0], h[1]}, 1); }
torch::Tensor unit(const torch::Tensor& x) { return F::normalize(x, F::NormalizeFuncOptions().p(2).dim(1).eps(1e-8)); }
}  // namespace

TextEncoderImpl::TextEncoderImpl(const EvaluatorConfig& c) {
  words =
      register_module("words", torch::nn::Embedding(torch::nn::EmbeddingOptions(c.vocab, c.word_dim).padding_idx(0)));
  drop = register_module("drop", torch::nn::Dropout(c.dropout));
  gru = register_module(
      "gru", torch::nn::GRU(torch::nn::GRUOptions(c.word_dim, c.text_hidden).batch_first(true).bidirectional(true)));
  out = register_module("out", torch::nn::Linear(2 * c.text_hidden, c.embed_dim));
}

torch::Tensor TextEncoderImpl::forward(const torch::Tensor& ids, const torch::Tensor& lengths) {
  auto e = drop(words(ids));  // [B, L, word_dim]
  auto packed = rnn::pack_padded_sequence(e, lengths, /*batch_first=*/true, /*enforce_sorted=*/false);
  auto h = std::get<1>(gru->forward_with_packed_input(packed));  // [2, B, H]
  return unit(out(both_directions(h)));                          // [B, D]
}

MotionEncoderImpl::MotionEncoderImpl(const EvaluatorConfig& c) {
  conv1 = register_module(
      "conv1", torch::nn::Conv1d(torch::nn::Conv1dOptions(kFrameDim, c.motion_channels, 4).stride(2).padding(1)));
  conv2 = register_module(
      "conv2",
      torch::nn::Conv1d(torch::nn::Conv1dOptions(c.motion_channels, c.motion_channels, 4).stride(2).padding(1)));
  drop = register_module("drop", torch::nn::Dropout(c.dropout));
  gru = register_module(
      "gru",
      torch::nn::GRU(torch::nn::GRUOptions(c.motion_channels, c.motion_hidden).batch_first(true).bidirectional(true)));
  out = register_module("out", torch::nn::Linear(2 * c.motion_hidden, c.embed_dim));
}

torch::Tensor MotionEncoderImpl::forward(const torch::Tensor& x, const torch::Tensor& lengths) {
  auto act = [](const torch::Tensor& t) { return F::leaky_relu(t, F::LeakyReLUFuncOptions().negative_slope(0.2)); };
  // kernel 4, stride 2, padding 1: T -> floor(T / 2) outputs, the last one reading one pad frame.
  const auto len1 = torch::div(lengths, 2, "floor"), len2 = torch::div(len1, 2, "floor");
  auto h = act(conv1(x.transpose(1, 2)));                                               // [B, C, T/2]
  auto keep = torch::arange(h.size(2), torch::kLong).unsqueeze(0) < len1.unsqueeze(1);  // [B, T/2]
  h = h * keep.unsqueeze(1).to(h.scalar_type());
  h = drop(act(conv2(h))).transpose(1, 2);  // [B, T/4, C]
  auto packed = rnn::pack_padded_sequence(h, len2, /*batch_first=*/true, /*enforce_sorted=*/false);
  auto s = std::get<1>(gru->forward_with_packed_input(packed));  // [2, B, H]
  return unit(out(both_directions(s)));                          // [B, D]
}

EvaluatorNetImpl::EvaluatorNetImpl(const EvaluatorConfig& c) {
  text = register_module("text", TextEncoder(c));
  motion = register_module("motion", MotionEncoder(c));
  motion_mean = register_buffer("motion_mean", torch::zeros({kFrameDim}));
  motion_std = register_buffer("motion_std", torch::ones({kFrameDim}));
}

TextBatch make_text_batch(const Vocabulary& vocab, const std::vector<std::string>& captions) {
  std::vector<std::vector<int64_t>> ids;
  int64_t longest = 0;
  for (const auto& c : captions) {
    ids.push_back(vocab.encode(c));
    longest = std::max<int64_t>(longest, static_cast<int64_t>(ids.back().size()));
  }
  TextBatch b;
  b.ids = torch::zeros({static_cast<int64_t>(ids.size()), longest}, torch::kLong);
  b.lengths = torch::empty({static_cast<int64_t>(ids.size())}, torch::kLong);
  auto a = b.ids.accessor<int64_t, 2>();
  for (size_t i = 0; i < ids.size(); ++i) {
    for (size_t k = 0; k < ids[i].size(); ++k) a[static_cast<int64_t>(i)][static_cast<int64_t>(k)] = ids[i][k];
    b.lengths[static_cast<int64_t>(i)] = static_cast<int64_t>(ids[i].size());
  }
  return b;
}

void check_motion(const torch::Tensor& f, size_t index) {
  const std::string what = "evaluator: motion " + std::to_string(index);
  check(f.defined() && f.dim() == 2, what + " must be a [T, 208] tensor of HOI frames");
  check(f.size(1) == kFrameDim,
        what + " has " + std::to_string(f.size(1)) +
            " values per frame, expected 208 ([left hand 99 | right hand 99 | object 10], docs/formats.md)");
  check(f.size(0) >= 1, what + " has no frames");
  check(torch::isfinite(f).all().item<bool>(), what + " holds NaN or Inf values");
}

MotionBatch make_motion_batch(const EvaluatorNet& net, const std::vector<torch::Tensor>& frames) {
  check(!frames.empty(), "evaluator: no motions to embed");
  int64_t longest = kMinFrames;
  for (size_t i = 0; i < frames.size(); ++i) {
    check_motion(frames[i], i);
    longest = std::max(longest, frames[i].size(0));
  }
  MotionBatch b;
  const auto n = static_cast<int64_t>(frames.size());
  b.x = torch::zeros({n, longest, kFrameDim});
  b.lengths = torch::empty({n}, torch::kLong);
  const auto mean = net->motion_mean.detach().cpu(), std = net->motion_std.detach().cpu();
  for (int64_t i = 0; i < n; ++i) {
    auto f = frames[static_cast<size_t>(i)].detach().to(torch::kCPU, torch::kFloat32);
    if (f.size(0) < kMinFrames)
      f = torch::cat({f, f.narrow(0, f.size(0) - 1, 1).expand({kMinFrames - f.size(0), kFrameDim})}, 0);
    b.x[i].narrow(0, 0, f.size(0)).copy_((f - mean) / std);
    b.lengths[i] = f.size(0);
  }
  return b;
}

// ---- Evaluator ------------------------------------------------------------------------------

Evaluator::Evaluator(EvaluatorConfig config, Vocabulary vocab, EvaluatorNet net)
    : config_(config), vocab_(std::move(vocab)), net_(std::move(net)) {
  check(vocab_.size() == config_.vocab, "evaluator: the vocabulary holds " + std::to_string(vocab_.size()) +
                                            " words but the config says " + std::to_string(config_.vocab));
  net_->eval();
}

std::map<std::string, torch::Tensor> net_tensors(const EvaluatorNet& net) { return io::module_tensors(*net); }

void load_net_tensors(EvaluatorNet& net, const std::map<std::string, torch::Tensor>& tensors,
                      const std::string& source) {
  io::load_module_tensors(*net, tensors, source, "written by another model size? retrain or use its config.json");
  check((net->motion_std > 0).all().item<bool>(), source + ": 'motion_std' must be positive");
}

Vocabulary vocabulary_from_metadata(const std::map<std::string, std::string>& metadata, const std::string& source) {
  auto it = metadata.find("vocab");
  check(it != metadata.end(), source + ": metadata 'vocab' (the caption vocabulary) is missing; retrain the evaluator");
  auto j = nlohmann::json::parse(it->second, nullptr, false);
  check(!j.is_discarded() && j.is_array(), source + ": metadata 'vocab' must be a JSON list of words");
  std::vector<std::string> words;
  for (const auto& w : j) {
    check(w.is_string(), source + ": metadata 'vocab' must hold only strings");
    words.push_back(w.get<std::string>());
  }
  try {
    return Vocabulary(std::move(words));
  } catch (const Error& e) {
    throw Error(source + ": metadata 'vocab': " + e.what());
  }
}

EvaluatorConfig load_evaluator_config(const std::string& dir) {
  const auto cfg_path = (fs::path(dir) / "config.json").string();
  const auto model_path = (fs::path(dir) / "model.safetensors").string();
  check(fs::is_directory(dir),
        "evaluator: '" + dir + "' is not a model folder (train one with `hoigpt eval train-evaluator`)");
  check(fs::exists(cfg_path) && fs::exists(model_path),
        "evaluator: '" + dir + "' needs config.json and model.safetensors");
  nlohmann::json j;
  try {
    j = nlohmann::json::parse(hoi::read_file(cfg_path));
  } catch (const nlohmann::json::exception& e) {
    throw Error(cfg_path + ": not valid JSON (" + e.what() + ")");
  }
  check(j.is_object() && j.contains("format") && j["format"].is_string() && j["format"] == kFormat,
        cfg_path + ": not an evaluator config (want \"format\": \"" + kFormat + "\")");
  check(j.contains("model"), cfg_path + ": key 'model' is missing");
  for (auto it = j.begin(); it != j.end(); ++it)
    check(it.key() == "format" || it.key() == "model" || it.key() == "train",
          cfg_path + ": unknown key '" + it.key() + "' (known: format, model, train)");
  return evaluator_config_from_json(j["model"], cfg_path);
}

Evaluator Evaluator::load(const std::string& dir) {
  const auto model_path = (fs::path(dir) / "model.safetensors").string();
  auto cfg = load_evaluator_config(dir);
  auto file = io::load_safetensors(model_path);
  auto vocab = vocabulary_from_metadata(file.metadata, model_path);
  check(vocab.size() == cfg.vocab, model_path + ": the vocabulary holds " + std::to_string(vocab.size()) +
                                       " words, config.json says " + std::to_string(cfg.vocab));
  EvaluatorNet net(cfg);
  load_net_tensors(net, file.tensors, model_path);
  return Evaluator(cfg, std::move(vocab), std::move(net));
}

void Evaluator::save(const std::string& dir, const std::map<std::string, std::string>& metadata,
                     const nlohmann::json& train) const {
  fs::create_directories(dir);
  auto meta = metadata;
  meta["format"] = kFormat;
  meta["vocab"] = nlohmann::json(vocab_.words()).dump();
  io::save_safetensors((fs::path(dir) / "model.safetensors").string(), net_tensors(net_), meta);
  nlohmann::json j{{"format", kFormat}, {"model", to_json(config_)}};
  if (!train.is_null()) j["train"] = train;
  hoi::write_file_atomic((fs::path(dir) / "config.json").string(), j.dump(2) + "\n");
}

torch::Tensor Evaluator::embed_texts(const std::vector<std::string>& captions) const {
  torch::NoGradGuard ng;
  if (captions.empty()) return torch::zeros({0, config_.embed_dim});
  std::vector<torch::Tensor> parts;
  for (size_t i = 0; i < captions.size(); i += kEmbedBatch) {
    std::vector<std::string> chunk(
        captions.begin() + static_cast<std::ptrdiff_t>(i),
        captions.begin() + static_cast<std::ptrdiff_t>(std::min(captions.size(), i + kEmbedBatch)));
    auto b = make_text_batch(vocab_, chunk);
    parts.push_back(EvaluatorNet(net_)->text->forward(b.ids, b.lengths));  // a holder copy: forward is non-const
  }
  return torch::cat(parts, 0);
}

torch::Tensor Evaluator::embed_motions(const std::vector<torch::Tensor>& frames) const {
  torch::NoGradGuard ng;
  if (frames.empty()) return torch::zeros({0, config_.embed_dim});
  // Sorted by length so a batch carries little padding; rows go back to the caller's order.
  std::vector<size_t> order(frames.size());
  std::iota(order.begin(), order.end(), size_t{0});
  auto len = [&](size_t i) { return frames[i].defined() && frames[i].dim() >= 1 ? frames[i].size(0) : 0; };
  for (size_t i = 0; i < frames.size(); ++i) check_motion(frames[i], i);  // errors name the caller's index
  std::stable_sort(order.begin(), order.end(), [&](size_t a, size_t b) { return len(a) < len(b); });
  auto out = torch::empty({static_cast<int64_t>(frames.size()), config_.embed_dim});
  for (size_t i = 0; i < order.size(); i += kEmbedBatch) {
    std::vector<torch::Tensor> chunk;
    std::vector<int64_t> rows;
    for (size_t k = i; k < std::min(order.size(), i + kEmbedBatch); ++k) {
      chunk.push_back(frames[order[k]]);
      rows.push_back(static_cast<int64_t>(order[k]));
    }
    auto b = make_motion_batch(net_, chunk);
    out.index_copy_(0, torch::tensor(rows, torch::kLong), EvaluatorNet(net_)->motion->forward(b.x, b.lengths));
  }
  return out;
}

// ---- split embeddings -----------------------------------------------------------------------

SplitEmbeddings embed_split(const Evaluator& ev, const data::Dataset& dataset, const std::string& split, int workers) {
  auto infos = dataset.split(split);
  check(!infos.empty(),
        "eval embed: dataset '" + dataset.dir() + "' has no '" + split + "' sequences (choose --split)");
  std::vector<torch::Tensor> frames(infos.size());
  parallel_for_each(infos.size(), default_workers(workers),
                    [&](size_t i) { frames[i] = dataset.load(infos[i].id).frames; });
  SplitEmbeddings e;
  std::vector<std::string> captions;
  std::vector<int64_t> offsets{0};
  for (const auto& info : infos) {
    check(!info.captions.empty(), "eval embed: sequence '" + info.id + "' has no captions");
    e.ids.push_back(info.id);
    captions.insert(captions.end(), info.captions.begin(), info.captions.end());
    offsets.push_back(static_cast<int64_t>(captions.size()));
  }
  e.motion = ev.embed_motions(frames);
  e.text = ev.embed_texts(captions);
  e.text_offsets = torch::tensor(offsets, torch::kLong);
  return e;
}

void save_split_embeddings(const std::string& path, const SplitEmbeddings& e,
                           const std::map<std::string, std::string>& metadata) {
  auto meta = metadata;
  meta["format"] = "hoigpt-embeddings-1";
  meta["ids"] = nlohmann::json(e.ids).dump();
  io::save_safetensors(path, {{"motion", e.motion}, {"text", e.text}, {"text_offsets", e.text_offsets}}, meta);
}

}  // namespace hoi::eval
