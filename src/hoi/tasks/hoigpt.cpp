#include "hoi/tasks/hoigpt.h"

#include <ATen/ATen.h>
#include <torch/utils.h>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <limits>
#include <optional>

#include "hoi/core/error.h"
#include "hoi/core/files.h"
#include "hoi/core/json_file.h"
#include "hoi/data/motion.h"
#include "hoi/lm/hf_checkpoint.h"
#include "hoi/objects/library.h"
#include "hoi/synth/trajectory.h"
#include "hoi/tokenizer/tokenizer.h"

namespace hoi::tasks {

namespace fs = std::filesystem;

namespace {

constexpr const char* kModelFormat = "hoigpt-model-1";
constexpr double kNegInf = -std::numeric_limits<double>::infinity();

// Captions are text: every HOI token is masked out.
class TextOnly : public lm::LogitsProcessor {
 public:
  explicit TextOnly(const HoiVocab& v) : v_(v) {}
  void apply(const std::vector<std::vector<int64_t>>&, torch::Tensor& scores) const override {
    for (int64_t id : {v_.open, v_.close, v_.mask}) scores.select(1, id).fill_(kNegInf);
    scores.narrow(1, v_.hand_first, v_.hand_count).fill_(kNegInf);
    scores.narrow(1, v_.object_first, v_.object_count).fill_(kNegInf);
  }

 private:
  HoiVocab v_;
};

// Forces each row's first tokens to a given prefix (row r belongs to input r / rows_per_input),
// and forbids eos right after it, so a caption that follows a given stream has a word.
class ForcedPrefix : public lm::LogitsProcessor {
 public:
  ForcedPrefix(std::vector<std::vector<int64_t>> prefixes, int64_t rows_per_input, int64_t eos)
      : prefixes_(std::move(prefixes)), per_(rows_per_input), eos_(eos) {}
  void apply(const std::vector<std::vector<int64_t>>& rows, torch::Tensor& scores) const override {
    for (size_t r = 0; r < rows.size(); ++r) {
      const auto& prefix = prefixes_.at(r / static_cast<size_t>(per_));
      const size_t q = rows[r].size();
      auto s = scores[static_cast<int64_t>(r)];
      if (q < prefix.size()) {
        s.fill_(kNegInf);
        s[prefix[q]] = 0.0;
      } else if (q == prefix.size()) {
        s[eos_] = kNegInf;
      }
    }
  }

