// Shared CLI plumbing: the registry of command groups and the error-reporting runner.
#include "apps/cli.h"

#include <ATen/Parallel.h>
#include <torch/cuda.h>
#include <torch/utils.h>

#include <iostream>

#include "hoi/core/assets.h"
#include "hoi/core/error.h"
#include "hoi/core/parallel.h"
#include "hoi/dist/communicator.h"
#include "hoi/dist/environment.h"
#include "hoi/hand/hand_model.h"

namespace hoi::cli {

namespace {
std::string& rank_label() {  // " (rank R of N)" in a distributed job, for error messages
  static std::string label;
  return label;
}
}  // namespace

std::shared_ptr<dist::Communicator> job(const GlobalOptions& global) {
  static std::shared_ptr<dist::Communicator> comm;
  if (!comm) {
    const auto env = dist::read_environment();
    if (env.distributed())
      rank_label() = " (rank " + std::to_string(env.rank) + " of " + std::to_string(env.world_size) + ")";
    comm = dist::connect(env, global.device == "cuda" ? torch::Device(torch::kCUDA, static_cast<int8_t>(env.local_rank))
                                                      : torch::Device(torch::kCPU));
  }
  return comm;
}

std::string refuse_empty_path(const std::string& dir) {
  return dir.empty() ? std::string("an empty path names no folder") : std::string();
}

std::vector<Registrar>& registry() {
  static std::vector<Registrar> r;
  return r;
}

int run_selected(GlobalOptions& global) {
  try {
    set_compute_threads(default_workers(global.threads));
    torch::manual_seed(global.seed);
    if (!global.assets.empty()) set_assets_dir(global.assets);
    hand::set_hand_choice({global.hand, global.mano});
    if (global.device == "cuda" && !torch::cuda::is_available())
      throw Error("--device cuda: no CUDA device is available in this build; use --device cpu");
    if (!global.action) throw Error("no command chosen: see `hoigpt --help`");
    return global.action();
  } catch (const Error& e) {
    std::cerr << "hoigpt: error" << rank_label() << ": " << e.what() << "\n";
    return 1;
  } catch (const std::exception& e) {
    std::cerr << "hoigpt: error" << rank_label() << ": " << e.what() << "\n";
    return 1;
  }
}

}  // namespace hoi::cli
