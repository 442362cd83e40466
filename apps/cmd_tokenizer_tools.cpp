// `hoigpt tokenizer encode | decode | eval | bench`.
#include <CLI/CLI.hpp>

#include <ATen/Parallel.h>
#include <torch/torch.h>

#include <cstdio>
#include <iostream>
#include <optional>

#include "apps/cli.h"
#include "apps/cmd_tokenizer.h"
#include "hoi/core/error.h"
#include "hoi/eval/evaluator.h"
#include "hoi/eval/metrics.h"
#include "hoi/objects/library.h"
#include "hoi/tokenizer/bench.h"
#include "hoi/tokenizer/corpus.h"
#include "hoi/tokenizer/evaluate.h"
#include "hoi/tokenizer/same_work.h"
#include "hoi/tokenizer/tokenizer.h"

namespace hoi::cli {
namespace {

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
  tok.use_objects_of(a.data);
  auto ds = data::Dataset::open(a.data, objects::dataset_object_names(a.data));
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
  int max_sequences = 0, iv_frames = tokenizer::ReconEvalOptions{}.iv_frames, workers = 0, refine = kFolderDefault,
      search = kFolderDefault;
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
  return {{"path", a.evaluator},
          {"sequences", infos.size()},
          {"fid", eval::fid(et, er)},
          {"diversity_recon", eval::diversity(er, pairs, 0)},
          {"diversity_truth", eval::diversity(et, pairs, 0)}};
}

int run_eval(const EvalArgs& a) {
  auto tok = tokenizer::Tokenizer::load(a.ckpt);
  set_refine(tok, a.refine);
  set_search(tok, a.search);
  tok.use_objects_of(a.data);
  auto ds = data::Dataset::open(a.data, objects::dataset_object_names(a.data));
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
            << num(j["penetration_depth_mm"]["recon"]["max"]) << "), truth "
            << num(j["penetration_depth_mm"]["truth"]["mean"]) << " mm (max "
            << num(j["penetration_depth_mm"]["truth"]["max"]) << ")\n"
            << "  interpenetration vol  recon " << num(j["interpenetration_cm3"]["recon"]) << " cm3, truth "
            << num(j["interpenetration_cm3"]["truth"]) << " cm3 over " << j["interpenetration_cm3"]["frames"]
            << " hand-frames\n"
            << "  contact agreement     " << num(j["contact_agreement"]) << "\n";
  if (j.contains("evaluator"))
    std::cout << "  evaluator FID         " << num(j["evaluator"]["fid"]) << ", diversity recon "
              << num(j["evaluator"]["diversity_recon"]) << " / truth " << num(j["evaluator"]["diversity_truth"])
              << "\n";
  for (const auto& b : j["codebooks"])
    std::cout << "  codebook " << b["name"].get<std::string>() << ": " << b["used"] << "/" << b["codes"]
              << " used, perplexity " << num(b["perplexity"]) << "\n";
  return 0;
}

struct BenchArgs {
  tokenizer::TokenizerBenchOptions options;
  bool same_work = false;
  tokenizer::SameWorkOptions same;
  bool json = false;
};

int run_bench(BenchArgs a, const GlobalOptions& g) {
  nlohmann::json r;
  if (a.same_work) {
    a.same.seed = g.seed;
    a.same.steps = a.options.steps;
    r = tokenizer::run_same_work_bench(a.same).to_json();
  } else {
    if (a.options.data_dir.empty())
      throw Error(
          "tokenizer bench: --data DIR is required (the windows and sequences come from it); only --same-work "
          "runs without one");
    a.options.seed = g.seed;
    r = tokenizer::run_tokenizer_bench(a.options).to_json();
  }
  std::cout << (a.json ? r.dump(2) : r.dump()) << "\n";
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
  enc->add_option("--search", ea->search,
                  "code search: N sweeps choosing each token by its decoded error (0 = nearest codes; default: the "
                  "model folder's encode.search_sweeps)");
  enc->callback([ea, &g] { g.action = [ea] { return run_encode(*ea); }; });

  auto da = std::make_shared<CodecArgs>();
  auto* dec = tok.add_subcommand("decode", "turn a token corpus back into a dataset folder");
  dec->add_option("--ckpt", da->ckpt, "model folder")->required();
  dec->add_option("--tokens", da->tokens, "corpus folder (tokenizer encode)")->required();
  dec->add_option("--out", da->out, "dataset folder to write")->required();
  dec->add_option("--workers", da->workers, "threads (0 = all cores)");
  dec->add_option("--refine", da->refine,
                  "decode-time penetration refinement: N gradient steps (0 = off; default: the model folder's "
                  "decode.refine_steps)");
  dec->callback([da, &g] { g.action = [da] { return run_decode(*da); }; });

  auto va = std::make_shared<EvalArgs>();
  auto* ev =
      tok.add_subcommand("eval", "reconstruction quality on a split: MPJPE, object errors, penetration, codebooks");
  ev->add_option("--ckpt", va->ckpt, "model folder")->required();
  ev->add_option("--data", va->data, "dataset folder")->required();
  ev->add_option("--split", va->split, "split to evaluate");
  ev->add_option("--max-sequences", va->max_sequences, "evaluate only the first N sequences (0 = all)")
      ->check(CLI::Range(0, 100000000));
  ev->add_option("--iv-frames", va->iv_frames, "hand-frames whose interpenetration volume is measured");
  ev->add_option("--workers", va->workers, "threads (0 = all cores)");
  ev->add_option(
      "--refine", va->refine,
      "decode with N steps of penetration refinement (0 = off; default: the model folder's decode.refine_steps)");
  ev->add_option(
      "--search", va->search,
      "encode with N sweeps of code search (0 = nearest codes; default: the model folder's encode.search_sweeps)");
  ev->add_option("--evaluator", va->evaluator,
                 "text-HOI evaluator folder (e.g. models/evaluator-small): adds reconstruction FID and Diversity");
  ev->add_flag("--json", va->json, "print JSON");
  ev->callback([va, &g] { g.action = [va] { return run_eval(*va); }; });

  auto ba = std::make_shared<BenchArgs>();
  auto* be = tok.add_subcommand("bench", "time a training step (small, paper) and encode+decode throughput");
  be->add_option("--data", ba->options.data_dir, "dataset folder to draw windows from (not with --same-work)");
  be->add_option("--ckpt", ba->options.model_dir, "model folder for the codec timing (default: a random small model)");
  be->add_option("--presets", ba->options.presets, "presets whose training step is timed")->capture_default_str();
  be->add_option("--steps", ba->options.steps, "timed steps per preset")->capture_default_str();
  be->add_option("--sequences", ba->options.sequences, "sequences encoded and decoded")->capture_default_str();
  be->add_option("--paper-batch", ba->options.paper_batch,
                 "batch of the paper-size step (the paper trains at 256 on GPUs)")
      ->capture_default_str();
  be->add_flag("--same-work", ba->same_work,
               "time the official HOIGPT tokenizer's step and encode+decode, rebuilt from this project's layers, "
               "on random features (bench/hoi_tokenizer_torch.py times the PyTorch original)");
  be->add_option("--widths", ba->same.widths, "--same-work: conv and code widths, comma-separated")
      ->delimiter(',')
      ->capture_default_str();
  be->add_option("--batch", ba->same.batch, "--same-work: windows per training step")->capture_default_str();
  be->add_option("--window", ba->same.window, "--same-work: frames per window")->capture_default_str();
  be->add_option("--forward-batch", ba->same.forward_batch, "--same-work: windows per encode+decode call")
      ->capture_default_str();
  be->add_flag("--json", ba->json, "pretty-print the JSON");
  be->callback([ba, &g] { g.action = [ba, &g] { return run_bench(*ba, g); }; });
}

}  // namespace hoi::cli
