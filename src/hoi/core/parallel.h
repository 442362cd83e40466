// Work spread over CPU threads: items that differ in cost (sequences, objects) taken one at a
// time by `workers` threads, each running LibTorch single-threaded so the two never oversubscribe.
#pragma once
#include <cstddef>
#include <functional>

namespace hoi {

// `requested` when > 0, else one worker per hardware thread (LibTorch's own default counts
// physical cores only, 1 on a 2-vCPU machine).
int default_workers(int requested = 0);

// Runs fn(i) for i in [0, n) on min(workers, n) threads, each taking the next index when done.
// Each worker runs LibTorch single-threaded (at::set_num_threads(1)); the caller's setting is
// restored afterwards. The first exception stops the others and is rethrown here.
void parallel_for_each(size_t n, int workers, const std::function<void(size_t)>& fn);

}  // namespace hoi
