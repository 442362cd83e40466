#include "hoi/tasks/corpus.h"

#include <ATen/ATen.h>
#include <nlohmann/json.hpp>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <map>

#include "hoi/core/error.h"
#include "hoi/core/files.h"
#include "hoi/core/hoi_tokens.h"
#include "hoi/core/parallel.h"
#include "hoi/core/progress.h"
#include "hoi/io/safetensors.h"
#include "hoi/tokenizer/tokenizer.h"

namespace hoi::tasks {

namespace fs = std::filesystem;

namespace {
constexpr const char* kFormat = "hoigpt-task-corpus-1";
const char* const kPieces[] = {"codes", "prefix", "head", "tail"};

torch::Tensor& piece(TaskSequence& s, int k) { return k == 0 ? s.codes : k == 1 ? s.prefix : k == 2 ? s.head : s.tail; }
const torch::Tensor& piece(const TaskSequence& s, int k) {
  return k == 0 ? s.codes : k == 1 ? s.prefix : k == 2 ? s.head : s.tail;
}
}  // namespace

int64_t prediction_windows(int64_t windows) {
  check(windows >= 2, "prediction needs at least 2 windows (8 frames), got " + std::to_string(windows));
  return std::clamp<int64_t>(std::llround(0.2 * static_cast<double>(windows)), 1, windows - 1);
}

std::pair<int64_t, int64_t> interpolation_windows(int64_t windows) {
  check(windows >= 3, "interpolation needs at least 3 windows (12 frames), got " + std::to_string(windows));
  const int64_t first = std::clamp<int64_t>(std::llround(0.25 * static_cast<double>(windows)), 1, windows - 2);
  const int64_t second = std::clamp<int64_t>(std::llround(0.75 * static_cast<double>(windows)), first + 1, windows - 1);
  return {first, second};
}

data::HoiSequence slice_frames(const data::HoiSequence& seq, int64_t from, int64_t to) {
  to = std::min(to, seq.n_frames());
  check(from >= 0 && from < to, "slice_frames: frames [" + std::to_string(from) + ", " + std::to_string(to) +
                                    ") of a sequence of " + std::to_string(seq.n_frames()) + " frames");
  data::HoiSequence out = seq;
  out.frames = seq.frames.narrow(0, from, to - from).clone();
  return out;
}

TaskSequence encode_task_sequence(const tokenizer::Tokenizer& tok, const data::SequenceInfo& info,
                                  const data::HoiSequence& seq) {
  const int64_t fpc = tok.frames_per_code();
  TaskSequence s;
  s.info = info;
  s.codes = tok.encode(seq);
  const int64_t W = s.windows();
  check(W >= 3, "sequence '" + info.id + "' has " + std::to_string(seq.n_frames()) +
                    " frames; the tasks need at least 3 windows (" + std::to_string(3 * fpc) + " frames)");
  s.prefix = tok.encode(slice_frames(seq, 0, prediction_windows(W) * fpc));
  const auto [first, second] = interpolation_windows(W);
  s.head = tok.encode(slice_frames(seq, 0, first * fpc));
  s.tail = tok.encode(slice_frames(seq, second * fpc, seq.n_frames()));
  check(s.tail.size(0) == W - second, "sequence '" + info.id + "': its end encoded alone gave " +
                                          std::to_string(s.tail.size(0)) + " windows, expected " +
                                          std::to_string(W - second));
  return s;
}

std::string tokenizer_digest(const std::string& tokenizer_dir) {
  uint64_t h = 1469598103934665603ull;
  for (const char* name : {"config.json", "model.safetensors"}) {
    const auto bytes = hoi::read_file((fs::path(tokenizer_dir) / name).string());
    for (unsigned char c : bytes) h = (h ^ c) * 1099511628211ull;
  }
  char buf[17];
  std::snprintf(buf, sizeof buf, "%016llx", static_cast<unsigned long long>(h));
  return buf;
}

TaskCorpus build_task_corpus(const tokenizer::Tokenizer& tok, const data::Dataset& dataset, const std::string& split,
                             const std::string& tokenizer_dir, int workers) {
  check(tok.num_streams() == kWindowStreams,
        "the LM corpus needs a tokenizer with hand and object streams (the "
        "decomposed or separate variant); " +
            tokenizer_dir + " has " + std::to_string(tok.num_streams()) + " stream(s)");
  auto infos = dataset.split(split);
  check(!infos.empty(), "dataset '" + dataset.dir() + "' has no sequences in split '" + split + "'");
  TaskCorpus c;
  c.tokenizer = tokenizer_dir;
  c.tokenizer_digest = tokenizer_digest(tokenizer_dir);
  c.hand_codes = tok.config().model.hand_codes;
  c.object_codes = tok.config().model.object_codes;
  c.frames_per_code = tok.frames_per_code();
  c.search_sweeps = tok.search().sweeps;
  c.sequences.resize(infos.size());
  Progress progress("corpus " + split, static_cast<int64_t>(infos.size()), "sequences");
  parallel_for_each(infos.size(), default_workers(workers), [&](size_t i) {
    c.sequences[i] = encode_task_sequence(tok, infos[i], dataset.load(infos[i].id));
    progress.advance(1);
  });
  return c;
}

void save_task_corpus(const std::string& dir, const std::string& split, const TaskCorpus& c) {
  check(!c.sequences.empty(), "save_task_corpus: the corpus of split '" + split + "' is empty");
  fs::create_directories(dir);
  std::map<std::string, torch::Tensor> t;
  std::string lines;
  for (int k = 0; k < 4; ++k) {
    std::vector<torch::Tensor> parts;
    std::vector<int64_t> offsets{0};
    for (const auto& s : c.sequences) {
      parts.push_back(piece(s, k).to(torch::kInt32));
      offsets.push_back(offsets.back() + piece(s, k).size(0));
    }
    t[std::string(kPieces[k])] = torch::cat(parts, 0).contiguous();
    t[std::string(kPieces[k]) + "_offsets"] = torch::tensor(offsets, torch::kLong);
  }
  for (const auto& s : c.sequences) lines += data::to_json(s.info).dump() + "\n";
  std::map<std::string, std::string> meta{{"format", kFormat},
                                          {"split", split},
                                          {"tokenizer", c.tokenizer},
                                          {"tokenizer_digest", c.tokenizer_digest},
                                          {"hand_codes", std::to_string(c.hand_codes)},
                                          {"object_codes", std::to_string(c.object_codes)},
                                          {"frames_per_code", std::to_string(c.frames_per_code)},
                                          {"search_sweeps", std::to_string(c.search_sweeps)}};
  io::save_safetensors((fs::path(dir) / (split + ".safetensors")).string(), t, meta);
  hoi::write_file_atomic((fs::path(dir) / (split + ".jsonl")).string(), lines);
}

TaskCorpus load_task_corpus(const std::string& dir, const std::string& split) {
  const auto tpath = (fs::path(dir) / (split + ".safetensors")).string();
  const auto jpath = (fs::path(dir) / (split + ".jsonl")).string();
  check(fs::exists(tpath) && fs::exists(jpath), "LM corpus '" + dir + "' has no split '" + split + "' (" + split +
                                                    ".safetensors and " + split +
                                                    ".jsonl); build it with `hoigpt corpus`");
  auto f = io::load_safetensors(tpath);
  const std::string fix = "; rebuild the corpus";
  check(f.meta("format", tpath, fix) == kFormat,
        tpath + ": not an LM corpus (format '" + f.meta("format", tpath) + "'); rebuild it with `hoigpt corpus`");
  TaskCorpus c;
  c.tokenizer = f.meta("tokenizer", tpath, fix);
  c.tokenizer_digest = f.meta("tokenizer_digest", tpath, fix);
  c.hand_codes = f.meta_int("hand_codes", tpath, fix);
  c.object_codes = f.meta_int("object_codes", tpath, fix);
  c.frames_per_code = f.meta_int("frames_per_code", tpath, fix);
  c.search_sweeps = static_cast<int>(f.meta_int("search_sweeps", tpath, fix));
  check(c.frames_per_code >= 1 && c.frames_per_code <= 64,
        tpath + ": frames_per_code " + std::to_string(c.frames_per_code) + " is implausible" + fix);
  for (auto& line : data::read_info_lines(jpath, {}, "; rebuild the corpus")) {
    TaskSequence s;
    s.info = std::move(line.info);
    c.sequences.push_back(std::move(s));
  }
  const int64_t n = static_cast<int64_t>(c.sequences.size());
  check(n > 0, jpath + " holds no sequences; rebuild the corpus");
  for (int k = 0; k < 4; ++k) {
    const std::string name = kPieces[k];
    const auto& ids = f.at(name, tpath);
    auto off = f.at(name + "_offsets", tpath).to(torch::kLong).contiguous();
    check(ids.dim() == 2 && ids.size(1) == kWindowStreams, tpath + ": '" + name + "' must be [windows, 3]");
    check(off.dim() == 1 && off.numel() == n + 1, tpath + ": '" + name + "_offsets' must hold " +
                                                      std::to_string(n + 1) + " entries (one more than the lines of " +
                                                      jpath + ")");
    auto oa = off.accessor<int64_t, 1>();
    check(oa[0] == 0 && oa[n] == ids.size(0), tpath + ": '" + name + "_offsets' do not cover '" + name + "'");
    // Every offset checked before any is used: one past the rows must not reach narrow().
    for (int64_t i = 0; i < n; ++i)
      check(oa[i + 1] > oa[i] && oa[i + 1] <= ids.size(0),
            tpath + ": sequence '" + c.sequences[i].info.id + "' has no '" + name + "' windows, or '" + name +
                "_offsets' run past them; rebuild the corpus");
    auto ids64 = ids.to(torch::kLong);
    for (int64_t i = 0; i < n; ++i) {
      auto s = ids64.narrow(0, oa[i], oa[i + 1] - oa[i]).clone();
      const bool in_range = s.min().item<int64_t>() >= 0 && s.narrow(1, 0, 2).max().item<int64_t>() < c.hand_codes &&
                            s.select(1, kObjectStream).max().item<int64_t>() < c.object_codes;
      check(in_range, tpath + ": sequence '" + c.sequences[i].info.id + "' holds a code outside the codebooks (" +
                          std::to_string(c.hand_codes) + " hand, " + std::to_string(c.object_codes) + " object)");
      piece(c.sequences[i], k) = s;
    }
  }
  for (const auto& s : c.sequences) {
    const int64_t W = s.windows();
    const bool ok = W >= 3 && s.info.n_frames <= W * c.frames_per_code &&
                    s.info.n_frames > (W - 1) * c.frames_per_code && s.prefix.size(0) == prediction_windows(W) &&
                    s.head.size(0) == interpolation_windows(W).first &&
                    s.tail.size(0) == W - interpolation_windows(W).second;
    check(ok, tpath + ": sequence '" + s.info.id + "': its windows disagree with its " +
                  std::to_string(s.info.n_frames) + " frames; rebuild the corpus");
  }
  return c;
}

}  // namespace hoi::tasks

