// Dynamic work sharing over std::threads with single-threaded LibTorch inside.
#include "hoi/core/parallel.h"

#include <ATen/Parallel.h>
#include <dlfcn.h>

#include <algorithm>
#include <atomic>
#include <exception>
#include <mutex>
#include <thread>
#include <vector>

namespace hoi {

int set_blas_threads(int n) {
  // Looked up at run time, so a build against MKL or CUDA LibTorch links and runs unchanged.
  using Get = int (*)();
  using Set = void (*)(int);
  static const auto get = reinterpret_cast<Get>(dlsym(RTLD_DEFAULT, "openblas_get_num_threads"));
  static const auto set = reinterpret_cast<Set>(dlsym(RTLD_DEFAULT, "openblas_set_num_threads"));
  if (!get || !set) return 0;
  const int before = get();
  if (n > 0 && n != before) set(n);
  return before;
}

namespace {
std::atomic<int> compute_threads_set{0};
}

void set_compute_threads(int n) {
  if (n <= 0) return;
  if (set_blas_threads(n) > 0) {
    at::set_num_threads(1);
  } else {
    at::set_num_threads(n);
  }
  compute_threads_set = n;
}

int compute_threads() {
  const int n = compute_threads_set;
  return n > 0 ? n : at::get_num_threads();
}

ConvolutionThreads::ConvolutionThreads() {
  const int blas = set_blas_threads(0);
  if (blas <= 0) return;
  blas_ = blas;
  intra_op_ = at::get_num_threads();
  const int n = std::max(blas_, intra_op_);
  set_blas_threads(1);
  at::set_num_threads(n);
}

ConvolutionThreads::~ConvolutionThreads() {
  if (blas_ <= 0) return;
  at::set_num_threads(intra_op_);
  set_blas_threads(blas_);
}

int default_workers(int requested) {
  if (requested > 0) return requested;
  return static_cast<int>(std::max(1u, std::thread::hardware_concurrency()));
}

void parallel_for_each(size_t n, int workers, const std::function<void(size_t)>& fn) {
  if (n == 0) return;
  std::atomic<size_t> next{0};
  std::atomic<bool> failed{false};
  std::exception_ptr error;
  std::mutex error_mutex;
  auto work = [&] {
    for (size_t i = next++; i < n && !failed; i = next++) {
      try {
        fn(i);
      } catch (...) {
        std::lock_guard<std::mutex> lock(error_mutex);
        if (!error) error = std::current_exception();
        failed = true;
      }
    }
  };
  const size_t w = std::min<size_t>(static_cast<size_t>(std::max(workers, 1)), n);
  if (w == 1) {
    work();
  } else {
    const int intra_op = at::get_num_threads();
    const int blas = set_blas_threads(1);
    std::vector<std::thread> threads;
    for (size_t k = 0; k < w; ++k)
      threads.emplace_back([&] {
        at::set_num_threads(1);
        work();
      });
    for (auto& t : threads) t.join();
    at::set_num_threads(intra_op);
    set_blas_threads(blas);
  }
  if (error) std::rethrow_exception(error);
}

}  // namespace hoi
