#include "hoi/dist/communicator.h"

#include <ATen/ATen.h>

#include <chrono>
#include <cstdlib>

#include "hoi/core/error.h"

#if HOIGPT_HAVE_C10D_GLOO
#ifndef USE_C10D_GLOO
#define USE_C10D_GLOO 1
#endif
#include <torch/csrc/distributed/c10d/PrefixStore.hpp>
#include <torch/csrc/distributed/c10d/ProcessGroupGloo.hpp>
#include <torch/csrc/distributed/c10d/TCPStore.hpp>
#endif
#if HOIGPT_HAVE_C10D_NCCL
#ifndef USE_C10D_NCCL
#define USE_C10D_NCCL 1
#endif
#include <torch/csrc/distributed/c10d/ProcessGroupNCCL.hpp>
#endif

namespace hoi::dist {

namespace {

// Runs `op` on flat buckets of `tensors` (grouped by dtype and device, about `bucket_bytes` each)
// and copies the results back: c10d's CPU and NCCL collectives take one tensor per call here
// (a list means replicas on several devices, not several tensors).
template <typename Op>
void bucketed(std::vector<torch::Tensor>& tensors, int64_t bucket_bytes, Op op) {
  std::vector<bool> done(tensors.size(), false);
  for (size_t first = 0; first < tensors.size(); ++first) {
    if (done[first]) continue;
    const auto dtype = tensors[first].scalar_type();
    const auto device = tensors[first].device();
    std::vector<size_t> bucket;
    int64_t bytes = 0;
    auto flush = [&] {
      if (bucket.empty()) return;
      std::vector<torch::Tensor> flat_parts;
      for (size_t i : bucket) flat_parts.push_back(tensors[i].detach().reshape({-1}));
      auto flat = bucket.size() == 1 ? flat_parts[0].clone() : torch::cat(flat_parts);
      // Gloo has no bool: flags travel as bytes (a sum is then an "or").
      if (dtype == torch::kBool) flat = flat.to(torch::kByte);
      op(flat);
      if (dtype == torch::kBool) flat = flat.to(torch::kBool);
      int64_t at = 0;
      for (size_t i : bucket) {
        const int64_t n = tensors[i].numel();
        tensors[i].detach().copy_(flat.narrow(0, at, n).view(tensors[i].sizes()));
        at += n;
      }
      bucket.clear();
      bytes = 0;
    };
    for (size_t i = first; i < tensors.size(); ++i) {
      if (done[i] || tensors[i].scalar_type() != dtype || tensors[i].device() != device) continue;
      done[i] = true;
      if (tensors[i].numel() == 0) continue;
      bucket.push_back(i);
      bytes += tensors[i].numel() * static_cast<int64_t>(tensors[i].element_size());
      if (bytes >= bucket_bytes) flush();
    }
    flush();
  }
}

#if HOIGPT_HAVE_C10D_GLOO || HOIGPT_HAVE_C10D_NCCL
class ProcessGroupCommunicator : public Communicator {
 public:
  ProcessGroupCommunicator(c10::intrusive_ptr<c10d::Store> store, c10::intrusive_ptr<c10d::ProcessGroupGloo> gloo,
#if HOIGPT_HAVE_C10D_NCCL
                           c10::intrusive_ptr<c10d::ProcessGroupNCCL> nccl,
#endif
                           const Environment& env)
      : store_(std::move(store)),
        gloo_(std::move(gloo)),
#if HOIGPT_HAVE_C10D_NCCL
        nccl_(std::move(nccl)),
#endif
        env_(env) {
  }

  int64_t rank() const override { return env_.rank; }
  int64_t world_size() const override { return env_.world_size; }
  std::string backend() const override {
#if HOIGPT_HAVE_C10D_NCCL
    if (nccl_) return "nccl";
#endif
    return "gloo";
  }

