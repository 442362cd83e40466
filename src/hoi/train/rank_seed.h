// Torch's generator for a rank's own draws (dropout, masks, noise) after the whole job's batch was
// drawn from the step seed: rank 0 keeps drawing what one process draws, every other rank gets a
// stream of its own, so ranks never share masks.
#pragma once
#include <torch/torch.h>

#include <cstdint>

#include "hoi/dist/communicator.h"

namespace hoi::train {

inline void seed_rank_draws(uint64_t step_seed, const dist::Communicator& comm) {
  if (comm.rank() > 0) torch::manual_seed(step_seed ^ (0x9E3779B97F4A7C15ull * static_cast<uint64_t>(comm.rank())));
}

}  // namespace hoi::train
