#include "hoi/tokenizer/corpus.h"

#include <torch/torch.h>

#include <filesystem>
#include <fstream>
#include <sstream>

#include "hoi/core/error.h"
#include "hoi/core/files.h"
#include "hoi/core/parallel.h"
#include "hoi/core/progress.h"
#include "hoi/io/safetensors.h"
#include "hoi/tokenizer/tokenizer.h"

namespace hoi::tokenizer {

namespace fs = std::filesystem;

TokenCorpus encode_dataset(const Tokenizer& tok, const data::Dataset& dataset, const std::string& split,
                           const std::string& tokenizer_dir, int workers) {
  TokenCorpus c;
  c.infos = split.empty() ? dataset.sequences() : dataset.split(split);
  if (c.infos.empty())
    throw Error("tokenizer encode: '" + dataset.dir() + "' has no sequences in split '" + split + "'");
  c.variant = to_string(tok.config().model.variant);
  c.tokenizer = tokenizer_dir;
  c.streams = tok.num_streams();
  c.frames_per_code = tok.frames_per_code();
  c.hand_codes = tok.config().model.hand_codes;
  c.object_codes = tok.config().model.object_codes;
  c.ids.resize(c.size());
  c.origins.resize(c.size());
  Progress progress("tokenizer encode", static_cast<int64_t>(c.size()), "sequences");
  parallel_for_each(c.size(), default_workers(workers), [&](size_t i) {
    auto seq = dataset.load(c.infos[i].id);
    c.ids[i] = tok.encode(seq);
    c.origins[i] = seq.origin.defined() ? seq.origin.to(torch::kFloat32) : torch::zeros({3});
    progress.advance(1);
  });
  return c;
}

void save_corpus(const std::string& dir, const TokenCorpus& c) {
  fs::create_directories(dir);
  std::vector<int64_t> offsets{0}, frames;
  for (size_t i = 0; i < c.size(); ++i) {
    offsets.push_back(offsets.back() + c.ids[i].size(0));
    frames.push_back(c.infos[i].n_frames);
  }
  std::map<std::string, torch::Tensor> t;
  t["ids"] = torch::cat(c.ids, 0).to(torch::kInt32).contiguous();
  t["offsets"] = torch::tensor(offsets, torch::kLong);
  t["n_frames"] = torch::tensor(frames, torch::kLong);
  t["origin"] = torch::stack(c.origins, 0).contiguous();
  std::map<std::string, std::string> meta{{"format", "hoigpt-tokens-1"},
                                          {"variant", c.variant},
                                          {"tokenizer", c.tokenizer},
                                          {"streams", std::to_string(c.streams)},
                                          {"frames_per_code", std::to_string(c.frames_per_code)},
                                          {"hand_codes", std::to_string(c.hand_codes)},
                                          {"object_codes", std::to_string(c.object_codes)}};
  io::save_safetensors((fs::path(dir) / "tokens.safetensors").string(), t, meta);
  std::string lines;
  for (size_t i = 0; i < c.size(); ++i) {
    auto j = data::to_json(c.infos[i]);
    j["windows"] = c.ids[i].size(0);
    if (c.streams == 3) j["tokens"] = hoi_text(c.ids[i]);
    lines += j.dump() + "\n";
  }
  hoi::write_file_atomic((fs::path(dir) / "tokens.jsonl").string(), lines);
}

TokenCorpus load_corpus(const std::string& dir) {
  const auto tpath = (fs::path(dir) / "tokens.safetensors").string();
  const auto jpath = (fs::path(dir) / "tokens.jsonl").string();
  if (!fs::exists(tpath) || !fs::exists(jpath))
    throw Error("token corpus '" + dir +
                "' needs tokens.safetensors and tokens.jsonl (write one with `hoigpt tokenizer encode`)");
  auto f = io::load_safetensors(tpath);
  if (f.meta("format", tpath) != "hoigpt-tokens-1")
    throw Error(tpath + ": not a hoigpt token corpus (format " + f.meta("format", tpath) + ")");
  TokenCorpus c;
  c.variant = f.meta("variant", tpath);
  c.tokenizer = f.meta("tokenizer", tpath);
  c.streams = f.meta_int("streams", tpath);
  c.frames_per_code = f.meta_int("frames_per_code", tpath);
  c.hand_codes = f.meta_int("hand_codes", tpath);
  c.object_codes = f.meta_int("object_codes", tpath);
  if (c.frames_per_code < 1 || c.frames_per_code > 64 || c.streams < 1 || c.streams > 3)
    throw Error(tpath + ": frames_per_code " + std::to_string(c.frames_per_code) + " or streams " +
                std::to_string(c.streams) + " is implausible; rebuild the corpus");
  const auto& ids = f.at("ids", tpath);
  const auto& offsets = f.at("offsets", tpath);
  const auto& frames = f.at("n_frames", tpath);
  const auto& origin = f.at("origin", tpath);
  const int64_t n = frames.numel();
  if (ids.dim() != 2 || ids.size(1) != c.streams || offsets.numel() != n + 1 ||
      origin.sizes() != c10::IntArrayRef{n, 3})
    throw Error(tpath + ": tensor shapes disagree (ids [windows, streams], offsets [n+1], n_frames [n], origin [n,3])");
  auto off = offsets.to(torch::kLong);
  auto oa = off.accessor<int64_t, 1>();
  if (oa[0] != 0 || oa[n] != ids.size(0)) throw Error(tpath + ": offsets do not cover the ids");
  auto ids64 = ids.to(torch::kLong);
  if (ids64.numel() > 0 && ids64.min().item<int64_t>() < 0) throw Error(tpath + ": negative code id");
  for (auto& line : data::read_info_lines(jpath, {"tokens", "windows"})) c.infos.push_back(std::move(line.info));
  if (static_cast<int64_t>(c.infos.size()) != n)
    throw Error(jpath + ": " + std::to_string(c.infos.size()) + " lines, but tokens.safetensors holds " +
                std::to_string(n) + " sequences");
  auto fa = frames.to(torch::kLong);
  // Every offset checked before any is used: one past the ids must not reach narrow().
  for (int64_t i = 0; i < n; ++i)
    if (oa[i + 1] <= oa[i] || oa[i + 1] > ids.size(0))
      throw Error(tpath + ": sequence " + std::to_string(i) + " has no windows, or the offsets run past the ids");
  for (int64_t i = 0; i < n; ++i) {
    if (fa[i].item<int64_t>() > (oa[i + 1] - oa[i]) * c.frames_per_code || fa[i].item<int64_t>() != c.infos[i].n_frames)
      throw Error(tpath + ": sequence '" + c.infos[i].id +
                  "' has a frame count that its windows or its line disagree with");
    auto s = ids64.narrow(0, oa[i], oa[i + 1] - oa[i]).clone();
    for (int64_t k = 0; k < c.streams; ++k) {
      const int64_t limit = (c.streams == 3 && k == 2) ? c.object_codes : c.hand_codes;
      if (s.select(1, k).max().item<int64_t>() >= limit)
        throw Error(tpath + ": sequence '" + c.infos[i].id + "' holds a code id beyond its codebook of " +
                    std::to_string(limit));
    }
    c.ids.push_back(s);
    c.origins.push_back(origin[i].clone());
  }
  return c;
}

void decode_corpus(const Tokenizer& tok, const TokenCorpus& c, const std::string& out_dir, int workers) {
  check(c.streams == tok.num_streams() && c.hand_codes == tok.config().model.hand_codes &&
            c.object_codes == tok.config().model.object_codes && c.frames_per_code == tok.frames_per_code(),
        "tokenizer decode: the corpus was made by a tokenizer of other sizes (" + c.variant + ", " +
            std::to_string(c.hand_codes) + "/" + std::to_string(c.object_codes) + " codes); decode with that one (" +
            c.tokenizer + ")");
  data::DatasetWriter writer(out_dir);
  Progress progress("tokenizer decode", static_cast<int64_t>(c.size()), "sequences");
  parallel_for_each(c.size(), default_workers(workers), [&](size_t i) {
    const auto& info = c.infos[i];
    auto seq = tok.decode(c.ids[i], info.object, info.n_frames, c.origins[i], info.fps);
    writer.add(info, seq, static_cast<int64_t>(i));
    progress.advance(1);
  });
  writer.finish();
}

}  // namespace hoi::tokenizer
