// `hoigpt tokenizer encode | decode | eval | bench`.
#include <CLI/CLI.hpp>

#include <ATen/Parallel.h>
#include <torch/torch.h>

#include <chrono>
#include <cstdio>
#include <iostream>
#include <optional>
#include <random>

#include "apps/cli.h"
#include "apps/cmd_tokenizer.h"
#include "hoi/core/error.h"
#include "hoi/eval/evaluator.h"
#include "hoi/eval/metrics.h"
#include "hoi/objects/library.h"
#include "hoi/tokenizer/corpus.h"
#include "hoi/tokenizer/evaluate.h"
#include "hoi/tokenizer/tokenizer.h"
#include "hoi/tokenizer/trainer.h"

namespace hoi::cli {
namespace {

std::set<std::string> library_names() {
  objects::ObjectLibrary lib;
  return {lib.names().begin(), lib.names().end()};
}

// The value of --refine / --search when the flag is not given: the model folder's setting holds.
constexpr int kFolderDefault = -1000000;

struct CodecArgs {
  std::string ckpt, data, out, split, tokens;
  int workers = 0, refine = kFolderDefault, search = kFolderDefault;
};

// --search N: analysis-by-synthesis code search of N sweeps (tokenizer/search.h); without the
// flag the model folder's encode.search_sweeps holds.
void set_search(tokenizer::Tokenizer& tok, int sweeps) {
  if (sweeps == kFolderDefault) return;
  check(sweeps >= 0, "--search takes a number of sweeps, 0 (nearest codes) or more; got " + std::to_string(sweeps));
  auto o = tok.search();
  o.sweeps = sweeps;
  tok.set_search(o);
}

// --refine N: decode-time penetration refinement of N steps (tokenizer/refine.h); without the
// flag the model folder's decode.refine_steps holds.
void set_refine(tokenizer::Tokenizer& tok, int steps) {
  if (steps == kFolderDefault) return;
  check(steps >= 0, "--refine takes a number of steps, 0 (off) or more; got " + std::to_string(steps));
  tokenizer::RefineOptions o;
  o.steps = steps;
  tok.set_refinement(o);
}

int run_encode(const CodecArgs& a) {
  auto tok = tokenizer::Tokenizer::load(a.ckpt);
  set_search(tok, a.search);
  auto ds = data::Dataset::open(a.data, library_names());
  auto corpus = tokenizer::encode_dataset(tok, ds, a.split, a.ckpt, a.workers);
  tokenizer::save_corpus(a.out, corpus);
  int64_t windows = 0;
  for (const auto& ids : corpus.ids) windows += ids.size(0);
  std::cout << "tokenizer encode: " << corpus.size() << " sequences, " << windows << " windows ("
            << windows * corpus.streams << " tokens) -> " << a.out << "/tokens.safetensors, tokens.jsonl\n";
  return 0;
}

int run_decode(const CodecArgs& a) {
  auto tok = tokenizer::Tokenizer::load(a.ckpt);
  set_refine(tok, a.refine);
  auto corpus = tokenizer::load_corpus(a.tokens);
  tokenizer::decode_corpus(tok, corpus, a.out, a.workers);
  std::cout << "tokenizer decode: " << corpus.size() << " sequences -> dataset " << a.out << "\n";
  return 0;
}

struct EvalArgs {
  std::string ckpt, data, split = "test", evaluator;
  int max_sequences = 0, iv_frames = tokenizer::ReconEvalOptions{}.iv_frames, workers = 0, refine = kFolderDefault, search = kFolderDefault;
  bool json = false;
};

// Reconstruction FID and Diversity read through the text-HOI evaluator (Table 3's columns): the
// split's sequences and their reconstructions (those evaluate_reconstruction decoded, in split
// order) embedded whole.
nlohmann::json evaluator_measures(const eval::Evaluator& ev, const std::vector<data::HoiSequence>& recon,
                                  const data::Dataset& ds, const EvalArgs& a) {
  auto infos = ds.split(a.split);
  if (a.max_sequences > 0 && static_cast<int>(infos.size()) > a.max_sequences) infos.resize(a.max_sequences);
  check(infos.size() >= 2, "tokenizer eval --evaluator: FID needs at least 2 sequences in split '" + a.split + "'");
  check(recon.size() == infos.size(), "tokenizer eval --evaluator: " + std::to_string(recon.size()) +
                                          " reconstructions for " + std::to_string(infos.size()) + " sequences");
  std::vector<torch::Tensor> truth, frames;
  for (size_t i = 0; i < infos.size(); ++i) {
    truth.push_back(ds.load(infos[i].id).frames);
    frames.push_back(recon[i].frames);
  }
  auto et = ev.embed_motions(truth), er = ev.embed_motions(frames);
  const int pairs = std::min<int>(300, static_cast<int>(infos.size()));
  return {{"path", a.evaluator}, {"sequences", infos.size()}, {"fid", eval::fid(et, er)},
          {"diversity_recon", eval::diversity(er, pairs, 0)}, {"diversity_truth", eval::diversity(et, pairs, 0)}};
}

int run_eval(const EvalArgs& a) {
  auto tok = tokenizer::Tokenizer::load(a.ckpt);
  set_refine(tok, a.refine);
  set_search(tok, a.search);
  auto ds = data::Dataset::open(a.data, library_names());
  tokenizer::ReconEvalOptions o;
  o.split = a.split;
  o.max_sequences = a.max_sequences;
  o.iv_frames = a.iv_frames;
  o.workers = a.workers;
  // The evaluator is loaded first, so a bad folder is reported before the long pass.
  std::optional<eval::Evaluator> ev;
  if (!a.evaluator.empty()) ev.emplace(eval::Evaluator::load(a.evaluator));
  std::vector<data::HoiSequence> recon;
  auto j = tokenizer::evaluate_reconstruction(tok, ds, o, ev ? &recon : nullptr).to_json();
  if (ev) j["evaluator"] = evaluator_measures(*ev, recon, ds, a);
  j["tokenizer"] = a.ckpt;
  j["variant"] = to_string(tok.config().model.variant);
  j["refine_steps"] = tok.refine_steps();
  j["search_sweeps"] = tok.search().sweeps;
  j["search_candidates"] = tok.search().candidates;
  j["search_penetration"] = tok.search().penetration_weight;
  if (a.json) {
    std::cout << j.dump(2) << "\n";
    return 0;
  }
  // Shortest form that keeps 6 significant digits ("3", "18.1696"), "-" for a missing value.
  auto num = [](const nlohmann::json& v) {
    if (v.is_null()) return std::string("-");
    char buf[32];
    std::snprintf(buf, sizeof buf, "%.6g", v.get<double>());
    return std::string(buf);
  };
  const int rs = tok.refine_steps();
  std::cout << "tokenizer " << a.ckpt << " (" << j["variant"].get<std::string>() << ", "
            << (tok.search().sweeps > 0 ? "code search " + std::to_string(tok.search().sweeps) + " sweep(s) of " +
                                              std::to_string(tok.search().candidates) + " candidates" +
                                              (tok.search().penetration_weight > 0
                                                   ? " with penetration weight " + num(tok.search().penetration_weight)
                                                   : std::string()) +
                                              ", "
                                        : std::string("nearest codes, "))
            << (rs > 0 ? "decodes refined, " + std::to_string(rs) + " steps" : std::string("no refinement")) << ") on "
            << j["sequences"] << " " << a.split << " sequences, " << j["frames"] << " frames\n"
            << "  hand MPJPE            " << num(j["hand_mpjpe_mm"]) << " mm (root-relative "
            << num(j["hand_mpjpe_root_relative_mm"]) << " mm)\n"
            << "  hand translation      " << num(j["hand_translation_mm"]) << " mm\n"
            << "  object translation    " << num(j["object_translation_mm"]) << " mm\n"
            << "  object rotation       " << num(j["object_rotation_deg"]) << " deg\n"
            << "  articulation          " << num(j["articulation_deg"]) << " deg\n"
            << "  penetration depth     recon " << num(j["penetration_depth_mm"]["recon"]["mean"]) << " mm (max "
            << num(j["penetration_depth_mm"]["recon"]["max"]) << "), truth " << num(j["penetration_depth_mm"]["truth"]["mean"])
            << " mm (max " << num(j["penetration_depth_mm"]["truth"]["max"]) << ")\n"
            << "  interpenetration vol  recon " << num(j["interpenetration_cm3"]["recon"]) << " cm3, truth "
            << num(j["interpenetration_cm3"]["truth"]) << " cm3 over " << j["interpenetration_cm3"]["frames"] << " hand-frames\n"
            << "  contact agreement     " << num(j["contact_agreement"]) << "\n";
  if (j.contains("evaluator"))
    std::cout << "  evaluator FID         " << num(j["evaluator"]["fid"]) << ", diversity recon "
              << num(j["evaluator"]["diversity_recon"]) << " / truth " << num(j["evaluator"]["diversity_truth"]) << "\n";
  for (const auto& b : j["codebooks"])
    std::cout << "  codebook " << b["name"].get<std::string>() << ": " << b["used"] << "/" << b["codes"] << " used, perplexity "
              << num(b["perplexity"]) << "\n";
  return 0;
}

struct BenchArgs {
  std::string data, ckpt;
  std::vector<std::string> presets{"small", "paper"};
  int steps = 3, sequences = 64, paper_batch = 32;
  bool json = false;
};

double seconds_since(std::chrono::steady_clock::time_point t) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - t).count();
}

