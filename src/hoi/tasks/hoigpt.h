// HOIGPT as users hold it: an HOI tokenizer folder and a T5 language model folder together, and
// the one place the five tasks run (prompt → generate under the grammar → parse → decode).
//
// A model folder:
//   config.json      {"format": "hoigpt-model-1", "tokenizer": "tokenizer", "lm": "lm",
//                     "corpus_search_sweeps": 0, "stage": "instruct", …}; "tokenizer" and "lm" are
//                     paths relative to the folder (or absolute)
//   tokenizer/       the HOI tokenizer folder (a copy)
//   lm/              a Hugging Face T5 folder whose text tokenizer holds the HOI tokens
//   templates.json   the prompt templates the model was trained with
#pragma once
#include <torch/types.h>

#include <cstdint>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "hoi/data/hoi_sequence.h"
#include "hoi/lm/generate.h"
#include "hoi/tasks/examples.h"
#include "hoi/tasks/object_match.h"

namespace hoi::tokenizer {
class Tokenizer;
}

namespace hoi::tasks {

struct TaskOptions {
  int samples = 1;              // outputs per input (> 1 samples; 1 with do_sample off is greedy)
  bool do_sample = false;       // sample instead of the most likely token
  double temperature = 1.0;     // sampling temperature
  int top_k = 0;                // sampling: keep the k most likely tokens (0 = all)
  double top_p = 1.0;           // sampling: nucleus mass (1 = all)
  int num_beams = 1;            // beam search width (greedy decoding when 1 and not sampling)
  uint64_t seed = 0;            // sampling seed
  std::string templ;            // the prompt template ("" = the first seen template of the task)
  int max_caption_tokens = 64;  // hoi2t: tokens generated at most
  bool raw_captions = false;    // hoi2t: keep the LM's words as they are (false: a caption's mention of
                                // another library object becomes the input's object, name_the_object)
  int no_repeat_ngram = 3;      // hoi2t: a caption never repeats a run of this many tokens (0 = off)
  double guidance = -1;         // t2hoi: classifier-free guidance scale against the null prompt (1 = off;
                                // needs a model trained with --null-prompt-prob); < 0: the model folder's
  int rerank = -1;              // each output is the best of this many sampled candidates by the model's own
                                // likelihood of the other side: t2hoi, of the sentence as the motion's caption
                                // (< 0: the model folder's); hoi2t, of the motion given the caption (< 0: off);
                                // 1 = off
};

struct T2HoiRequest {
  std::string text;    // the sentence
  std::string object;  // library name; "" = matched in the text
  double seconds = 0;  // requested length (0 = the model decides); beyond the training
                       // length the sequence is continued chunk by chunk
};

// One chunk limit: the longest stream the model generates in one go (the data engine's 196-frame
// limit rounded up to whole windows).
inline constexpr int64_t kMaxWindows = 49;
// Longest sequence a request may ask for.
inline constexpr double kMaxSeconds = 120.0;
// Most candidates a reranked output (text → HOI or caption) may be chosen from.
inline constexpr int kMaxRerank = 64;

// Frames a continuation chunk is cross-faded over (the prediction prompt's 10 windows).
inline constexpr int64_t kJoinFrames = 40;

// Blends the `overlap` frames where a continuation chunk meets what exists: from `existing`
// [n, D] to `fresh` [n, D] (the chunk's own reconstruction of the same frames) with minimum-jerk
// weights 10τ³ − 15τ⁴ + 6τ⁵, whose first and second derivatives vanish at both ends, so the
// blend leaves each side with that side's own velocity (a linear fade adds (fresh − existing)/n
// to the velocity at both seams).
torch::Tensor cross_fade(const torch::Tensor& existing, const torch::Tensor& fresh);

// How smooth the joins of a continued sequence are, as velocity changes per frame (m/s per frame,
// |x[t+1] − 2x[t] + x[t−1]|·fps, the largest of the two wrists and the object). A join starting
// at frame j has two seams, j (the fade starts) and j + overlap (the chunk's own frames begin,
// and with them its generated part); the jump at a join is the largest change centred on a seam
// or one frame either side. "Inside" is every frame outside the fades and seams; the fades'
// interior, a blend of two motions, is reported on its own.
struct JoinReport {
  int64_t joins = 0;
  double max_jump = 0;    // largest velocity change at a seam
  double p99_inside = 0;  // 99th percentile inside the chunks
  double p99_fade = 0;    // 99th percentile inside the cross-fades
};
JoinReport measure_joins(const data::HoiSequence& seq, const std::vector<int64_t>& joins,
                         int64_t overlap = kJoinFrames);

// Copies model folder `src` to `dst` for shipping: the LM's weights in `dtype` (bfloat16 halves
// them), the tokenizer's config and weights, the templates and config; no training state.
// `guidance` >= 0 sets the folder's text → HOI guidance scale ("guidance" in config.json) and
// `rerank` >= 1 its candidates per output ("rerank"); below those, the source's hold.
void export_model(const std::string& src, const std::string& dst, torch::ScalarType dtype, double guidance = -1,
                  int rerank = -1);

// Forces the parts of an HOI-only output a task fixes: the number of windows (then </hoi>), and
// per stream position a given token. Row r of a batch belongs to input r / rows_per_input.
class StreamConstraint : public lm::LogitsProcessor {
 public:
  struct Row {
    int64_t windows = 0;         // exact window count (0 = any, up to the generation limit)
    std::vector<int64_t> fixed;  // per stream position (0 = first token after <hoi>) the forced id, or -1
  };
  StreamConstraint(HoiVocab vocab, std::vector<Row> rows, int64_t rows_per_input);
  void apply(const std::vector<std::vector<int64_t>>& prefixes, torch::Tensor& scores) const override;

