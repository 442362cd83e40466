// The hoigpt command line: global options, then one sub-command group per module. Each group
// lives in its own apps/cmd_<module>.cpp and only maps flags onto library calls.
#include <CLI/CLI.hpp>

#include <ATen/Parallel.h>
#include <torch/types.h>
#include <torch/utils.h>

#include <csignal>
#include <iostream>

#include "apps/cli.h"
#include "hoi/core/assets.h"
#include "hoi/core/error.h"
#include "hoi/core/memory.h"

int main(int argc, char** argv) {
  hoi::keep_freed_memory();
  // Past a file-size limit (ulimit -f) a write then fails with EFBIG and is reported like a full
  // disk, instead of the signal ending the process mid-checkpoint.
  std::signal(SIGXFSZ, SIG_IGN);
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
    // The group the words named so far ("hoigpt data"), and a word that is none of its commands.
    CLI::App* group = &app;
    std::string path = "hoigpt";
    while (!group->get_subcommands().empty()) {
      group = group->get_subcommands().front();
      path += " " + group->get_name();
    }
    std::string unknown;
    for (const auto& w : group->remaining())
      if (!w.empty() && w[0] != '-') {
        unknown = w;
        break;
      }
    const auto commands = group->get_subcommands([](CLI::App*) { return true; });
    if (!commands.empty() && (!unknown.empty() || e.get_exit_code() != 0)) {
      std::string list;
      for (const auto* c : commands) list += (list.empty() ? "" : ", ") + c->get_name();
      std::cerr << "hoigpt: error: "
                << (unknown.empty() ? "'" + path + "' needs a command" : "'" + path + " " + unknown + "' is no command")
                << "; the commands of '" << path << "' are: " << list << " (see " << path << " --help)\n";
      return 1;
    }
    if (e.get_exit_code() == 0) return app.exit(e);  // --help, --version
    std::cerr << "hoigpt: error: " << e.what() << " (see " << path << " --help)\n";
    return 1;
  }
  return hoi::cli::run_selected(global);
}
