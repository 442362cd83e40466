#include "hoi/tasks/examples.h"

#include <ATen/ATen.h>
#include <nlohmann/json.hpp>

#include <cmath>

#include "hoi/core/error.h"

namespace hoi::tasks {

namespace {

const char* const kKindNames[kExampleKinds] = {"span_text", "span_hoi", "span_pair",   "t2hoi",
                                               "hoi2t",     "predict",  "interpolate", "handgen"};

// Uniform in [0, 1) and in [0, n) from the generator's raw output, identical on every standard library.
double uniform01(std::mt19937_64& rng) { return static_cast<double>(rng() >> 11) * 0x1.0p-53; }
size_t pick(size_t n, std::mt19937_64& rng) { return static_cast<size_t>(rng() % n); }

std::vector<int64_t> with_eos(std::vector<int64_t> ids, int64_t eos) {
  ids.push_back(eos);
  return ids;
}

// The Example::given flags of a target that begins with a stream whose fixed part is `fixed`,
// the stream of the fixed codes: its code tokens are given, its <hoi_mask> ones (free), <hoi> and
// </hoi> are not.
std::vector<uint8_t> given_flags(const std::vector<int64_t>& fixed, const HoiVocab& v, size_t target_length) {
  std::vector<uint8_t> given(target_length, 0);
  for (size_t i = 0; i < fixed.size() && i < target_length; ++i)
    given[i] = v.is_hand(fixed[i]) || v.is_object(fixed[i]);
  return given;
}

}  // namespace

std::string kind_name(ExampleKind k) { return kKindNames[static_cast<int>(k)]; }

ExampleKind kind_from_name(const std::string& name) {
  std::string all;
  for (int k = 0; k < kExampleKinds; ++k) {
    if (name == kKindNames[k]) return static_cast<ExampleKind>(k);
    all += std::string(k ? ", " : "") + kKindNames[k];
  }
  throw Error("unknown example kind '" + name + "'; use one of " + all);
}

ExampleKind kind_of(Task t) {
  switch (t) {
    case Task::kTextToHoi: return ExampleKind::kTextToHoi;
    case Task::kHoiToText: return ExampleKind::kHoiToText;
    case Task::kPredict: return ExampleKind::kPredict;
    case Task::kInterpolate: return ExampleKind::kInterpolate;
    case Task::kHandGen: return ExampleKind::kHandGen;
  }
  return ExampleKind::kTextToHoi;
}

// ---- mixture --------------------------------------------------------------------------------

Mixture Mixture::pretrain() {
  return {{{ExampleKind::kSpanText, 0.2},
           {ExampleKind::kSpanHoi, 0.3},
           {ExampleKind::kSpanPair, 0.2},
           {ExampleKind::kTextToHoi, 0.15},
           {ExampleKind::kHoiToText, 0.15}}};
}

Mixture Mixture::instruct() {
  return {{{ExampleKind::kTextToHoi, 0.35},
           {ExampleKind::kHoiToText, 0.2},
           {ExampleKind::kPredict, 0.15},
           {ExampleKind::kInterpolate, 0.15},
           {ExampleKind::kHandGen, 0.15}}};
}

ExampleKind Mixture::draw(std::mt19937_64& rng) const {
  double total = 0;
  for (const auto& [k, w] : weights) total += w;
  check(total > 0, "the task mixture has no positive weight");
  double u = uniform01(rng) * total;
  for (const auto& [k, w] : weights) {
    if (w <= 0) continue;
    if (u < w) return k;
    u -= w;
  }
  for (auto it = weights.rbegin(); it != weights.rend(); ++it)
    if (it->second > 0) return it->first;
  return weights.back().first;
}

Mixture Mixture::from_json_text(const std::string& json_text, const std::string& source) {
  auto j = nlohmann::json::parse(json_text, nullptr, false);
  check(!j.is_discarded() && j.is_object(),
        source + ": the mixture must be a JSON object like {\"t2hoi\": 0.35, \"hoi2t\": 0.2}");
  Mixture m;
  double total = 0;
  for (const auto& [name, w] : j.items()) {
    check(w.is_number() && w.get<double>() >= 0 && std::isfinite(w.get<double>()),
          source + ": the weight of '" + name + "' must be a number >= 0");
    m.weights.emplace_back(kind_from_name(name), w.get<double>());
    total += w.get<double>();
  }
  check(total > 0, source + ": the mixture needs at least one positive weight");
  return m;
}

std::string Mixture::to_json_text() const {
  nlohmann::json j = nlohmann::json::object();
  for (const auto& [k, w] : weights) j[kind_name(k)] = w;
  return j.dump();
}

// ---- the tasks' streams ---------------------------------------------------------------------

torch::Tensor given_codes(Task task, const TaskSequence& s) {
  switch (task) {
    case Task::kPredict: return s.prefix;
    case Task::kInterpolate:
    case Task::kHandGen: return fixed_codes(task, s);
    case Task::kTextToHoi:
    case Task::kHoiToText: return s.codes;
  }
  return s.codes;
}

torch::Tensor fixed_codes(Task task, const TaskSequence& s) {
  const int64_t W = s.windows();
  switch (task) {
    case Task::kPredict: {
      const int64_t P = s.prefix.size(0);
      auto rest = torch::full({W - P, kWindowStreams}, -1, torch::kLong);
      return torch::cat({s.prefix.to(torch::kLong), rest}, 0);
    }
    case Task::kInterpolate: {
      const auto [first, second] = interpolation_windows(W);
      auto hidden = torch::full({second - first, kWindowStreams}, -1, torch::kLong);
      return torch::cat({s.head.to(torch::kLong), hidden, s.tail.to(torch::kLong)}, 0);
    }
    case Task::kHandGen: {
      auto g = s.codes.to(torch::kLong).clone();
      g.narrow(1, 0, 2).fill_(-1);
      return g;
    }
    case Task::kTextToHoi:
    case Task::kHoiToText: return torch::full({W, kWindowStreams}, -1, torch::kLong);
  }
  return torch::full({W, kWindowStreams}, -1, torch::kLong);
}

torch::Tensor target_codes(Task task, const TaskSequence& s) {
  auto fixed = fixed_codes(task, s);
  return torch::where(fixed >= 0, fixed, s.codes.to(torch::kLong));
}

// ---- examples -------------------------------------------------------------------------------

ExampleMaker::ExampleMaker(const lm::TextTokenizer& text, PromptTemplates templates, ExampleOptions options,
                           int64_t hand_codes, int64_t object_codes)
    : text_(text), templates_(std::move(templates)), o_(options) {
  o_.spans.validate();
  check(o_.length_prob >= 0 && o_.length_prob <= 1, "length_prob must lie in [0, 1]");
  check(o_.null_prompt_prob >= 0 && o_.null_prompt_prob <= 1, "null_prompt_prob must lie in [0, 1]");
  auto v = text_.hoi_vocab();
  check(v.has_value(),
        "the LM's text tokenizer has no HOI tokens (<hoi> …); make the model folder with `hoigpt train`, "
        "or add them with `hoigpt lm add-hoi-tokens`");
  vocab_ = *v;
  check(vocab_.hand_count == hand_codes && vocab_.object_count == object_codes,
        "the LM's text tokenizer holds " + std::to_string(vocab_.hand_count) + " hand and " +
            std::to_string(vocab_.object_count) + " object code tokens, but the HOI tokenizer has " +
            std::to_string(hand_codes) + " and " + std::to_string(object_codes) +
            " codes; pair the LM with the tokenizer it was trained with");
}

std::string ExampleMaker::display_name(const std::string& object) const {
  auto it = display_.find(object);
  return it == display_.end() ? object : it->second;
}

PromptFields ExampleMaker::fields_of(const data::SequenceInfo& info) const {
  PromptFields f;
  f.object = display_name(info.object);
  f.frames = info.n_frames;
  f.seconds = static_cast<double>(info.n_frames) / info.fps;
  return f;
}

std::vector<std::string> ExampleMaker::templates_of(const std::string& list) const {
  return o_.held_out_templates ? templates_.held_out(list) : templates_.seen(list);
}

std::vector<int64_t> ExampleMaker::prompt(const std::string& templ, const PromptFields& fields) const {
  return text_.encode(PromptTemplates::fill(templ, fields), true);
}

std::vector<int64_t> ExampleMaker::null_prompt() const { return text_.encode("", true); }

ExampleMaker ExampleMaker::without_null_prompts() const {
  ExampleMaker m = *this;
  m.o_.null_prompt_prob = 0;
  return m;
}

Example ExampleMaker::make(ExampleKind kind, const TaskSequence& s, std::mt19937_64& rng) const {
  check(!s.info.captions.empty(), "sequence '" + s.info.id + "' has no caption");
  const std::string& caption = s.info.captions[pick(s.info.captions.size(), rng)];
  const int64_t eos = text_.eos_id();
  auto from = [&](const std::string& list) {
    auto t = templates_of(list);
    check(!t.empty(), "the prompt templates hold no " + std::string(o_.held_out_templates ? "held-out" : "seen") +
                          " template in list '" + list + "'");
    return t[pick(t.size(), rng)];
  };
  auto span = [&](const std::vector<int64_t>& tokens) {
    auto c = span_corrupt(
        tokens, o_.spans, rng, [&](int k) { return text_.extra_id(k); }, text_.extra_ids(), eos);
    return Example{std::move(c.input), std::move(c.target), kind, {}};
  };
  PromptFields f = fields_of(s.info);
  f.caption = caption;
  switch (kind) {
    case ExampleKind::kSpanText: return span(text_.encode(caption, false));
    case ExampleKind::kSpanHoi: return span(vocab_.stream(s.codes));
    case ExampleKind::kSpanPair: {
      auto t = text_.encode(caption, false);
      auto h = vocab_.stream(s.codes);
      t.insert(t.end(), h.begin(), h.end());
      return span(t);
    }
    case ExampleKind::kTextToHoi: {
      // Drawn only when asked for, so that runs without null prompts draw what they always drew.
      if (o_.null_prompt_prob > 0 && uniform01(rng) < o_.null_prompt_prob)
        return {null_prompt(), with_eos(vocab_.stream(s.codes), eos), kind, {}};
      const bool length = uniform01(rng) < o_.length_prob;
      return {prompt(from(length ? "t2hoi_length" : "t2hoi"), f), with_eos(vocab_.stream(s.codes), eos), kind, {}};
    }
    case ExampleKind::kHoiToText: {
      f.motion = hoi_text(s.codes);
      // The caption follows the stream: the decoder is handed the stream (given, not scored) and
      // reads it through its own history, as it reads the streams it writes.
      auto target = vocab_.stream(s.codes);
      std::vector<uint8_t> given(target.size(), 1);
      const auto words = text_.encode(caption, true);
      target.insert(target.end(), words.begin(), words.end());
      given.resize(target.size(), 0);
      return {prompt(from("hoi2t"), f), std::move(target), kind, std::move(given)};
    }
    case ExampleKind::kPredict:
    case ExampleKind::kInterpolate:
    case ExampleKind::kHandGen: {
      const Task task = kind == ExampleKind::kPredict       ? Task::kPredict
                        : kind == ExampleKind::kInterpolate ? Task::kInterpolate
                                                            : Task::kHandGen;
      f.motion = hoi_text(given_codes(task, s));
      auto target = with_eos(vocab_.stream(target_codes(task, s)), eos);
      auto given = given_flags(vocab_.stream(fixed_codes(task, s)), vocab_, target.size());
      return {prompt(from(task_name(task)), f), std::move(target), kind, std::move(given)};
    }
  }
  throw Error("unknown example kind");
}

}  // namespace hoi::tasks