 private:
  std::vector<std::vector<int64_t>> prefixes_;
  int64_t per_;
  int64_t eos_;
};

std::string resolve(const std::string& dir, const std::string& path) {
  return fs::path(path).is_absolute() ? path : (fs::path(dir) / path).string();
}

lm::GenerationOptions generation_options(const TaskOptions& o, int max_new_tokens) {
  check(o.samples >= 1, "samples must be at least 1, got " + std::to_string(o.samples));
  lm::GenerationOptions g;
  g.max_new_tokens = max_new_tokens;
  g.num_beams = o.num_beams;
  // Several samples of one prompt only differ when they are sampled.
  g.do_sample = o.do_sample || (o.samples > 1 && o.num_beams == 1);
  g.temperature = o.temperature;
  g.top_k = o.top_k;
  g.top_p = o.top_p;
  g.num_return_sequences = o.samples;
  g.seed = o.seed;
  g.validate();
  // Checked by lm::generate once the caller has set the unconditional prompt; the model's own
  // scale (a negative request) is generate_streams' to resolve.
  g.guidance = o.guidance < 0 ? 1.0 : o.guidance;
  return g;
}

// Guidance is text → HOI's: a request of another task may leave the scale to the model or turn
// it off, nothing else.
void check_unguided(const TaskOptions& o, const std::string& what) {
  check(o.guidance < 0 || o.guidance == 1.0, "--guidance applies to text -> HOI only; drop it for " + what);
}

// The options that draw `rerank` candidates per output (consecutive), checked.
TaskOptions candidate_draw(const TaskOptions& o, int rerank) {
  check(rerank >= 1 && rerank <= kMaxRerank, "--rerank must lie in [1, " + std::to_string(kMaxRerank) + "]");
  check(rerank == 1 || o.num_beams == 1, "--rerank draws sampled candidates; it cannot be combined with beams");
  TaskOptions drawn = o;
  drawn.samples = o.samples * rerank;
  if (rerank > 1) drawn.do_sample = true;
  return drawn;
}

// Of each run of `group` consecutive candidates, the one of highest score.
template <class T>
std::vector<T> best_of_each(const std::vector<T>& candidates, const std::vector<double>& score, int group) {
  std::vector<T> best;
  for (size_t k0 = 0; k0 < candidates.size(); k0 += static_cast<size_t>(group)) {
    const auto first = score.begin() + static_cast<std::ptrdiff_t>(k0);
    best.push_back(candidates[static_cast<size_t>(std::max_element(first, first + group) - score.begin())]);
  }
  return best;
}

// The constraint row of an output whose every window is generated except the codes >= 0 of
// `fixed` [W, 3], which it must carry: the stream of the fixed codes without <hoi> and </hoi>,
// its <hoi_mask> tokens free.
StreamConstraint::Row fixed_row(const torch::Tensor& fixed, const HoiVocab& v) {
  const auto ids = v.stream(fixed);
  StreamConstraint::Row row;
  row.windows = fixed.size(0);
  for (size_t i = 1; i + 1 < ids.size(); ++i) row.fixed.push_back(ids[i] == v.mask ? -1 : ids[i]);
  return row;
}

// The prompt template: the caller's, else the first seen one of `list`.
std::string template_of(const ExampleMaker& ex, const TaskOptions& o, const std::string& list) {
  if (!o.templ.empty()) return o.templ;
  auto seen = ex.templates_of(list);
  check(!seen.empty(), "the model's templates hold no seen template in list '" + list + "'");
  return seen.front();
}

}  // namespace

// ---- the constraint -------------------------------------------------------------------------

StreamConstraint::StreamConstraint(HoiVocab vocab, std::vector<Row> rows, int64_t rows_per_input)
    : v_(vocab), rows_(std::move(rows)), per_(rows_per_input) {
  check(per_ >= 1, "StreamConstraint: rows_per_input must be at least 1");
}

void StreamConstraint::apply(const std::vector<std::vector<int64_t>>& prefixes, torch::Tensor& scores) const {
  for (size_t r = 0; r < prefixes.size(); ++r) {
    const auto& row = rows_.at(r / static_cast<size_t>(per_));
    const auto& p = prefixes[r];
    if (p.empty() || p.front() != v_.open) continue;                       // <hoi> comes first (the grammar's job)
    if (std::find(p.begin() + 1, p.end(), v_.close) != p.end()) continue;  // stream closed: eos next
    const int64_t q = static_cast<int64_t>(p.size()) - 1;                  // stream position of the next token
    auto s = scores[static_cast<int64_t>(r)];
    auto force = [&](int64_t id) {
      s.fill_(kNegInf);
      s[id] = 0.0;
    };
    if (row.windows > 0 && q == 3 * row.windows) {
      force(v_.close);
    } else if (q < static_cast<int64_t>(row.fixed.size()) && row.fixed[q] >= 0) {
      force(row.fixed[q]);
    } else if (row.windows > 0) {
      s[v_.close] = kNegInf;
    }
  }
}

// ---- joins and export ----------------------------------------------------------------------

torch::Tensor cross_fade(const torch::Tensor& existing, const torch::Tensor& fresh) {
  check(existing.dim() == 2 && existing.sizes() == fresh.sizes() && existing.size(0) >= 2,
        "cross_fade: expected two [n >= 2, D] frame blocks of one shape");
  const int64_t n = existing.size(0);
  auto w = torch::empty({n, 1}, torch::kFloat64);
  for (int64_t i = 0; i < n; ++i)
    w.data_ptr<double>()[i] = synth::min_jerk(static_cast<double>(i) / static_cast<double>(n - 1));
  w = w.to(existing.options());
  return existing * (1 - w) + fresh * w;
}

JoinReport measure_joins(const data::HoiSequence& seq, const std::vector<int64_t>& joins, int64_t overlap) {
  JoinReport r;
  r.joins = static_cast<int64_t>(joins.size());
  const int64_t T = seq.n_frames();
  if (T < 4) return r;
  // Points: both wrists and the object, [T, 3, 3]; acc[t] is centred on frame t + 1.
  auto p = torch::stack({seq.hand_translation(data::Side::kLeft), seq.hand_translation(data::Side::kRight),
                         seq.object_translation()},
                        1)
               .to(torch::kDouble);
  auto acc = (p.narrow(0, 2, T - 2) - 2 * p.narrow(0, 1, T - 2) + p.narrow(0, 0, T - 2)).norm(2, -1).amax(-1) * seq.fps;
  auto a = acc.contiguous();
  const double* d = a.data_ptr<double>();
  enum Kind : char { kInside, kFade, kSeam };
  std::vector<char> kind(static_cast<size_t>(T - 2), kInside);
  auto mark = [&](int64_t centre, Kind k) {
    const int64_t t = centre - 1;
    if (t >= 0 && t < T - 2 && kind[static_cast<size_t>(t)] != kSeam) kind[static_cast<size_t>(t)] = k;
  };
  for (int64_t j : joins)
    for (int64_t f = j + 2; f <= j + overlap - 2; ++f) mark(f, kFade);
  for (int64_t j : joins)
    for (int64_t seam : {j, j + overlap})
      for (int64_t f = seam - 1; f <= seam + 1; ++f) mark(f, kSeam);
  std::vector<double> inside, fade;
  for (int64_t t = 0; t < T - 2; ++t) {
    const auto k = kind[static_cast<size_t>(t)];
    if (k == kSeam)
      r.max_jump = std::max(r.max_jump, d[t]);
    else
      (k == kFade ? fade : inside).push_back(d[t]);
  }
  // numpy's default percentile, as the data statistics use
  r.p99_inside = data::quantile(std::move(inside), 0.99);
  r.p99_fade = data::quantile(std::move(fade), 0.99);
  return r;
}

void export_model(const std::string& src, const std::string& dst, torch::ScalarType dtype, double guidance,
                  int rerank) {
  check(!std::isnan(guidance) && guidance <= 100, "export: --guidance must lie in [0, 100]");
  check(rerank <= kMaxRerank, "export: --rerank must lie in [1, " + std::to_string(kMaxRerank) + "]");
  check(!dst.empty(), "export: give the folder to write (--out DIR)");
  auto m = HoiGpt::load(src);  // validates the folder
  check(!fs::exists(dst), dst + " already exists; give a new folder to export to");
  write_folder_atomic(dst, [&](const std::string& tmp) {
    fs::create_directories(fs::path(tmp) / "tokenizer");
    for (const char* f : {"config.json", "model.safetensors"})
      fs::copy_file(fs::path(m.tokenizer_dir()) / f, fs::path(tmp) / "tokenizer" / f);
    const auto lm_dir = (fs::path(tmp) / "lm").string();
    m.lm().to(dtype);
    lm::save_t5(m.lm(), lm_dir);
    m.text().save(lm_dir);
    auto config = read_json_file((fs::path(src) / "config.json").string());
    config["tokenizer"] = "tokenizer";
    config["lm"] = "lm";
    config["templates"] = "templates.json";
    // An exported folder names its start by folder name, never by a path of the training machine.
    if (auto start = config.find("lm_start"); start != config.end() && start->is_string()) {
      const fs::path p = start->get<std::string>();
      if (p.is_absolute()) *start = p.filename().string();
    }
    if (guidance >= 0) config["guidance"] = guidance;
    if (rerank >= 1) config["rerank"] = rerank;
    HoiGpt::write_config(tmp, m.examples().templates(), config);
    for (const char* f : {"log.jsonl", "loss.png"})
      if (fs::exists(fs::path(src) / f)) fs::copy_file(fs::path(src) / f, fs::path(tmp) / f);
    if (fs::is_directory(fs::path(src) / "objects"))  // the imported objects of its training data
      fs::copy(fs::path(src) / "objects", fs::path(tmp) / "objects", fs::copy_options::recursive);
  });
}

// ---- the model folder -----------------------------------------------------------------------

void HoiGpt::write_config(const std::string& dir, const PromptTemplates& templates, const nlohmann::json& extra) {
  nlohmann::json j = {{"format", kModelFormat},
                      {"tokenizer", "tokenizer"},
                      {"lm", "lm"},
                      {"templates", "templates.json"},
                      {"corpus_search_sweeps", 0}};
  for (const auto& [k, v] : extra.items()) j[k] = v;
  fs::create_directories(dir);
  hoi::write_file_atomic((fs::path(dir) / "templates.json").string(), templates.to_json());
  hoi::write_file_atomic((fs::path(dir) / "config.json").string(), j.dump(2) + "\n");
}

HoiGpt HoiGpt::from_parts(std::string dir, std::shared_ptr<tokenizer::Tokenizer> tokenizer, lm::T5Model lm,
                          std::shared_ptr<lm::TextTokenizer> text, PromptTemplates templates) {
  HoiGpt m;
  m.dir_ = std::move(dir);
  m.tokenizer_ = std::move(tokenizer);
  m.lm_ = std::move(lm);
  m.text_ = std::move(text);
  check(m.lm_->config().vocab_size >= m.text_->size(),
        m.dir_ + ": the LM has " + std::to_string(m.lm_->config().vocab_size) +
            " vocabulary rows but its text tokenizer " + std::to_string(m.text_->size()) +
            " tokens; the lm folder is inconsistent");
  const auto& mc = m.tokenizer_->config().model;
  m.examples_ =
      std::make_shared<ExampleMaker>(*m.text_, std::move(templates), ExampleOptions{}, mc.hand_codes, mc.object_codes);
  objects::ObjectLibrary library(objects::dataset_library_options(m.dir_));  // built in, and MODEL/objects/
  m.objects_ = object_names(library);
  std::map<std::string, std::string> display;
  for (const auto& o : m.objects_) display[o.name] = o.display;
  m.examples_->set_display_names(display);
  return m;
}

HoiGpt HoiGpt::load(const std::string& dir, torch::Device device) {
  const auto cpath = (fs::path(dir) / "config.json").string();
  check(fs::is_directory(dir),
        "model folder '" + dir + "' does not exist; train one with `hoigpt train` or use models/hoigpt-small");
  check(fs::exists(cpath),
        "'" + dir + "' has no config.json, so it is not a hoigpt model folder (train one with `hoigpt train`)");
  const nlohmann::json j = read_json_file(cpath, "restore the folder or train it again");
  check(j.is_object() && j.contains("format") && j["format"].is_string() && j["format"] == kModelFormat,
        cpath + ": not a hoigpt model config (want \"format\": \"" + kModelFormat + "\")");
  for (const char* key : {"tokenizer", "lm"})
    check(j.contains(key) && j[key].is_string(), cpath + ": key \"" + key + "\" (a folder path) is missing");
  const auto tok_dir = resolve(dir, j["tokenizer"].get<std::string>());
  const auto lm_dir = resolve(dir, j["lm"].get<std::string>());
  auto tok = std::make_shared<tokenizer::Tokenizer>(tokenizer::Tokenizer::load(tok_dir));
  if (fs::is_directory(fs::path(dir) / "objects")) tok->use_objects_of(dir);  // its training data's imported objects
  auto search = tok->search();
  check(!j.contains("corpus_search_sweeps") || j["corpus_search_sweeps"].is_number_integer(),
        cpath + ": \"corpus_search_sweeps\" must be a whole number");
  search.sweeps = j.value("corpus_search_sweeps", 0);
  tok->set_search(search);
  auto text = std::make_shared<lm::TextTokenizer>(lm::TextTokenizer::load(lm_dir));
  auto model = lm::load_t5(lm_dir, device);
  model->eval();
  check(!j.contains("templates") || j["templates"].is_string(), cpath + ": \"templates\" must be a file name");
  const auto tpath = resolve(dir, j.value("templates", std::string("templates.json")));
  auto templates = fs::exists(tpath) ? PromptTemplates::load(tpath) : PromptTemplates::builtin();
  check(!j.contains("guidance") || (j["guidance"].is_number() && j["guidance"].get<double>() >= 0 &&
                                    std::isfinite(j["guidance"].get<double>())),
        cpath + ": \"guidance\" must be a number of 0 or more (1 = off)");
  auto m = from_parts(dir, std::move(tok), std::move(model), std::move(text), std::move(templates));
  m.tokenizer_dir_ = tok_dir;
  m.guidance_ = j.value("guidance", 1.0);
  check(!j.contains("rerank") || (j["rerank"].is_number_integer() && j["rerank"].get<int64_t>() >= 1 &&
                                  j["rerank"].get<int64_t>() <= kMaxRerank),
        cpath + ": \"rerank\" must be a whole number from 1 (off) to " + std::to_string(kMaxRerank));
  m.rerank_ = static_cast<int>(j.value("rerank", int64_t{1}));
  return m;
}

// ---- generation -----------------------------------------------------------------------------

std::vector<std::vector<torch::Tensor>> HoiGpt::generate_streams(const std::vector<StreamRequest>& requests,
                                                                 const TaskOptions& options) const {
  check(!requests.empty(), "generate: no prompts were given");
  int64_t longest = 0;
  std::vector<std::vector<int64_t>> prompts;
  std::vector<StreamConstraint::Row> rows;
  for (const auto& r : requests) {
    check(r.constraint.windows >= 0 && r.constraint.windows <= kMaxWindows,
          "generate: " + std::to_string(r.constraint.windows) + " windows asked for; one stream holds at most " +
              std::to_string(kMaxWindows));
    longest = std::max(longest, r.constraint.windows > 0 ? r.constraint.windows : kMaxWindows);
    prompts.push_back(r.prompt);
    rows.push_back(r.constraint);
  }
  const auto& v = examples_->vocab();
  const bool text_requests = !requests.front().sentence.empty();
  for (const auto& r : requests)
    check(r.sentence.empty() != text_requests, "generate: text -> HOI requests and completions cannot share a batch");
  check(options.rerank <= 1 || text_requests, "--rerank applies to text -> HOI only");
  const int rerank = text_requests ? (options.rerank < 0 ? rerank_ : options.rerank) : 1;
  const TaskOptions drawn = candidate_draw(options, rerank);
  auto g = generation_options(drawn, static_cast<int>(3 * longest + 3));
  if (options.guidance < 0) g.guidance = guidance_;
  if (g.guidance != 1.0) g.unconditional = examples_->null_prompt();
  torch::NoGradGuard no_grad;
  lm::HoiGrammar grammar(v, lm_->config().vocab_size, HoiMode::kHoiOnly, g.max_new_tokens);
  StreamConstraint constraint(v, rows, g.num_beams > 1 ? g.num_beams : g.num_return_sequences);
  auto out = lm::generate(*lm_.ptr(), prompts, g, {&grammar, &constraint});
  std::vector<std::vector<torch::Tensor>> codes(out.size());
  for (size_t i = 0; i < out.size(); ++i) {
    for (const auto& gen : out[i]) {
      const auto err = hoi_stream_error(gen.ids, v, HoiMode::kHoiOnly, true);
      check(err.empty(), "the model generated an invalid HOI stream (" + err + ")");
      auto c = v.codes(gen.ids);
      check(rows[i].windows == 0 || c.size(0) == rows[i].windows, "the model generated " + std::to_string(c.size(0)) +
                                                                      " windows, not the " +
                                                                      std::to_string(rows[i].windows) + " asked for");
      codes[i].push_back(c);
    }
  }
  if (rerank == 1) return codes;
  // Each output is the likeliest-captioned of its `rerank` candidates.
  for (size_t i = 0; i < codes.size(); ++i)
    codes[i] =
        best_of_each(codes[i], caption_log_likelihood(codes[i], requests[i].object, requests[i].sentence), rerank);
  return codes;
}

std::vector<double> HoiGpt::target_log_likelihood(const std::vector<std::vector<int64_t>>& prompts,
                                                  const std::vector<std::vector<int64_t>>& targets,
                                                  const std::vector<int64_t>& scored_from) const {
  const int64_t B = static_cast<int64_t>(prompts.size());
  size_t ts = 0, td = 0;
  for (int64_t b = 0; b < B; ++b) {
    ts = std::max(ts, prompts[static_cast<size_t>(b)].size());
    td = std::max(td, targets[static_cast<size_t>(b)].size());
  }
  const auto& cfg = lm_->config();
  auto ids = torch::full({B, static_cast<int64_t>(ts)}, cfg.pad_token_id, torch::kLong);
  auto mask = torch::zeros({B, static_cast<int64_t>(ts)}, torch::kLong);
  auto lab = torch::full({B, static_cast<int64_t>(td)}, int64_t{-100}, torch::kLong);
  auto scored = torch::zeros({B, static_cast<int64_t>(td)}, torch::kDouble);
  for (int64_t b = 0; b < B; ++b) {
    const auto& p = prompts[static_cast<size_t>(b)];
    const auto& t = targets[static_cast<size_t>(b)];
    const int64_t from = scored_from[static_cast<size_t>(b)];
    ids[b].narrow(0, 0, static_cast<int64_t>(p.size())).copy_(torch::tensor(p, torch::kLong));
    mask[b].narrow(0, 0, static_cast<int64_t>(p.size())).fill_(1);
    lab[b].narrow(0, 0, static_cast<int64_t>(t.size())).copy_(torch::tensor(t, torch::kLong));
    scored[b].narrow(0, from, static_cast<int64_t>(t.size()) - from).fill_(1);
  }
  torch::NoGradGuard no_grad;
  const auto device = lm_->shared->weight.device();
  auto logits = lm_.ptr()->forward(ids.to(device), mask.to(device),
                                   lm::shift_right(lab, cfg.decoder_start_token_id, cfg.pad_token_id).to(device));
  // Only the scored positions need normalising (a caption's few tokens after a long stream).
  const int64_t first = *std::min_element(scored_from.begin(), scored_from.end());
  const int64_t n = static_cast<int64_t>(td) - first;
  auto picked = lab.narrow(1, first, n).clamp_min(0).to(device).unsqueeze(-1);
  auto logp = logits.narrow(1, first, n).log_softmax(-1).gather(-1, picked).squeeze(-1).cpu();
  auto sums = (logp.to(torch::kDouble) * scored.narrow(1, first, n)).sum(1).contiguous();
  return std::vector<double>(sums.data_ptr<double>(), sums.data_ptr<double>() + B);
}

std::vector<double> HoiGpt::caption_log_likelihood(const std::vector<torch::Tensor>& codes, const std::string& object,
                                                   const std::string& sentence) const {
  check(!codes.empty(), "caption likelihood: no candidates were given");
  check(sentence.find_first_not_of(" \t\n\r") != std::string::npos, "caption likelihood: the sentence is empty");
  const auto& v = examples_->vocab();
  const auto words = text_->encode(sentence, true);  // the caption's tokens, eos last
  const auto templ = template_of(*examples_, TaskOptions{}, "hoi2t");
  const int64_t fpc = tokenizer_->frames_per_code();
  std::vector<std::vector<int64_t>> prompts, targets;
  std::vector<int64_t> given;
  for (const auto& c : codes) {
    PromptFields f;
    f.object = examples_->display_name(object);
    f.frames = c.size(0) * fpc;
    f.seconds = static_cast<double>(f.frames) / 20.0;
    f.motion = hoi_text(c);
    prompts.push_back(examples_->prompt(templ, f));
    auto target = v.stream(c);  // handed to the decoder, not scored
    given.push_back(static_cast<int64_t>(target.size()));
    target.insert(target.end(), words.begin(), words.end());
    targets.push_back(std::move(target));
  }
  return target_log_likelihood(prompts, targets, given);
}

std::vector<double> HoiGpt::motion_log_likelihood(const torch::Tensor& codes, const std::string& object,
                                                  const std::vector<std::string>& sentences) const {
  check(!sentences.empty(), "motion likelihood: no sentences were given");
  const auto templ = template_of(*examples_, TaskOptions{}, "t2hoi");
  auto target = examples_->vocab().stream(codes);
  target.push_back(examples_->vocab().eos);  // as the text -> HOI examples end
  std::vector<std::vector<int64_t>> prompts;
  for (const auto& sentence : sentences) {
    PromptFields f;
    f.caption = sentence;
    f.object = examples_->display_name(object);
    prompts.push_back(examples_->prompt(templ, f));
  }
  return target_log_likelihood(prompts, std::vector<std::vector<int64_t>>(sentences.size(), target),
                               std::vector<int64_t>(sentences.size(), 0));
}

std::vector<torch::Tensor> HoiGpt::generate_codes(const std::vector<int64_t>& prompt, int64_t windows,
                                                  const TaskOptions& options) const {
  return generate_streams({{prompt, {windows, {}}, "", ""}}, options).front();
}

std::vector<int64_t> HoiGpt::text_prompt(const std::string& text, const std::string& object, double seconds,
                                         const TaskOptions& options) const {
  PromptFields f;
  f.caption = text;
  f.object = examples_->display_name(object);
  f.seconds = seconds;
  f.frames = static_cast<int64_t>(std::llround(seconds * 20.0));
  return examples_->prompt(template_of(*examples_, options, seconds > 0 ? "t2hoi_length" : "t2hoi"), f);
}

std::vector<data::HoiSequence> HoiGpt::generate(const T2HoiRequest& request, const TaskOptions& options,
                                                std::vector<std::vector<int64_t>>* joins) const {
  check(request.text.find_first_not_of(" \t\n\r") != std::string::npos,
        "the prompt is empty; give a sentence such as "
        "\"The right hand picks up the mug.\"");
  check(std::isfinite(request.seconds) && request.seconds >= 0 && request.seconds <= kMaxSeconds,
        "--seconds must lie in (0, " + std::to_string(static_cast<int>(kMaxSeconds)) +
            "] (0 or absent: the model decides)");
  std::string object = request.object;
  if (object.empty()) {
    object = require_object(request.text, objects_);
  } else {
    const bool known =
        std::any_of(objects_.begin(), objects_.end(), [&](const ObjectName& o) { return o.name == object; });
    if (!known) {
      std::string names;
      for (const auto& o : objects_) names += (names.empty() ? "" : ", ") + o.name;
      throw Error("--object '" + object + "' is not in the object library; use one of: " + names);
    }
  }
  const int64_t fpc = tokenizer_->frames_per_code();
  const int64_t frames = request.seconds > 0 ? std::max<int64_t>(1, std::llround(request.seconds * 20.0)) : 0;
  const int64_t windows = frames > 0 ? (frames + fpc - 1) / fpc : 0;
  if (frames > 0 && frames < 3 * fpc)
    throw Error("--seconds " + std::to_string(request.seconds) + " is shorter than the shortest interaction (" +
                std::to_string(3 * fpc) + " frames, 0.6 s)");
  const double first_seconds = windows > kMaxWindows ? kMaxWindows * fpc / 20.0 : request.seconds;
  StreamRequest first_request{text_prompt(request.text, object, first_seconds, options),
                              {windows > kMaxWindows ? kMaxWindows : windows, {}},
                              request.text,
                              object};
  auto first = generate_streams({first_request}, options).front();
  std::vector<data::HoiSequence> out;
  if (joins) joins->assign(first.size(), {});
  for (size_t k = 0; k < first.size(); ++k) {
    auto seq = tokenizer_->decode(first[k], object, first[k].size(0) * fpc);
    if (windows > kMaxWindows) {
      TaskOptions one = options;
      one.samples = 1;
      one.guidance = 1.0;  // the continuation chunks are predictions, conditioned on their given windows
      one.rerank = 1;
      one.seed = options.seed + 7919 * (k + 1);
      seq = continue_to(seq, frames, one, joins ? &(*joins)[k] : nullptr);
    } else if (frames > 0) {
      seq = slice_frames(seq, 0, frames);
    }
    out.push_back(std::move(seq));
  }
  return out;
}

data::HoiSequence HoiGpt::continue_to(data::HoiSequence seq, int64_t frames, TaskOptions options,
                                      std::vector<int64_t>* joins) const {
  const int64_t fpc = tokenizer_->frames_per_code();
  const int64_t given_windows = prediction_windows(kMaxWindows);
  const int64_t overlap = given_windows * fpc;
  check(overlap == kJoinFrames, "continuation: the join length disagrees with the prediction prompt");
  while (seq.n_frames() < frames) {
    // The tail of what exists, encoded alone, is the given part of a prediction.
    auto tail = slice_frames(seq, seq.n_frames() - overlap, seq.n_frames());
    auto given = tokenizer_->encode(tail);
    const int64_t need = (frames - seq.n_frames() + fpc - 1) / fpc;
    const int64_t windows = std::min(kMaxWindows - given_windows, need);
    PromptFields f;
    f.motion = hoi_text(given);
    f.object = examples_->display_name(seq.object);
    f.frames = (given_windows + windows) * fpc;
    f.seconds = f.frames / 20.0;
    // The output holds the given windows (forced), then the new ones: a prediction's stream.
    auto fixed = torch::cat({given.to(torch::kLong), torch::full({windows, kWindowStreams}, -1, torch::kLong)}, 0);
    StreamRequest r{examples_->prompt(template_of(*examples_, TaskOptions{}, "predict"), f),
                    fixed_row(fixed, examples_->vocab()), "", ""};
    auto gen = generate_streams({r}, options).front();
    auto chunk = tokenizer_->decode(gen.front(), seq.object, (given_windows + windows) * fpc, seq.origin, seq.fps);
    // Fade the overlap from what exists to the chunk's own reconstruction of it.
    auto old_part = seq.frames.narrow(0, seq.n_frames() - overlap, overlap);
    auto new_part = chunk.frames.narrow(0, 0, overlap);
    auto blended = cross_fade(old_part, new_part);
    if (joins) joins->push_back(seq.n_frames() - overlap);
    seq.frames = torch::cat({seq.frames.narrow(0, 0, seq.n_frames() - overlap), blended,
                             chunk.frames.narrow(0, overlap, chunk.n_frames() - overlap)},
                            0);
    options.seed += 1;
  }
  return slice_frames(seq, 0, frames);
}

std::vector<std::string> HoiGpt::caption(const data::HoiSequence& seq, const TaskOptions& options) const {
  check(seq.n_frames() >= 1, "caption: the sequence has no frames");
  TaskSequence s;
  s.info.id = "input";
  s.info.object = seq.object;
  s.info.n_frames = seq.n_frames();
  s.info.fps = seq.fps;
  s.codes = tokenizer_->encode(seq);
  return caption_codes({&s}, options).front();
}

std::vector<std::vector<std::string>> HoiGpt::caption_codes(const std::vector<const TaskSequence*>& seqs,
                                                            const TaskOptions& options) const {
  check(!seqs.empty(), "caption: no sequences were given");
  check_unguided(options, "captions");
  const int rerank = options.rerank < 0 ? 1 : options.rerank;
  const TaskOptions drawn = candidate_draw(options, rerank);
  const auto& v = examples_->vocab();
  std::vector<std::vector<int64_t>> prompts, streams;
  size_t longest = 0;
  for (const TaskSequence* s : seqs) {
    PromptFields f = examples_->fields_of(s->info);
    f.motion = hoi_text(s->codes);
    prompts.push_back(examples_->prompt(template_of(*examples_, options, "hoi2t"), f));
    // The decoder is handed the stream first; the caption follows it (as in training).
    streams.push_back(v.stream(s->codes));
    longest = std::max(longest, streams.back().size());
  }
  auto g = generation_options(drawn, options.max_caption_tokens + static_cast<int>(longest));
  torch::NoGradGuard no_grad;
  TextOnly text_only(v);
  std::vector<const lm::LogitsProcessor*> processors{&text_only};
  std::optional<lm::NoRepeatNGram> no_repeat;
  if (options.no_repeat_ngram > 0) processors.push_back(&no_repeat.emplace(options.no_repeat_ngram));
  ForcedPrefix forced(streams, g.num_beams > 1 ? g.num_beams : g.num_return_sequences, v.eos);
  processors.push_back(&forced);  // last: it overrides the masks above while the stream is fed
  auto out = lm::generate(*lm_.ptr(), prompts, g, processors);
  std::vector<std::vector<std::string>> captions(out.size());
  for (size_t i = 0; i < out.size(); ++i)
    for (const auto& gen : out[i]) {
      check(gen.ids.size() >= streams[i].size(), "caption: the model stopped inside the given stream");
      auto text =
          text_->decode(std::vector<int64_t>(gen.ids.begin() + static_cast<int64_t>(streams[i].size()), gen.ids.end()));
      // The object is an input: a caption names it, whatever the LM read into the stream's codes.
      captions[i].push_back(options.raw_captions ? text : name_the_object(text, seqs[i]->info.object, objects_));
    }
  if (rerank == 1) return captions;
  // Each output is the candidate under which the given motion is likeliest.
  for (size_t i = 0; i < captions.size(); ++i)
    captions[i] =
        best_of_each(captions[i], motion_log_likelihood(seqs[i]->codes, seqs[i]->info.object, captions[i]), rerank);
  return captions;
}

std::vector<std::vector<torch::Tensor>> HoiGpt::complete_codes(Task task, const std::vector<const TaskSequence*>& seqs,
                                                               const TaskOptions& options) const {
  check(task == Task::kPredict || task == Task::kInterpolate || task == Task::kHandGen,
        "complete: the task must be predict, interpolate or handgen, not " + task_name(task));
  check_unguided(options, task_name(task));
  check(options.rerank < 0 || options.rerank == 1,
        "--rerank applies to text -> HOI only; drop it for " + task_name(task));
  TaskOptions unguided = options;
  unguided.guidance = 1.0;
  unguided.rerank = 1;
  const auto& v = examples_->vocab();
  std::vector<StreamRequest> requests;
  for (const TaskSequence* s : seqs) {
    const int64_t W = s->windows();
    check(W <= kMaxWindows, "sequence '" + s->info.id + "' has " + std::to_string(W) +
                                " windows; a completion handles at most " + std::to_string(kMaxWindows) + " (" +
                                std::to_string(kMaxWindows * 4 / 20.0) + " s)");
    PromptFields f = examples_->fields_of(s->info);
    f.motion = hoi_text(given_codes(task, *s));
    StreamRequest r;
    r.prompt = examples_->prompt(template_of(*examples_, options, task_name(task)), f);
    r.constraint = fixed_row(fixed_codes(task, *s), v);
    requests.push_back(std::move(r));
  }
  return generate_streams(requests, unguided);
}

std::vector<data::HoiSequence> HoiGpt::complete(Task task, const data::HoiSequence& seq,
                                                const TaskOptions& options) const {
  data::SequenceInfo info;
  info.id = "input";
  info.object = seq.object;
  info.n_frames = seq.n_frames();
  info.fps = seq.fps;
  auto s = encode_task_sequence(*tokenizer_, info, seq);
  auto codes = complete_codes(task, {&s}, options).front();
  std::vector<data::HoiSequence> out;
  for (const auto& c : codes) out.push_back(tokenizer_->decode(c, seq.object, seq.n_frames(), seq.origin, seq.fps));
  return out;
}

}  // namespace hoi::tasks
