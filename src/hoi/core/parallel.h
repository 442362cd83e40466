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

// Gives LibTorch's CPU work n threads (n > 0). Where an OpenBLAS pool is loaded, the matrix
// products run on n BLAS threads and LibTorch's intra-op (OpenMP) pool stays at one thread:
// both pools at two threads on two cores ran LM decoding and training 2-4x and tokenizer
// decoding 5x slower than one thread, each pool's idle threads spinning on the cores the other
// needs, while BLAS threads alone gain 1.3-1.6x on the LM and lose nothing on the tokenizer
// (docs/benchmarks.md, "Threads"). Without an OpenBLAS pool (MKL, CUDA builds)
// at::set_num_threads(n).
void set_compute_threads(int n);
// The n of the last set_compute_threads, else LibTorch's intra-op thread count.
int compute_threads();

// For a scope whose work is batched convolutions (the tokenizer's training steps): where an
// OpenBLAS pool is loaded, the calling thread's threads (the larger of its BLAS and intra-op
// counts) go to LibTorch's intra-op pool and BLAS keeps one, then the previous split comes back.
// LibTorch's convolutions run on oneDNN, which uses the intra-op pool, so set_compute_threads's
// split (built for the LM's matrix products) leaves the second core idle in them: the official
// tokenizer's step at width 512 ran 1.75x faster this way on two cores (docs/benchmarks.md,
// "Threads"). Per-sequence encodes and decodes are too small to gain and keep the split.
// Without an OpenBLAS pool nothing changes.
class ConvolutionThreads {
 public:
  ConvolutionThreads();
  ~ConvolutionThreads();
  ConvolutionThreads(const ConvolutionThreads&) = delete;
  ConvolutionThreads& operator=(const ConvolutionThreads&) = delete;

 private:
  int blas_ = 0, intra_op_ = 0;  // the counts to restore (blas_ 0: nothing was changed)
};

// `requested` when > 0, else one worker per hardware thread (LibTorch's own default counts
// physical cores only, 1 on a 2-vCPU machine).
int default_workers(int requested = 0);

// Runs fn(i) for i in [0, n) on min(workers, n) threads, each taking the next index when done.
// Each worker runs LibTorch single-threaded (at::set_num_threads(1), and set_blas_threads(1)
// for the whole pool); the caller's settings are restored afterwards. The first exception stops
// the others and is rethrown here.
void parallel_for_each(size_t n, int workers, const std::function<void(size_t)>& fn);

}  // namespace hoi
