#include "hoi/tokenizer/bench.h"

#include <ATen/Parallel.h>
#include <torch/torch.h>
#include <nlohmann/json.hpp>

#include <chrono>
#include <iostream>
#include <memory>
#include <set>

#include "hoi/core/adamw.h"
#include "hoi/core/error.h"
#include "hoi/core/stopwatch.h"
#include "hoi/core/parallel.h"
#include "hoi/data/dataset.h"
#include "hoi/objects/library.h"
#include "hoi/tokenizer/tokenizer.h"
#include "hoi/tokenizer/trainer.h"

namespace hoi::tokenizer {
TrainStepSpeed time_training_step(const std::string& preset_name, int window, int batch, int steps, uint64_t seed,
                                  const SplitData& train) {
  check(steps > 0 && window >= 0 && batch >= 0, "tokenizer bench: steps must be positive, window and batch >= 0");
  auto cfg = preset(preset_name);
  if (batch > 0) cfg.train.batch = batch;
  if (window > 0) cfg.train.window = window;
  check(cfg.train.window % cfg.model.frames_per_code() == 0,
        "tokenizer bench: a window of " + std::to_string(cfg.train.window) + " frames is not a multiple of the " +
            std::to_string(cfg.model.frames_per_code()) + " frames of a code; give a multiple of it");
  cfg.train.seed = seed;
  cfg.train.steps = steps + 1;
  HoiVqVae model(cfg.model);
  auto [mean, std] = feature_statistics(train, model);
  model->set_normalization(mean, std);
  const auto points = object_point_table(train.objects, cfg.model.points);
  LossComputer losses(cfg, train.objects);
  AdamW adam(*model, kTokenizerAdamW);
  model->train();
  ConvolutionThreads conv_threads;  // as train_tokenizer runs its steps
  double total = 0;
  for (int s = 0; s <= steps; ++s) {  // step 0 warms up
    const auto t = std::chrono::steady_clock::now();
    training_step(model, adam, losses, cfg, train, points, s);
    if (s > 0) total += seconds_since(t);
  }
  TrainStepSpeed r;
  r.preset = preset_name;
  for (const auto& q : model->parameters()) r.parameters += q.numel();
  r.batch = cfg.train.batch;
  r.window = cfg.train.window;
  r.seconds_per_step = total / steps;
  r.frames_per_s = r.batch * r.window / r.seconds_per_step;
  std::cerr << "tokenizer bench: " << preset_name << " training step (batch " << r.batch << " x " << r.window
            << " frames, " << r.parameters << " parameters): " << r.seconds_per_step << " s\n";
  return r;
}

nlohmann::json TokenizerBenchResult::to_json() const {
  nlohmann::json j{{"data", data}, {"threads", threads}, {"train_step", nlohmann::json::array()}};
  for (const auto& t : train_step)
    j["train_step"].push_back({{"preset", t.preset},
                               {"parameters", t.parameters},
                               {"batch", t.batch},
                               {"window", t.window},
                               {"seconds_per_step", t.seconds_per_step},
                               {"frames_per_s", t.frames_per_s}});
  for (const auto& c : codec) {
    j[c.key] = {{"model", c.model},
                {"sequences", c.sequences},
                {"frames", c.frames},
                {"seconds", c.seconds},
                {"frames_per_s", c.frames_per_s},
                {"refine_steps", c.refine_steps},
                {"search_sweeps", c.search_sweeps}};
    if (c.search_decodes > 0) {
      j[c.key]["search_decodes"] = c.search_decodes;
      j[c.key]["search_decoded_frames"] = c.search_decoded_frames;
      j[c.key]["search_decode_seconds"] = c.search_decode_seconds;
      j[c.key]["search_measure_seconds"] = c.search_measure_seconds;
      j[c.key]["search_pose_seconds"] = c.search_pose_seconds;
      j[c.key]["search_volume_seconds"] = c.search_volume_seconds;
    }
  }
  return j;
}

TokenizerBenchResult run_tokenizer_bench(const TokenizerBenchOptions& o) {
  check(o.steps > 0 && o.sequences > 0 && o.paper_batch > 0,
        "tokenizer bench: --steps, --sequences and --paper-batch must be positive");
  objects::ObjectLibrary library(objects::dataset_library_options(o.data_dir));
  const std::set<std::string> names(library.names().begin(), library.names().end());
  auto ds = data::Dataset::open(o.data_dir, names);
  auto train = load_split(ds, "train", library);
  TokenizerBenchResult out;
  out.data = o.data_dir;
  out.threads = compute_threads();
  for (const auto& p : o.presets)
    out.train_step.push_back(time_training_step(p, 0, p == "paper" ? o.paper_batch : 0, o.steps, o.seed, train));

  // Encode + decode throughput of a model folder (or a freshly initialised small model).
  std::unique_ptr<Tokenizer> tok;
  if (!o.model_dir.empty()) {
    tok = std::make_unique<Tokenizer>(Tokenizer::load(o.model_dir));
  } else {
    auto cfg = preset("small");
    HoiVqVae m(cfg.model);
    auto [mean, std] = feature_statistics(train, m);
    m->set_normalization(mean, std);
    tok = std::make_unique<Tokenizer>(cfg, m);
  }
  auto infos = ds.split("test");
  if (infos.empty()) infos = ds.split("train");
  std::vector<data::HoiSequence> seqs;
  for (size_t i = 0; i < infos.size() && static_cast<int>(i) < o.sequences; ++i) seqs.push_back(ds.load(infos[i].id));
  // The network alone first (nearest codes, no refinement); then, for a folder that searches its
  // codes or refines its decodes, with the search, and with both.
  const int refine_steps = tok->refine_steps();
  const auto search = tok->search();
  tok->set_refinement(RefineOptions{});
  auto nearest = search;
  nearest.sweeps = 0;
  tok->set_search(nearest);
  auto time_codec = [&](const char* key, const std::string& what) {
    tok->reconstruct(seqs.front());  // warm-up
    CodecSpeed c;
    c.key = key;
    c.model = o.model_dir.empty() ? "small (random weights)" : o.model_dir;
    c.sequences = static_cast<int64_t>(seqs.size());
    const auto t = std::chrono::steady_clock::now();
    for (const auto& s : seqs) {
      SearchReport r;
      tok->decode(tok->encode(s, &r), s.object, s.n_frames(), s.origin, s.fps);
      c.frames += s.n_frames();
      c.search_decodes += r.decodes;
      c.search_decoded_frames += r.decoded_frames;
      c.search_decode_seconds += r.decode_seconds;
      c.search_measure_seconds += r.measure_seconds;
      c.search_pose_seconds += r.pose_seconds;
      c.search_volume_seconds += r.volume_seconds;
    }
    c.seconds = seconds_since(t);
    c.frames_per_s = c.frames / c.seconds;
    c.refine_steps = tok->refine_steps();
    c.search_sweeps = tok->search().sweeps;
    std::cerr << "tokenizer bench: " << what << " " << c.frames << " frames of " << c.sequences << " sequences in "
              << c.seconds << " s = " << c.frames_per_s << " frames/s\n";
    if (c.search_decodes > 0)
      std::cerr << "tokenizer bench:   the search: " << c.search_decodes << " candidate decodes ("
                << c.search_decoded_frames << " frames) in " << c.search_decode_seconds << " s, their measurement "
                << c.search_measure_seconds << " s (posing " << c.search_pose_seconds << " s, the volume's SDF queries "
                << c.search_volume_seconds << " s)\n";
    out.codec.push_back(c);
  };
  time_codec("codec", "encode+decode");
  const std::string searched =
      "code search (" + std::to_string(search.sweeps) + " sweep(s) of " + std::to_string(search.candidates) + ")";
  if (search.sweeps > 0) {
    tok->set_search(search);
    time_codec("codec_searched", "encode with " + searched + "+decode");
  }
  if (refine_steps > 0) {
    RefineOptions r;
    r.steps = refine_steps;
    tok->set_refinement(r);
    time_codec("codec_refined", std::string("encode") + (search.sweeps > 0 ? " with " + searched : "") +
                                    "+decode+refine (" + std::to_string(refine_steps) + " steps)");
  }
  return out;
}

}  // namespace hoi::tokenizer
