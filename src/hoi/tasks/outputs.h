// What the tasks hand to people and to the evaluation: generated sequences as dataset folders
// (so `data show`, `eval motion` and the other tools read them), filmstrips and animated .glb
// files, and a whole test split answered in the layout `eval motion` / `eval text` read.
#pragma once
#include <string>
#include <utility>
#include <vector>

#include "hoi/data/dataset.h"
#include "hoi/tasks/hoigpt.h"

namespace hoi::tasks {

// Writes each (manifest line, sequence) into dataset folder `dir` (manifest.jsonl, seq/). The
// imported objects the sequences use are copied from `objects_from`'s objects/ (a dataset or
// model folder), so the folder opens anywhere.
void write_sequences(const std::string& dir, const std::vector<std::pair<data::SequenceInfo, data::HoiSequence>>& seqs,
                     const std::string& objects_from = "");

// A filmstrip picture (`png`, skipped when "") and an animated glTF (`glb`, skipped when "") of
// several sequences: one strip row per sequence.
// Imported objects come from `objects_from`'s objects/.
void write_views(const std::vector<data::HoiSequence>& seqs, const std::vector<std::string>& titles,
                 const std::string& png, const std::string& glb, int panels = 6, const std::string& objects_from = "");

struct EvalGenerateOptions {
  Task task = Task::kTextToHoi;     // which task answers each test sequence
  int samples = 1;                  // generations per test sequence (>= 2 for MultiModality; sampled)
  int batch = 16;                   // test sequences per generation batch
  int64_t max_sequences = 0;        // answer only the first N (0 = all)
  bool held_out_templates = false;  // prompts from the held-out fifth of the templates
  TaskOptions decode;               // decoding (sampling, beams, seed)
};

// Answers every test sequence of `test`: motion tasks write a generated dataset folder `out`
// (ids `<test id>`, or `<test id>__<k>` with several samples; text→HOI at the true length), hoi2t
// writes `out` as JSON lines {"id", "text"}. Returns a summary (sequences, invalid streams,
// seconds, length agreement).
nlohmann::json eval_generate(const HoiGpt& model, const TaskCorpus& test, const EvalGenerateOptions& options,
                             const std::string& out);

}  // namespace hoi::tasks