int run_bench(const BenchArgs& a, const GlobalOptions& g) {
  objects::ObjectLibrary library;
  auto ds = data::Dataset::open(a.data, library_names());
  auto train = tokenizer::load_split(ds, "train", library);
  nlohmann::json out{{"data", a.data}, {"threads", at::get_num_threads()}, {"train_step", nlohmann::json::array()}};
  for (const auto& p : a.presets) {
    auto cfg = tokenizer::preset(p);
    if (p == "paper") cfg.train.batch = a.paper_batch;
    tokenizer::HoiVqVae model(cfg.model);
    auto [mean, std] = tokenizer::feature_statistics(train, model);
    model->set_normalization(mean, std);
    auto all = tokenizer::object_point_table(train.objects, cfg.model.points);
    tokenizer::LossComputer losses(cfg, train.objects);
    AdamW adam(*model, tokenizer::kTokenizerAdamW);
    model->train();
    std::mt19937_64 rng(g.seed);
    double total = 0;
    for (int s = 0; s <= a.steps; ++s) {  // step 0 warms up
      auto b = tokenizer::sample_batch(train, cfg.train.batch, cfg.train.window, rng, cfg.train.objects_per_batch);
      auto t = std::chrono::steady_clock::now();
      tokenizer::StepStats st;
      auto loss = losses.compute(model, b, tokenizer::batch_points(all, b), true, st);
      tokenizer::optimizer_step(model, adam, loss, cfg.train.clip, 1e-4, 0.0);
      if (s > 0) total += seconds_since(t);
    }
    int64_t params = 0;
    for (const auto& q : model->parameters()) params += q.numel();
    const double per = total / a.steps;
    out["train_step"].push_back({{"preset", p}, {"parameters", params}, {"batch", cfg.train.batch}, {"window", cfg.train.window},
                                 {"seconds_per_step", per}, {"frames_per_s", cfg.train.batch * cfg.train.window / per}});
    std::cerr << "tokenizer bench: " << p << " training step (batch " << cfg.train.batch << " x " << cfg.train.window
              << " frames, " << params << " parameters): " << per << " s\n";
  }
  // Encode + decode throughput of a model folder (or a freshly initialised small model).
  std::unique_ptr<tokenizer::Tokenizer> tok;
  if (!a.ckpt.empty()) {
    tok = std::make_unique<tokenizer::Tokenizer>(tokenizer::Tokenizer::load(a.ckpt));
  } else {
    auto cfg = tokenizer::preset("small");
    tokenizer::HoiVqVae m(cfg.model);
    auto [mean, std] = tokenizer::feature_statistics(train, m);
    m->set_normalization(mean, std);
    tok = std::make_unique<tokenizer::Tokenizer>(cfg, m);
  }
  auto infos = ds.split("test");
  if (infos.empty()) infos = ds.split("train");
  std::vector<data::HoiSequence> seqs;
  for (size_t i = 0; i < infos.size() && static_cast<int>(i) < a.sequences; ++i) seqs.push_back(ds.load(infos[i].id));
  // The network alone first (nearest codes, no refinement); then, for a folder that searches its
  // codes or refines its decodes, with the search, and with both.
  const int refine_steps = tok->refine_steps();
  const auto search = tok->search();
  tok->set_refinement(tokenizer::RefineOptions{});
  auto nearest = search;
  nearest.sweeps = 0;
  tok->set_search(nearest);
  auto time_codec = [&](const char* key, const std::string& what) {
    tok->reconstruct(seqs.front());  // warm-up
    int64_t frames = 0;
    auto t = std::chrono::steady_clock::now();
    for (const auto& s : seqs) {
      tok->reconstruct(s);
      frames += s.n_frames();
    }
    const double secs = seconds_since(t);
    out[key] = {{"model", a.ckpt.empty() ? "small (random weights)" : a.ckpt}, {"sequences", seqs.size()}, {"frames", frames},
                {"seconds", secs}, {"frames_per_s", frames / secs}, {"refine_steps", tok->refine_steps()},
                {"search_sweeps", tok->search().sweeps}};
    std::cerr << "tokenizer bench: " << what << " " << frames << " frames of " << seqs.size() << " sequences in " << secs
              << " s = " << frames / secs << " frames/s\n";
  };
  time_codec("codec", "encode+decode");
  const std::string searched = "code search (" + std::to_string(search.sweeps) + " sweep(s) of " +
                               std::to_string(search.candidates) + ")";
  if (search.sweeps > 0) {
    tok->set_search(search);
    time_codec("codec_searched", "encode with " + searched + "+decode");
  }
  if (refine_steps > 0) {
    tokenizer::RefineOptions r;
    r.steps = refine_steps;
    tok->set_refinement(r);
    time_codec("codec_refined", std::string("encode") + (search.sweeps > 0 ? " with " + searched : "") +
                                    "+decode+refine (" + std::to_string(refine_steps) + " steps)");
  }
  std::cout << (a.json ? out.dump(2) : out.dump()) << "\n";
  return 0;
}

}  // namespace

