// `hoigpt eval …`: the text–HOI evaluator every §4.3 metric is read through — train it, and
// write a split's text and motion embeddings for the metrics. Flags map onto hoi/eval/*.h.
#include <CLI/CLI.hpp>

#include <iostream>

#include "apps/cli.h"
#include "hoi/eval/evaluator.h"
#include "hoi/eval/evaluator_train.h"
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
});

}  // namespace
}  // namespace hoi::cli
