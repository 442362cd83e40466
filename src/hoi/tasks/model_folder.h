// A hoigpt model folder made ready for training: the tokenizer copied in, the LM started from a
// preset, a Hugging Face T5 folder or an earlier stage's folder, the HOI tokens checked.
#pragma once
#include <cstdint>
#include <string>

#include "hoi/tasks/corpus.h"

namespace hoi {
struct HoiVocab;
}
namespace hoi::lm {
class TextTokenizer;
class T5ModelImpl;
}  // namespace hoi::lm

namespace hoi::tasks {

// Creates model folder `out`: copies the tokenizer folder into out/tokenizer; the LM from `lm_start`, which is either a
// preset name of lm::t5_preset_names() (then a SentencePiece model of `spm_vocab` pieces is trained on the training
// captions of `train` plus the words of the templates, the HOI tokens for the corpus's code counts are added, and the
// vocabulary is set to the tokenizer's size), or a Hugging Face T5 folder with spiece.model (e.g. Flan-T5; the HOI
// tokens are added and the vocabulary resized as `hoigpt lm add-hoi-tokens` does), or an existing hoigpt model
// folder (its lm/ is copied: stage 2 starting from stage 1; its templates.json is kept). Writes config.json via
// HoiGpt::write_config. The folder is assembled beside `out` and renamed into place, so a failure leaves no half
// folder; an existing `out` is an error. `code_embeddings` (a preset start only): the HOI code tokens' input and
// output rows start from the tokenizer's codebooks (embed_codebooks) instead of at random. `dropout` >= 0 sets the
// LM's dropout_rate (lm/config.json) for the training to come, whatever the start's; < 0 keeps the start's.
void prepare_model_folder(const std::string& out, const std::string& tokenizer_dir, const std::string& lm_start,
                          const TaskCorpus& train, int spm_vocab, uint64_t seed, bool code_embeddings = false,
                          double dropout = -1);

// Sets the rows of the <hand_k> and <obj_k> tokens of `model` (shared embedding, and lm_head when untied) from the
// tokenizer's codebooks: each codebook standardised, mapped to d_model by its own random orthonormal map (seeded),
// scaled to the norm of the existing rows and mixed 3:1 in variance with them, so that codes the tokenizer decodes
// alike start near each other while every row stays distinct. The text rows are untouched.
void embed_codebooks(lm::T5ModelImpl& model, const HoiVocab& vocab, const std::string& tokenizer_dir, uint64_t seed);

// Every HOI token for the code counts is in `text`, or an error naming `where` and the fix.
void check_hoi_tokens(const lm::TextTokenizer& text, int64_t hand_codes, int64_t object_codes,
                      const std::string& where);

}  // namespace hoi::tasks
