// The hoigpt command line: global options, then one sub-command group per module. Each group
// lives in its own apps/cmd_<module>.cpp and only maps flags onto library calls.
#include <CLI/CLI.hpp>

#include <ATen/Parallel.h>
#include <torch/types.h>
#include <torch/utils.h>

#include <iostream>

#include "apps/cli.h"
#include "hoi/core/assets.h"
#include "hoi/core/error.h"
#include "hoi/core/memory.h"

int main(int argc, char** argv) {
  hoi::keep_freed_memory();
  CLI::App app{"hoigpt: hand-object interaction generation and understanding with a language model"};
  app.set_version_flag("--version", std::string("hoigpt ") + HOIGPT_VERSION);
  app.require_subcommand(1);
  app.option_defaults()->always_capture_default();
  hoi::cli::GlobalOptions global;
  app.add_option("--threads", global.threads, "CPU threads for tensor math (0 = all cores)")->capture_default_str();
  app.add_option("--device", global.device, "compute device")
      ->check(CLI::IsMember({"cpu", "cuda"}))
      ->capture_default_str();
  app.add_option("--seed", global.seed, "random seed")->capture_default_str();
  app.add_option("--assets", global.assets, "asset folder (default: $HOIGPT_ASSETS or ~/.cache/hoigpt/assets)");
  app.add_option("--hand", global.hand, "hand model for posing sequences: webxr, or mano with --mano DIR")
      ->capture_default_str();
  app.add_option("--mano", global.mano,
                 "folder of MANO_RIGHT/LEFT.safetensors (`hoigpt hand convert-mano`) for --hand mano");

  for (const auto& reg : hoi::cli::registry()) reg(app, global);

  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    return app.exit(e);
  }
  return hoi::cli::run_selected(global);
}
