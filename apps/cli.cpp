// Shared CLI plumbing: the registry of command groups and the error-reporting runner.
#include "apps/cli.h"

#include <ATen/Parallel.h>
#include <torch/cuda.h>
#include <torch/utils.h>

#include <iostream>

#include "hoi/core/assets.h"
#include "hoi/hand/hand_model.h"
#include "hoi/core/error.h"
#include "hoi/core/parallel.h"

namespace hoi::cli {

std::vector<Registrar>& registry() {
  static std::vector<Registrar> r;
  return r;
}

int run_selected(GlobalOptions& global) {
  try {
    if (global.threads > 0) {
      at::set_num_threads(global.threads);
      set_blas_threads(global.threads);
    }
    torch::manual_seed(global.seed);
    if (!global.assets.empty()) set_assets_dir(global.assets);
    hand::set_hand_choice({global.hand, global.mano});
    if (global.device == "cuda" && !torch::cuda::is_available())
      throw Error("--device cuda: no CUDA device is available in this build; use --device cpu");
    if (!global.action) throw Error("no command chosen: see `hoigpt --help`");
    return global.action();
  } catch (const Error& e) {
    std::cerr << "hoigpt: error: " << e.what() << "\n";
    return 1;
  } catch (const std::exception& e) {
    std::cerr << "hoigpt: error: " << e.what() << "\n";
    return 1;
  }
}

}  // namespace hoi::cli