  void broadcast(std::vector<torch::Tensor>& tensors, int64_t root) override {
    bucketed(tensors, kBucket, [&](torch::Tensor& flat) {
      std::vector<at::Tensor> one{flat};
      c10d::BroadcastOptions o;
      o.rootRank = root;
      run("broadcast", flat.device(), [&](auto& pg) { return pg.broadcast(one, o); });
    });
  }
  void all_reduce_sum(std::vector<torch::Tensor>& tensors) override {
    bucketed(tensors, kBucket, [&](torch::Tensor& flat) {
      std::vector<at::Tensor> one{flat};
      run("all-reduce", flat.device(), [&](auto& pg) { return pg.allreduce(one); });
    });
  }
  std::vector<torch::Tensor> all_gather(const torch::Tensor& t) override {
    std::vector<at::Tensor> in{t.contiguous()};
    std::vector<std::vector<at::Tensor>> out(1);
    for (int64_t r = 0; r < env_.world_size; ++r) out[0].push_back(torch::empty_like(in[0]));
    run("all-gather", t.device(), [&](auto& pg) { return pg.allgather(out, in); });
    return out[0];
  }
  void barrier() override {
    run("barrier", torch::kCPU, [&](auto& pg) { return pg.barrier(); });
  }

 private:
  static constexpr int64_t kBucket = 25 << 20;  // bytes per flat bucket

  template <typename F>
  void run(const char* what, torch::Device device, F f) {
    try {
#if HOIGPT_HAVE_C10D_NCCL
      if (device.is_cuda() && nccl_) {
        f(*nccl_)->wait();
        return;
      }
#endif
      f(*gloo_)->wait();
    } catch (const Error&) {
      throw;
    } catch (const std::exception& e) {
      const std::string why = first_line(e.what());
      const bool peer = why.find("losed") != std::string::npos || why.find("imed out") != std::string::npos ||
                        why.find("imeout") != std::string::npos || why.find("reset by peer") != std::string::npos;
      throw Error("rank " + std::to_string(env_.rank) + " of " + std::to_string(env_.world_size) + ": the " + what +
                  " failed (" + why + ")" +
                  (peer ? "; another rank stopped or did not answer within HOIGPT_DIST_TIMEOUT=" +
                              std::to_string(env_.timeout_s) + " s: see that rank's own error"
                        : std::string("")));
    }
  }
  static std::string first_line(const std::string& s) { return s.substr(0, s.find('\n')); }

