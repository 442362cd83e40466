// Work spread over CPU threads: items that differ in cost (sequences, objects) taken one at a
// time by `workers` threads, each running LibTorch single-threaded so the two never oversubscribe.
#pragma once
#include <cstddef>
#include <functional>

namespace hoi {

// Threads of the BLAS behind LibTorch's matrix products when it keeps a pool of its own that
// at::set_num_threads does not reach (OpenBLAS, Debian's libtorch): n > 0 sets it, and the
// previous count is returned; 0 where no such BLAS is loaded (MKL follows at::set_num_threads).
// The setting is process-wide. An idle OpenBLAS pool spins on sched_yield between products, so
// a single-threaded caller that leaves it at the core count burns a second core on nothing.
int set_blas_threads(int n);

// `requested` when > 0, else one worker per hardware thread (LibTorch's own default counts
// physical cores only, 1 on a 2-vCPU machine).
int default_workers(int requested = 0);

// Runs fn(i) for i in [0, n) on min(workers, n) threads, each taking the next index when done.
// Each worker runs LibTorch single-threaded (at::set_num_threads(1), and set_blas_threads(1)
// for the whole pool); the caller's settings are restored afterwards. The first exception stops
// the others and is rethrown here.
void parallel_for_each(size_t n, int workers, const std::function<void(size_t)>& fn);

}  // namespace hoi