namespace hoi::tasks {

std::string default_corpus_dir(const std::string& data_dir, const std::string& tokenizer_dir) {
  return (fs::path(data_dir) / "lm-corpus" / tokenizer_digest(tokenizer_dir)).string();
}

TaskCorpus cached_task_corpus(const std::string& dir, const std::string& split, const tokenizer::Tokenizer& tok,
                              const std::string& tokenizer_dir, const data::Dataset& dataset, int workers) {
  const auto digest = tokenizer_digest(tokenizer_dir);
  if (fs::exists(fs::path(dir) / (split + ".safetensors"))) {
    auto c = load_task_corpus(dir, split);
    // The same sequences: the manifest lines it was made from (ids, scripts, captions, lengths).
    const auto infos = dataset.split(split);
    bool same_data = c.sequences.size() == infos.size();
    for (size_t i = 0; same_data && i < infos.size(); ++i)
      same_data = data::to_json(c.sequences[i].info).dump() == data::to_json(infos[i]).dump();
    const bool same_tokenizer = c.tokenizer_digest == digest && c.search_sweeps == tok.search().sweeps;
    if (same_tokenizer && same_data) return c;
    std::cerr << "corpus " << dir << "/" << split << " was made "
              << (same_tokenizer ? "from other sequences than " + dataset.dir() + "'s"
                                 : std::string("by other tokenizer weights"))
              << "; rebuilding it\n";
  }
  auto c = build_task_corpus(tok, dataset, split, tokenizer_dir, workers);
  save_task_corpus(dir, split, c);
  return c;
}

}  // namespace hoi::tasks