void register_tokenizer_tools(CLI::App& tok, GlobalOptions& g) {
  auto ea = std::make_shared<CodecArgs>();
  auto* enc = tok.add_subcommand("encode", "turn a dataset into a token corpus (ids + the <hoi> text form)");
  enc->add_option("--ckpt", ea->ckpt, "model folder")->required();
  enc->add_option("--data", ea->data, "dataset folder")->required();
  enc->add_option("--out", ea->out, "corpus folder to write (tokens.safetensors, tokens.jsonl)")->required();
  enc->add_option("--split", ea->split, "only this split (train, val, test; default all)");
  enc->add_option("--workers", ea->workers, "threads (0 = all cores)");
  enc->add_option("--search", ea->search, "code search: N sweeps choosing each token by its decoded error (0 = nearest codes; default: the model folder's encode.search_sweeps)");
  enc->callback([ea, &g] { g.action = [ea] { return run_encode(*ea); }; });

  auto da = std::make_shared<CodecArgs>();
  auto* dec = tok.add_subcommand("decode", "turn a token corpus back into a dataset folder");
  dec->add_option("--ckpt", da->ckpt, "model folder")->required();
  dec->add_option("--tokens", da->tokens, "corpus folder (tokenizer encode)")->required();
  dec->add_option("--out", da->out, "dataset folder to write")->required();
  dec->add_option("--workers", da->workers, "threads (0 = all cores)");
  dec->add_option("--refine", da->refine, "decode-time penetration refinement: N gradient steps (0 = off; default: the model folder's decode.refine_steps)");
  dec->callback([da, &g] { g.action = [da] { return run_decode(*da); }; });

  auto va = std::make_shared<EvalArgs>();
  auto* ev = tok.add_subcommand("eval", "reconstruction quality on a split: MPJPE, object errors, penetration, codebooks");
  ev->add_option("--ckpt", va->ckpt, "model folder")->required();
  ev->add_option("--data", va->data, "dataset folder")->required();
  ev->add_option("--split", va->split, "split to evaluate");
  ev->add_option("--max-sequences", va->max_sequences, "evaluate only the first N sequences (0 = all)");
  ev->add_option("--iv-frames", va->iv_frames, "hand-frames whose interpenetration volume is measured");
  ev->add_option("--workers", va->workers, "threads (0 = all cores)");
  ev->add_option("--refine", va->refine, "decode with N steps of penetration refinement (0 = off; default: the model folder's decode.refine_steps)");
  ev->add_option("--search", va->search, "encode with N sweeps of code search (0 = nearest codes; default: the model folder's encode.search_sweeps)");
  ev->add_option("--evaluator", va->evaluator, "text-HOI evaluator folder (e.g. models/evaluator-small): adds reconstruction FID and Diversity");
  ev->add_flag("--json", va->json, "print JSON");
  ev->callback([va, &g] { g.action = [va] { return run_eval(*va); }; });

  auto ba = std::make_shared<BenchArgs>();
  auto* be = tok.add_subcommand("bench", "time a training step (small, paper) and encode+decode throughput");
  be->add_option("--data", ba->data, "dataset folder to draw windows from")->required();
  be->add_option("--ckpt", ba->ckpt, "model folder for the codec timing (default: a random small model)");
  be->add_option("--presets", ba->presets, "presets whose training step is timed");
  be->add_option("--steps", ba->steps, "timed steps per preset");
  be->add_option("--sequences", ba->sequences, "sequences encoded and decoded");
  be->add_option("--paper-batch", ba->paper_batch, "batch of the paper-size step (the paper trains at 256 on GPUs)");
  be->add_flag("--json", ba->json, "pretty-print the JSON");
  be->callback([ba, &g] { g.action = [ba, &g] { return run_bench(*ba, g); }; });
}

}  // namespace hoi::cli
