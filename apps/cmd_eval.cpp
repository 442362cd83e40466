// `hoigpt eval …`: the text–HOI evaluator every §4.3 metric is read through — train it, and
// write a split's text and motion embeddings for the metrics. Flags map onto hoi/eval/*.h.
#include <CLI/CLI.hpp>

#include <filesystem>
#include <iostream>

#include "apps/cli.h"
#include "hoi/eval/evaluator.h"
#include "hoi/eval/evaluator_train.h"
#include "hoi/eval/protocol.h"
#include "hoi/io/safetensors.h"
#include "hoi/objects/library.h"

namespace hoi::cli {
namespace {

struct TrainArgs {
  std::string data, out;
  eval::EvaluatorTrainConfig train;
  int workers = 0, stop_after = 0;
  bool resume = false;
};

int run_train(TrainArgs a, const GlobalOptions& g) {
  a.train.seed = g.seed;
  eval::EvaluatorTrainOptions o;
  o.data_dir = a.data;
  o.out_dir = a.out;
  o.resume = a.resume;
  o.workers = a.workers;
  o.stop_after = a.stop_after;
  auto r = eval::train_evaluator(eval::EvaluatorConfig{}, a.train, o);
  const auto& v = r.validation;
  std::cout << "eval train-evaluator: " << r.steps << " steps, last loss " << r.last_loss << "; " << r.split;
  if (v.batches > 0)
    std::cout << " R-Precision top-1 " << v.top[0] << " top-2 " << v.top[1] << " top-3 " << v.top[2] << ", MM-Dist " << v.mm_dist;
  else
    std::cout << " R-Precision not scored (fewer than 32 sequences)";
  std::cout << "; evaluator folder " << a.out << "\n";
  return 0;
}

struct EmbedArgs {
  std::string ckpt, data, split = "test", out;
  int workers = 0;
};

int run_embed(const EmbedArgs& a) {
  auto ev = eval::Evaluator::load(a.ckpt);
  objects::ObjectLibrary library;
  auto dataset = data::Dataset::open(a.data, std::set<std::string>(library.names().begin(), library.names().end()));
  auto e = eval::embed_split(ev, dataset, a.split, a.workers);
  eval::save_split_embeddings(a.out, e, {{"evaluator", a.ckpt}, {"data", a.data}, {"split", a.split}});
  std::cout << "eval embed: " << e.motion.size(0) << " motions and " << e.text.size(0) << " captions of '" << a.split
            << "' embedded in " << ev.dim() << " dimensions; " << a.out << "\n";
  return 0;
}

data::Dataset open_dataset(const std::string& dir) {
  objects::ObjectLibrary library;
  return data::Dataset::open(dir, std::set<std::string>(library.names().begin(), library.names().end()));
}

struct ProtocolArgs {
  std::string data, generated, evaluator = "models/evaluator-small", name = "generated", markdown;
  eval::MotionProtocolOptions options;
  bool json = false;
};

// Prints the result (JSON or the Markdown row) and appends the row to --markdown when given.
int report(const ProtocolArgs& a, const nlohmann::json& j, const std::string& table) {
  if (!a.markdown.empty()) {
    std::string old = std::filesystem::exists(a.markdown) ? io::read_file(a.markdown) : "";
    io::write_file_atomic(a.markdown, old.empty() ? table : old + table.substr(table.find('\n', table.find('\n') + 1) + 1));
  }
  std::cout << (a.json ? j.dump(2) + "\n" : table);
  return 0;
}

int run_motion(ProtocolArgs a, const GlobalOptions& g) {
  a.options.seed = g.seed;
  auto ev = eval::Evaluator::load(a.evaluator);
  auto j = eval::evaluate_motion(ev, open_dataset(a.data), open_dataset(a.generated), a.options);
  j["name"] = a.name;
  return report(a, j, eval::motion_table({{a.name, j}}));
}

int run_text(ProtocolArgs a, const GlobalOptions& g) {
  a.options.seed = g.seed;
  auto ev = eval::Evaluator::load(a.evaluator);
  auto j = eval::evaluate_text(ev, open_dataset(a.data), eval::load_generated_text(a.generated), a.options);
  j["name"] = a.name;
  return report(a, j, eval::text_table({{a.name, j}}));
}

struct BaselineArgs {
  std::string data, kind = "real", out, split = "test";
  double sigma = 0.1;
  bool text = false;
};

int run_baseline(const BaselineArgs& a, const GlobalOptions& g) {
  auto ds = open_dataset(a.data);
  if (a.text) eval::write_text_baseline(ds, a.kind, a.out, a.split, g.seed);
  else eval::write_motion_baseline(ds, a.kind, a.sigma, a.out, a.split, g.seed);
  std::cout << "eval baseline: " << a.kind << (a.text ? " captions" : " motion") << " for the " << a.split << " split of "
            << a.data << " -> " << a.out << "\n";
  return 0;
}

void add_protocol_options(CLI::App* c, ProtocolArgs& a, const char* generated_help) {
  c->add_option("--data", a.data, "dataset folder with the real split")->required();
  c->add_option("--generated", a.generated, generated_help)->required();
  c->add_option("--evaluator", a.evaluator, "evaluator folder")->capture_default_str();
  c->add_option("--split", a.options.split, "real split the generations answer")->capture_default_str();
  c->add_option("--batch", a.options.batch, "R-Precision batch size (the protocol's 32; smaller only for tiny sets)")->capture_default_str();
  c->add_option("--repeats", a.options.repeats, "repeats with seeds seed … seed+repeats-1 (mean ± 95% interval)")->capture_default_str();
  c->add_option("--name", a.name, "row name in the table")->capture_default_str();
  c->add_option("--markdown", a.markdown, "append the table row to this Markdown file");
  c->add_flag("--json", a.json, "print JSON instead of the table row");
}

Register reg([](CLI::App& app, GlobalOptions& g) {
  auto* ev = app.add_subcommand("eval", "the paper's evaluation (§4.3): the text-HOI evaluator and its embeddings");
  ev->require_subcommand(1);

  auto ta = std::make_shared<TrainArgs>();
  auto* tr = ev->add_subcommand("train-evaluator", "train the text-HOI evaluator contrastively on a dataset's training split");
  tr->add_option("--data", ta->data, "dataset folder (hoigpt data synth)")->required();
  tr->add_option("--out", ta->out, "evaluator folder to write (config.json, model.safetensors, log.jsonl, loss.png)")->required();
  tr->add_option("--steps", ta->train.steps, "optimisation steps")->capture_default_str();
  tr->add_option("--batch", ta->train.batch, "caption-motion pairs per step (in-batch negatives)")->capture_default_str();
  tr->add_option("--lr", ta->train.lr, "peak learning rate (AdamW, warm-up then cosine)")->capture_default_str();
  tr->add_option("--temperature", ta->train.temperature, "InfoNCE temperature on cosine similarity")->capture_default_str();
  tr->add_option("--val-every", ta->train.val_every, "validation interval in steps")->capture_default_str();
  tr->add_option("--save-every", ta->train.save_every, "checkpoint interval in steps")->capture_default_str();
  tr->add_option("--log-every", ta->train.log_every, "log interval in steps")->capture_default_str();
  tr->add_option("--workers", ta->workers, "data-loading threads (0 = all cores)")->capture_default_str();
  tr->add_option("--stop-after", ta->stop_after, "checkpoint and stop after N steps of this run (resume later)");
  tr->add_flag("--resume", ta->resume, "continue the run in --out where its last checkpoint left it (--steps may change)");
  tr->callback([ta, &g] { g.action = [ta, &g] { return run_train(*ta, g); }; });

  auto ea = std::make_shared<EmbedArgs>();
  auto* em = ev->add_subcommand("embed", "text and motion embeddings of a dataset split, for the metrics");
  em->add_option("--ckpt", ea->ckpt, "evaluator folder (hoigpt eval train-evaluator)")->required();
  em->add_option("--data", ea->data, "dataset folder")->required();
  em->add_option("--split", ea->split, "split to embed")->capture_default_str();
  em->add_option("--out", ea->out, "safetensors file: motion [N, 512], text [M, 512], text_offsets [N+1]")->required();
  em->add_option("--workers", ea->workers, "data-loading threads (0 = all cores)")->capture_default_str();
  em->callback([ea, &g] { g.action = [ea] { return run_embed(*ea); }; });

  auto mo = std::make_shared<ProtocolArgs>();
  auto* cm = ev->add_subcommand("motion", "generated motion against a split: FID, Diversity, R-Precision, MM-Dist, MModality, IV (Table 1)");
  add_protocol_options(cm, *mo, "generated dataset folder (ids <test id> or <test id>__<k>)");
  cm->add_option("--iv-sequences", mo->options.iv_sequences, "generated sequences whose interpenetration volume is measured (0 = none)")->capture_default_str();
  cm->add_option("--iv-frames", mo->options.iv_frames, "frames per sequence for the volume")->capture_default_str();
  cm->callback([mo, &g] { g.action = [mo, &g] { return run_motion(*mo, g); }; });

  auto te = std::make_shared<ProtocolArgs>();
  auto* ct = ev->add_subcommand("text", "generated captions against a split's motion: R-Precision top-1/2/3, MM-Dist (Table 4)");
  add_protocol_options(ct, *te, "JSON lines {\"id\": TEST_ID, \"text\": CAPTION}");
  ct->callback([te, &g] { g.action = [te, &g] { return run_text(*te, g); }; });

  auto ba = std::make_shared<BaselineArgs>();
  auto* cb = ev->add_subcommand("baseline", "write baseline generations: real, random, retrieval, noise (motion) or real, random (--text)");
  cb->add_option("--data", ba->data, "dataset folder")->required();
  cb->add_option("--kind", ba->kind, "real | random | retrieval | noise")->capture_default_str();
  cb->add_option("--sigma", ba->sigma, "noise: standard deviations of each feature")->capture_default_str();
  cb->add_option("--split", ba->split, "split to answer")->capture_default_str();
  cb->add_option("--out", ba->out, "generated folder (motion) or JSON-lines file (--text)")->required();
  cb->add_flag("--text", ba->text, "captions instead of motion");
  cb->callback([ba, &g] { g.action = [ba, &g] { return run_baseline(*ba, g); }; });
});

}  // namespace
}  // namespace hoi::cli
