// Training pairs (input ids, target ids) of both stages: span corruption over captions, HOI
// streams and caption + stream pairs (stage 1), and the five tasks with their prompt templates
// (stages 1 and 2). The targets of the completion tasks are defined here:
//   t2hoi        caption (± length) → the whole stream
//   hoi2t        the whole stream → a caption
//   predict      the first fifth, encoded alone → the rest of the stream
//   interpolate  the two ends encoded alone, the middle as <hoi_mask> windows → the whole stream,
//                its given windows being exactly the input's
//   handgen      the object's tokens with <hoi_mask> hands → the whole stream with those object tokens
#pragma once
#include <cstdint>
#include <map>
#include <random>
#include <string>
#include <utility>
#include <vector>

#include "hoi/core/hoi_tokens.h"
#include "hoi/lm/text_tokenizer.h"
#include "hoi/tasks/corpus.h"
#include "hoi/tasks/span_corruption.h"
#include "hoi/tasks/templates.h"

namespace hoi::tasks {

enum class ExampleKind { kSpanText, kSpanHoi, kSpanPair, kTextToHoi, kHoiToText, kPredict, kInterpolate, kHandGen };
inline constexpr int kExampleKinds = 8;
std::string kind_name(ExampleKind k);  // span_text, span_hoi, span_pair, t2hoi, hoi2t, predict, interpolate, handgen
ExampleKind kind_from_name(const std::string& name);  // unknown: hoi::Error listing the names
ExampleKind kind_of(Task t);

// Weights of the example kinds in a batch (normalised when drawn; 0 = never).
struct Mixture {
  std::vector<std::pair<ExampleKind, double>> weights;
  // Stage 1: span corruption of text 0.2, of HOI streams 0.3, of pairs 0.2, plus the supervised
  // text -> HOI 0.15 and HOI -> text 0.15 pairs.
  static Mixture pretrain();
  // Stage 2: t2hoi 0.35, hoi2t 0.2, predict 0.15, interpolate 0.15, handgen 0.15.
  static Mixture instruct();
  ExampleKind draw(std::mt19937_64& rng) const;
  // {"t2hoi": 0.35, …}; unknown names or negative / all-zero weights are errors naming `source`.
  static Mixture from_json_text(const std::string& json_text, const std::string& source);
  std::string to_json_text() const;
};

struct ExampleOptions {
  bool held_out_templates = false;  // draw from the held-out fifth of the templates instead of the seen ones
  double length_prob = 0.5;         // t2hoi: share of prompts that state the length
  double null_prompt_prob = 0;      // t2hoi: share of examples whose prompt is the null prompt (for guidance)
  SpanCorruptionOptions spans;      // stage 1 noise
};

struct Example {
  std::vector<int64_t> input, target;  // target ends with eos
  ExampleKind kind = ExampleKind::kTextToHoi;
  // 1 at the target positions the task fixes (the given windows, forced at generation): the
  // decoder is fed them but they are never scored. Empty: every position is scored.
  std::vector<uint8_t> given;
};

// The stream given to each completion task in its prompt, as codes [W', 3] (< 0 = <hoi_mask>):
// the first P windows for predict, every window with the hidden ones masked otherwise.
torch::Tensor given_codes(Task task, const TaskSequence& s);
// What a completion task fixes in its output, codes [W, 3] over every window (< 0 = generated):
// the prefix for predict, the head and tail for interpolate, the object stream for handgen. The
// output carries these tokens exactly (the decoder is handed them), so a continuation reads the
// given windows through its own history as well as through the encoder.
torch::Tensor fixed_codes(Task task, const TaskSequence& s);
// The whole target stream of a task, codes [W, 3]: the sequence's codes with the fixed windows
// taken from what the task gives (each given part is encoded from its own frames).
torch::Tensor target_codes(Task task, const TaskSequence& s);

class ExampleMaker {
 public:
  // `text` must hold the HOI tokens for the corpus's code counts (checked).
  ExampleMaker(const lm::TextTokenizer& text, PromptTemplates templates, ExampleOptions options, int64_t hand_codes,
               int64_t object_codes);
  // A random example of `kind` from sequence `s` (random caption, template, spans).
  Example make(ExampleKind kind, const TaskSequence& s, std::mt19937_64& rng) const;
  // The prompt of a task from a given template and fields ({motion} filled by the caller with a
  // stream's text form).
  std::vector<int64_t> prompt(const std::string& templ, const PromptFields& fields) const;
  // The prompt that says nothing (the empty text): what text → HOI is conditioned on when a
  // model trained with null_prompt_prob > 0 is guided (lm::GenerationOptions::guidance).
  std::vector<int64_t> null_prompt() const;
  // A copy that never draws the null prompt: validation measures the prompts users give.
  ExampleMaker without_null_prompts() const;
  const HoiVocab& vocab() const { return vocab_; }
  const lm::TextTokenizer& text() const { return text_; }
  const PromptTemplates& templates() const { return templates_; }
  // Library name → the name captions use ("waterbottle" → "water bottle") for {object}; names not
  // listed are used as they are.
  void set_display_names(std::map<std::string, std::string> names) { display_ = std::move(names); }
  std::string display_name(const std::string& object) const;
  // The fields a sequence gives every template: its object's display name, frames and seconds.
  PromptFields fields_of(const data::SequenceInfo& info) const;
  // The template list a task draws from ("t2hoi", "t2hoi_length", …) under these options.
  std::vector<std::string> templates_of(const std::string& list) const;

 private:
  const lm::TextTokenizer& text_;
  PromptTemplates templates_;
  ExampleOptions o_;
  HoiVocab vocab_;
  std::map<std::string, std::string> display_;
};

}  // namespace hoi::tasks
