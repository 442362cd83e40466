// The one interface every trainer uses to train on several processes (docs/distributed.md): a
// process group of LibTorch's c10d (Gloo on CPU, NCCL for CUDA weights where LibTorch has it)
// behind a small class, and a do-nothing communicator for one process, so single-process training
// is the same code. Collectives act in place and in the order the callers make them: every rank
// must make the same calls with tensors of the same shapes.
#pragma once
#include <torch/nn/module.h>
#include <torch/types.h>

#include <cstdint>
#include <map>
#include <memory>
#include <string>
#include <vector>

#include "hoi/dist/environment.h"

namespace hoi::dist {

class Communicator {
 public:
  virtual ~Communicator() = default;
  virtual int64_t rank() const { return 0; }
  virtual int64_t world_size() const { return 1; }
  bool main() const { return rank() == 0; }  // the rank that writes checkpoints, logs and progress
  virtual std::string backend() const { return "none"; }

  // Every rank's tensors become `root`'s.
  virtual void broadcast(std::vector<torch::Tensor>& tensors, int64_t root = 0) {}
  // Every rank's tensors become the element-wise sum over ranks.
  virtual void all_reduce_sum(std::vector<torch::Tensor>& tensors) {}
  // `t` of every rank, in rank order (every rank passes the same shape).
  virtual std::vector<torch::Tensor> all_gather(const torch::Tensor& t) { return {t}; }
  virtual void barrier() {}
};

// The communicator of one process alone.
std::shared_ptr<Communicator> local();

// Joins the job `env` describes: rank 0 serves c10d's TCPStore at master_addr:master_port, every
// rank connects to it and builds a Gloo process group (`device` CUDA: NCCL, where this LibTorch
// has it) whose collectives fail after env.timeout_s. One process alone: local(). Throws
// hoi::Error naming the rank, the address and the fix when the rendezvous fails.
std::shared_ptr<Communicator> connect(const Environment& env, torch::Device device = torch::kCPU);

// True when this build has c10d's Gloo (Debian's LibTorch and the PyTorch wheels do).
bool gloo_available();
bool nccl_available();

// Gradient averaging and weight sync for a module, the layer the trainers call:
// Module parameters and buffers (float and integer) take rank 0's values.
void broadcast_module(Communicator& comm, torch::nn::Module& module);
// Every parameter's gradient becomes the sum over ranks (an undefined gradient counts as zeros),
// in flattened buckets of about 25 MB per dtype and device.
void sum_gradients(Communicator& comm, torch::nn::Module& module);
// The same for named tensors (e.g. AdamW's state): every rank's map takes rank 0's values.
void broadcast_tensors(Communicator& comm, std::map<std::string, torch::Tensor>& tensors);
// Scalars summed over ranks (one small all-reduce).
std::vector<double> sum(Communicator& comm, std::vector<double> values);
double sum(Communicator& comm, double value);

// This rank's share of `count` items split in rank order: [begin, end), sizes differing by at
// most one, earlier ranks taking the larger shares. Together the ranks' shares cover 0..count-1
// once, so N ranks x batch B read the same items as one rank x batch N·B.
struct Shard {
  int64_t begin = 0, end = 0;
  int64_t size() const { return end - begin; }
};
Shard shard(int64_t count, int64_t rank, int64_t world_size);
inline Shard shard(int64_t count, const Communicator& comm) { return shard(count, comm.rank(), comm.world_size()); }

}  // namespace hoi::dist
