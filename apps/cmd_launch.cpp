// `hoigpt launch --nproc N -- <command>`: N processes of a command on this machine as ranks of one
// job, the way `torchrun --nproc-per-node N` starts them (docs/distributed.md).
#include <CLI/CLI.hpp>

#include <unistd.h>

#include <iostream>
#include <memory>

#include "apps/cli.h"
#include "hoi/dist/launch.h"

namespace hoi::cli {
namespace {

struct LaunchArgs {
  dist::LaunchOptions o;
  std::vector<std::string> command;
};

// "hoigpt" names this very program, so `hoigpt launch -- hoigpt train …` runs the same build.
std::string this_program() {
  std::string path(4096, '\0');
  const ssize_t n = ::readlink("/proc/self/exe", path.data(), path.size() - 1);
  return n > 0 ? path.substr(0, static_cast<size_t>(n)) : std::string("hoigpt");
}

int run_launch(LaunchArgs a) {
  if (!a.command.empty() && a.command[0] == "hoigpt") a.command[0] = this_program();
  return dist::launch(a.command, a.o, std::cerr);
}

Register reg([](CLI::App& app, GlobalOptions& g) {
  auto a = std::make_shared<LaunchArgs>();
  auto* launch = app.add_subcommand(
      "launch", "run a command as N processes of one distributed job on this machine (as torchrun does)");
  launch->add_option("--nproc", a->o.nproc, "processes to start")->capture_default_str();
  launch->add_option("--master-addr", a->o.master_addr, "the address rank 0 serves the rendezvous on")
      ->capture_default_str();
  launch->add_option("--master-port", a->o.master_port, "its port (0: a free one)")->capture_default_str();
  launch->add_option("command", a->command, "the command after --, e.g. -- hoigpt train --data …");
  launch->footer(
      "Example: hoigpt launch --nproc 2 -- hoigpt train --data data/default --tokenizer "
      "models/tokenizer-small --out runs/lm --batch 8   (2 processes x 8 examples = one process x 16)");
  launch->callback([a, &g] { g.action = [a] { return run_launch(*a); }; });
});

}  // namespace
}  // namespace hoi::cli
