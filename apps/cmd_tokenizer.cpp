// `hoigpt tokenizer …`: train the HOI tokenizer, turn datasets into token corpora and back,
// evaluate reconstructions, and time it (issue 4). Flags map onto hoi/tokenizer/*.h.
#include <CLI/CLI.hpp>

#include <iostream>

#include "apps/cli.h"
#include "apps/cmd_tokenizer.h"
#include "hoi/core/error.h"
#include "hoi/core/files.h"
#include "hoi/dist/communicator.h"
#include "hoi/io/safetensors.h"
#include "hoi/tokenizer/config.h"
#include "hoi/tokenizer/trainer.h"
#include "hoi/viz/train_plots.h"

namespace hoi::cli {
namespace {

struct TrainArgs {
  std::string data, out, init, preset = "small", variant = "decomposed";
  int steps = 0, batch = 0, save_every = 0, val_every = 0, log_every = 0, workers = 0, stop_after = 0;
  double lr = 0;
  std::string config;  // JSON file of overrides
  bool no_pen = false, no_contact = false, no_region = false, resume = false;
};

int run_train(const TrainArgs& a, const GlobalOptions& g) {
  auto cfg = tokenizer::preset(a.preset);
  cfg.model.variant = tokenizer::variant_from_string(a.variant);
  if (!a.config.empty()) {
    auto j = tokenizer::to_json(cfg);
    nlohmann::json over;
    try {
      over = nlohmann::json::parse(hoi::read_file(a.config));
    } catch (const nlohmann::json::exception& e) {
      throw Error(a.config + ": not valid JSON (" + e.what() + ")");
    }
    j.merge_patch(over);
    cfg = tokenizer::config_from_json(j, a.config);
  }
  if (a.steps > 0) cfg.train.steps = a.steps;
  if (a.batch > 0) cfg.train.batch = a.batch;
  if (a.lr > 0) cfg.train.lr = a.lr;
  if (a.save_every > 0) cfg.train.save_every = a.save_every;
  if (a.val_every > 0) cfg.train.val_every = a.val_every;
  if (a.log_every > 0) cfg.train.log_every = a.log_every;
  if (a.no_pen) cfg.loss.penetration = 0;
  if (a.no_contact) cfg.loss.contact = 0;
  if (a.no_region) cfg.loss.region = 0;
  cfg.train.seed = g.seed;
  tokenizer::TrainOptions o;
  o.data_dir = a.data;
  o.out_dir = a.out;
  o.resume = a.resume;
  o.init_dir = a.init;
  o.workers = a.workers;
  o.stop_after = a.stop_after;
  o.on_checkpoint = viz::tokenizer_loss_plot();
  o.comm = job(g);
  auto r = tokenizer::train_tokenizer(cfg, o);
  if (o.comm->main())
    std::cout << "tokenizer train: " << r.steps << " steps, last loss " << r.last_loss << ", validation recon "
              << r.val_recon << "; model folder " << a.out << "\n";
  return 0;
}

Register reg([](CLI::App& app, GlobalOptions& g) {
  auto* tok = app.add_subcommand("tokenizer", "the HOI tokenizer (hand-object-decomposed VQ-VAE)");
  tok->require_subcommand(1);

  auto ta = std::make_shared<TrainArgs>();
  auto* tr = tok->add_subcommand("train", "train a tokenizer on a dataset folder (checkpoints, --resume)");
  tr->add_option("--data", ta->data, "dataset folder (hoigpt data synth)")->required();
  tr->add_option("--out", ta->out, "model folder to write (config.json, model.safetensors, log.jsonl, loss.png)")
      ->required();
  tr->add_option("--preset", ta->preset, "sizes and schedule")->check(CLI::IsMember({"tiny", "small", "paper"}));
  tr->add_option("--variant", ta->variant, "Table 3 variant")
      ->check(CLI::IsMember({"decomposed", "joint", "separate"}));
  tr->add_option("--config", ta->config,
                 "JSON file whose keys override the preset, e.g. {\"loss\": {\"region\": 0.2}}");
  // Counts where 0 means the preset's (or all cores): never negative.
  auto count = [&](const char* name, int& value, const char* help) {
    tr->add_option(name, value, help)->check(CLI::Range(0, 100000000));
  };
  count("--steps", ta->steps, "optimisation steps (0 = the preset's)");
  count("--batch", ta->batch, "windows per step and process (0 = the preset's)");
  tr->add_option("--lr", ta->lr, "peak learning rate (0 = the preset's)");
  count("--save-every", ta->save_every, "checkpoint interval in steps (0 = the preset's)");
  count("--val-every", ta->val_every, "validation interval in steps (0 = the preset's)");
  count("--log-every", ta->log_every, "log interval in steps (0 = the preset's)");
  count("--workers", ta->workers, "data-loading threads (0 = all cores)");
  tr->add_flag("--no-penetration", ta->no_pen, "drop the penetration loss (ablation)");
  tr->add_flag("--no-contact", ta->no_contact, "drop the contact-approach loss (ablation)");
  tr->add_flag("--no-region", ta->no_region, "drop the contact-region loss (ablation)");
  count("--stop-after", ta->stop_after, "checkpoint and stop after N steps of this run (resume later)");
  tr->add_flag("--resume", ta->resume, "continue the run in --out exactly where its last checkpoint left it");
  tr->add_option("--init", ta->init,
                 "fine-tune: start from this model folder's weights and sizes (fresh optimizer and schedule)");
  tr->callback([ta, &g] { g.action = [ta, &g] { return run_train(*ta, g); }; });

  register_tokenizer_tools(*tok, g);
});

}  // namespace
}  // namespace hoi::cli
