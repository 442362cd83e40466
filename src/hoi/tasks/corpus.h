// The language model's training corpus: every sequence of a split encoded once by the HOI
// tokenizer, whole and in the pieces the completion tasks give the model (the first fifth for
// prediction, the two ends for interpolation), each piece encoded from its own frames so that
// nothing of a hidden part reaches the given tokens through the encoder's receptive field.
// Both training stages read it. On disk: CORPUS/<split>.safetensors + CORPUS/<split>.jsonl.
#pragma once
#include <torch/types.h>

#include <cstdint>
#include <string>
#include <utility>
#include <vector>

#include "hoi/data/dataset.h"

namespace hoi::tokenizer {
class Tokenizer;
}

namespace hoi::tasks {

// Windows given to the prediction task: the first fifth of W windows, at least 1 and at most W − 1.
int64_t prediction_windows(int64_t windows);
// Interpolation: windows [0, first) and [second, W) are given, the middle (frames 25%–75%) hidden;
// first ≥ 1, second − first ≥ 1, second < W. Needs W ≥ 3.
std::pair<int64_t, int64_t> interpolation_windows(int64_t windows);

// Frames [from, to) of a sequence (to clamped to its length), a sequence of its own.
data::HoiSequence slice_frames(const data::HoiSequence& seq, int64_t from, int64_t to);

struct TaskSequence {
  data::SequenceInfo info;  // manifest line: id, object, n_frames, captions, actions
  torch::Tensor codes;      // [W, 3] the whole sequence (left hand, right hand, object per window)
  torch::Tensor prefix;     // [P, 3] the prediction task's given windows, encoded from their frames alone
  torch::Tensor head;       // [H, 3] interpolation: the first given windows, encoded alone
  torch::Tensor tail;       // [W − E, 3] interpolation: the last given windows, encoded alone
  int64_t windows() const { return codes.size(0); }
};

struct TaskCorpus {
  std::vector<TaskSequence> sequences;
  std::string tokenizer;         // the tokenizer folder that encoded it
  std::string tokenizer_digest;  // tokenizer_digest() of that folder when it did
  int64_t hand_codes = 0, object_codes = 0, frames_per_code = 4;
  int search_sweeps = 0;  // the encoder's code search (0: nearest codes)
  size_t size() const { return sequences.size(); }
};

// A digest of a tokenizer folder's config.json and model.safetensors (64-bit FNV-1a, hex): a
// corpus made by other weights is rebuilt rather than reused.
std::string tokenizer_digest(const std::string& tokenizer_dir);

// Encodes `split` of `dataset` with `tok` (its current search setting) on `workers` threads,
// with progress. Sequences shorter than 3 windows are an error naming them.
TaskCorpus build_task_corpus(const tokenizer::Tokenizer& tok, const data::Dataset& dataset, const std::string& split,
                             const std::string& tokenizer_dir, int workers = 0);
// The pieces of one sequence (what build_task_corpus stores for it); also used at generation
// time to encode a user's sequence exactly as the corpus did.
TaskSequence encode_task_sequence(const tokenizer::Tokenizer& tok, const data::SequenceInfo& info,
                                  const data::HoiSequence& seq);

// Writes DIR/<split>.safetensors and DIR/<split>.jsonl atomically.
void save_task_corpus(const std::string& dir, const std::string& split, const TaskCorpus& corpus);
// Validates every shape, offset and code range; errors name the file and the fix.
TaskCorpus load_task_corpus(const std::string& dir, const std::string& split);
// Where a dataset keeps the corpus of a tokenizer: DATA/lm-corpus/<tokenizer_digest>, so any
// copy of the same tokenizer finds it and other weights never do.
std::string default_corpus_dir(const std::string& data_dir, const std::string& tokenizer_dir);
// DIR/<split> when it exists and was made by this tokenizer folder (same digest) from the split's
// current manifest lines (a re-synthesised or edited data set differs there), else built and
// saved there first.
TaskCorpus cached_task_corpus(const std::string& dir, const std::string& split, const tokenizer::Tokenizer& tok,
                              const std::string& tokenizer_dir, const data::Dataset& dataset, int workers = 0);

}  // namespace hoi::tasks