 private:
  HoiVocab v_;
  std::vector<Row> rows_;
  int64_t per_;
};

class HoiGpt {
 public:
  // Loads a model folder; a missing part, a mismatched HOI vocabulary (the LM's code tokens must
  // be the tokenizer's code counts) or a corrupt file is an error naming the folder and the fix.
  static HoiGpt load(const std::string& dir, torch::Device device = torch::kCPU);
  // A model held in memory (a trainer's current weights); `dir` names it in messages.
  static HoiGpt from_parts(std::string dir, std::shared_ptr<tokenizer::Tokenizer> tokenizer, lm::T5Model lm,
                           std::shared_ptr<lm::TextTokenizer> text, PromptTemplates templates);
  // Writes DIR/config.json and DIR/templates.json of a model folder whose tokenizer/ and lm/ are
  // in place; `extra` keys (stage, steps, corpus_search_sweeps …) are merged in.
  static void write_config(const std::string& dir, const PromptTemplates& templates,
                           const nlohmann::json& extra = nlohmann::json::object());

  const std::string& dir() const { return dir_; }
  const std::string& tokenizer_dir() const { return tokenizer_dir_; }  // "" for a model held in memory
  tokenizer::Tokenizer& tokenizer() const { return *tokenizer_; }
  lm::T5ModelImpl& lm() const { return *lm_.ptr(); }
  const lm::TextTokenizer& text() const { return *text_; }
  const ExampleMaker& examples() const { return *examples_; }
  const std::vector<ObjectName>& objects() const { return objects_; }
  // The text → HOI guidance scale used when a request leaves it to the model: config.json's
  // "guidance" (1, none, when the folder names none).
  double guidance() const { return guidance_; }
  // The text → HOI candidates per output used when a request leaves it to the model: config.json's
  // "rerank" (1, none, when the folder names none).
  int rerank() const { return rerank_; }