  c10::intrusive_ptr<c10d::Store> store_;
  c10::intrusive_ptr<c10d::ProcessGroupGloo> gloo_;
#if HOIGPT_HAVE_C10D_NCCL
  c10::intrusive_ptr<c10d::ProcessGroupNCCL> nccl_;
#endif
  Environment env_;
};
#endif

}  // namespace

std::shared_ptr<Communicator> local() { return std::make_shared<Communicator>(); }

bool gloo_available() { return HOIGPT_HAVE_C10D_GLOO; }
bool nccl_available() { return HOIGPT_HAVE_C10D_NCCL; }

std::shared_ptr<Communicator> connect(const Environment& env, torch::Device device) {
  if (!env.distributed()) return local();
#if HOIGPT_HAVE_C10D_GLOO
  const std::string where = env.master_addr + ":" + std::to_string(env.master_port);
  const std::string who = "rank " + std::to_string(env.rank) + " of " + std::to_string(env.world_size);
  c10::intrusive_ptr<c10d::Store> store;
  try {
    c10d::TCPStoreOptions so;
    so.port = static_cast<std::uint16_t>(env.master_port);
    so.isServer = env.rank == 0;
    so.numWorkers = static_cast<int>(env.world_size);
    so.waitWorkers = true;
    so.timeout = std::chrono::seconds(env.timeout_s);
    store = c10::make_intrusive<c10d::TCPStore>(env.master_addr, so);
  } catch (const std::exception& e) {
    throw Error(who + ": the rendezvous at " + where + " failed (" + std::string(e.what()).substr(0, 300) +
                "); check MASTER_ADDR/MASTER_PORT (a free port on rank 0's machine) and that every rank was started");
  }
  try {
    auto o = c10d::ProcessGroupGloo::Options::create(std::chrono::milliseconds(env.timeout_s * 1000));
    // GLOO_SOCKET_IFNAME picks the network interface as it does for PyTorch; a job on this
    // machine alone talks over loopback.
    const char* ifname = std::getenv("GLOO_SOCKET_IFNAME");
    const bool loopback = env.master_addr == "127.0.0.1" || env.master_addr == "localhost";
    o->devices.push_back(ifname && *ifname ? c10d::ProcessGroupGloo::createDeviceForInterface(ifname)
                         : loopback        ? c10d::ProcessGroupGloo::createDeviceForHostname("127.0.0.1")
                                           : c10d::ProcessGroupGloo::createDefaultDevice());
    auto gloo =
        c10::make_intrusive<c10d::ProcessGroupGloo>(c10::make_intrusive<c10d::PrefixStore>("gloo", store),
                                                    static_cast<int>(env.rank), static_cast<int>(env.world_size), o);
#if HOIGPT_HAVE_C10D_NCCL
    c10::intrusive_ptr<c10d::ProcessGroupNCCL> nccl;
    if (device.is_cuda()) {
      auto no = c10d::ProcessGroupNCCL::Options::create();
      no->timeout = std::chrono::milliseconds(env.timeout_s * 1000);
      nccl =
          c10::make_intrusive<c10d::ProcessGroupNCCL>(c10::make_intrusive<c10d::PrefixStore>("nccl", store),
                                                      static_cast<int>(env.rank), static_cast<int>(env.world_size), no);
    }
    return std::make_shared<ProcessGroupCommunicator>(store, gloo, nccl, env);
#else
    check(!device.is_cuda(),
          who + ": this LibTorch has no NCCL; train on CPU with Gloo, or build against a CUDA LibTorch");
    return std::make_shared<ProcessGroupCommunicator>(store, gloo, env);
#endif
  } catch (const Error&) {
    throw;
  } catch (const std::exception& e) {
    throw Error(who + ": building the process group at " + where + " failed (" + std::string(e.what()).substr(0, 300) +
                "); every rank must be started with the same WORLD_SIZE");
  }
#else
  (void)device;
  throw Error("WORLD_SIZE=" + std::to_string(env.world_size) +
              " asks for distributed training, but this build has no c10d Gloo (LibTorch without "
              "torch/csrc/distributed/c10d/ProcessGroupGloo.hpp); unset WORLD_SIZE or rebuild against such a LibTorch");
#endif
}

void broadcast_module(Communicator& comm, torch::nn::Module& module) {
  if (comm.world_size() == 1) return;
  std::vector<torch::Tensor> t;
  for (auto& p : module.parameters()) t.push_back(p);
  for (auto& b : module.buffers()) t.push_back(b);
  torch::NoGradGuard ng;
  comm.broadcast(t, 0);
}

void sum_gradients(Communicator& comm, torch::nn::Module& module) {
  if (comm.world_size() == 1) return;
  std::vector<torch::Tensor> grads;
  for (auto& p : module.parameters()) {
    if (!p.requires_grad()) continue;
    if (!p.grad().defined()) p.mutable_grad() = torch::zeros_like(p);
    grads.push_back(p.grad());
  }
  torch::NoGradGuard ng;
  comm.all_reduce_sum(grads);
}

void broadcast_tensors(Communicator& comm, std::map<std::string, torch::Tensor>& tensors) {
  if (comm.world_size() == 1) return;
  // The names must agree, or the ranks would pair different tensors.
  std::string names;
  for (const auto& [k, v] : tensors) names += k + ";";
  // This rank's count and name digest; every rank's sum equals world × its own when all agree.
  const std::vector<double> mine{static_cast<double>(tensors.size()),
                                 static_cast<double>(std::hash<std::string>{}(names) % 1000003)};
  const auto all = sum(comm, mine);
  const double world = static_cast<double>(comm.world_size());
  check(all[0] == mine[0] * world && all[1] == mine[1] * world,
        "rank " + std::to_string(comm.rank()) +
            ": the ranks hold different training states; start every rank "
            "with the same command and --out");
  std::vector<torch::Tensor> t;
  for (auto& [k, v] : tensors) {
    v = v.contiguous();
    t.push_back(v);
  }
  comm.broadcast(t, 0);
}

std::vector<double> sum(Communicator& comm, std::vector<double> values) {
  if (comm.world_size() == 1 || values.empty()) return values;
  std::vector<torch::Tensor> t{torch::tensor(values, torch::kDouble)};
  comm.all_reduce_sum(t);
  auto a = t[0].accessor<double, 1>();
  for (size_t i = 0; i < values.size(); ++i) values[i] = a[static_cast<int64_t>(i)];
  return values;
}

double sum(Communicator& comm, double value) { return sum(comm, std::vector<double>{value})[0]; }

Shard shard(int64_t count, int64_t rank, int64_t world_size) {
  check(world_size >= 1 && rank >= 0 && rank < world_size,
        "shard: rank " + std::to_string(rank) + " is not in a world of " + std::to_string(world_size));
  const int64_t base = count / world_size, extra = count % world_size;
  Shard s;
  s.begin = rank * base + std::min(rank, extra);
  s.end = s.begin + base + (rank < extra ? 1 : 0);
  return s;
}

}  // namespace hoi::dist