  // Text → HOI: `samples` sequences of the object the text names. With `joins`, the first frame
  // of every continuation chunk's cross-fade, per sample (empty for one-chunk sequences).
  std::vector<data::HoiSequence> generate(const T2HoiRequest& request, const TaskOptions& options = {},
                                          std::vector<std::vector<int64_t>>* joins = nullptr) const;
  // One stream to generate: a prompt and what the task fixes of the output.
  struct StreamRequest {
    std::vector<int64_t> prompt;       // input ids (eos-terminated)
    StreamConstraint::Row constraint;  // window count and forced tokens
    std::string sentence;              // text → HOI: the sentence asked for ("" for the other tasks)
    std::string object;                // text → HOI: the object's library name
  };
  // Batched, under the grammar and each request's constraint: codes [W, 3] per request and sample.
  // Text → HOI requests are reranked when the options (or the folder) ask for it: each output is
  // the candidate, of `rerank` sampled ones, whose caption likelihood of the sentence is highest.
  std::vector<std::vector<torch::Tensor>> generate_streams(const std::vector<StreamRequest>& requests,
                                                           const TaskOptions& options) const;
  // The text → HOI prompt of a sentence (the length stated when seconds > 0).
  std::vector<int64_t> text_prompt(const std::string& text, const std::string& object, double seconds,
                                   const TaskOptions& options) const;
  // Token-level: the codes [W, 3] of each sample, for a prompt and a window count (0 = free).
  std::vector<torch::Tensor> generate_codes(const std::vector<int64_t>& prompt, int64_t windows,
                                            const TaskOptions& options) const;
  // Per candidate codes [W, 3] of `object`: the log-likelihood (natural log, summed over its tokens
  // and eos) of `sentence` as the caption the model writes for them, under its first seen caption
  // template, the stream handed to the decoder first as in captioning.
  std::vector<double> caption_log_likelihood(const std::vector<torch::Tensor>& codes, const std::string& object,
                                             const std::string& sentence) const;
  // Per sentence: the log-likelihood (natural log, summed over the stream's tokens and eos) of the
  // motion `codes` [W, 3] of `object` as the model's text → HOI answer to it, under its first seen
  // text → HOI template (no length stated).
  std::vector<double> motion_log_likelihood(const torch::Tensor& codes, const std::string& object,
                                            const std::vector<std::string>& sentences) const;
  // HOI → text.
  std::vector<std::string> caption(const data::HoiSequence& seq, const TaskOptions& options = {}) const;
  // Captions of encoded sequences, batched: per input, `samples` captions.
  std::vector<std::vector<std::string>> caption_codes(const std::vector<const TaskSequence*>& seqs,
                                                      const TaskOptions& options) const;
  // Prediction (the first fifth given, the rest generated), interpolation (frames 25–75% hidden)
  // and object-conditioned hands; each returns whole sequences of the input's length.
  std::vector<data::HoiSequence> complete(Task task, const data::HoiSequence& seq,
                                          const TaskOptions& options = {}) const;

  // The same tasks on corpus entries (already encoded), batched: codes [W, 3] per input and sample.
  std::vector<std::vector<torch::Tensor>> complete_codes(Task task, const std::vector<const TaskSequence*>& seqs,
                                                         const TaskOptions& options) const;

 private:
  // Per row: the summed log-likelihood of targets[b] from position scored_from[b] on, the decoder
  // teacher-forced with the whole target, the encoder reading prompts[b] (one batch).
  std::vector<double> target_log_likelihood(const std::vector<std::vector<int64_t>>& prompts,
                                            const std::vector<std::vector<int64_t>>& targets,
                                            const std::vector<int64_t>& scored_from) const;
  // Continues `seq` to `frames` frames chunk by chunk: each chunk is a prediction given the last
  // frames (encoded alone), cross-faded into the sequence over those frames (their first frames
  // appended to `joins`).
  data::HoiSequence continue_to(data::HoiSequence seq, int64_t frames, TaskOptions options,
                                std::vector<int64_t>* joins) const;

  std::string dir_, tokenizer_dir_;
  double guidance_ = 1.0;
  int rerank_ = 1;
  std::shared_ptr<tokenizer::Tokenizer> tokenizer_;
  lm::T5Model lm_{nullptr};
  std::shared_ptr<lm::TextTokenizer> text_;
  std::shared_ptr<ExampleMaker> examples_;
  std::vector<ObjectName> objects_;
};

}  // namespace hoi::tasks
