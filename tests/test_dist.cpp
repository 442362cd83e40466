// The distributed layer: the launchers' variables, the shards, and c10d collectives between
// processes of this binary on loopback (broadcast, sums, gathers, a dead rank and a silent one).
#include <gtest/gtest.h>
#include <torch/torch.h>

#include <chrono>
#include <csignal>
#include <fstream>
#include <map>
#include <set>
#include <thread>

#include "dist_support.h"
#include "hoi/core/error.h"
#include "hoi/dist/communicator.h"
#include "hoi/dist/environment.h"
#include "hoi/dist/launch.h"
#include "test_support.h"

using namespace hoi;
using test_support::message_of;

namespace {

dist::Lookup vars(std::map<std::string, std::string> m) {
  return [m](const std::string& k) -> std::optional<std::string> {
    auto it = m.find(k);
    if (it == m.end()) return std::nullopt;
    return it->second;
  };
}

}  // namespace

TEST(DistEnvironment, ReadsTorchrunSlurmAndOpenMpi) {
  auto none = dist::read_environment(vars({}));
  EXPECT_EQ(none.world_size, 1);
  EXPECT_FALSE(none.distributed());
  EXPECT_EQ(none.launcher, "none");

  auto t = dist::read_environment(vars(
      {{"RANK", "3"}, {"WORLD_SIZE", "8"}, {"LOCAL_RANK", "1"}, {"MASTER_ADDR", "node7"}, {"MASTER_PORT", "29411"}}));
  EXPECT_EQ(t.launcher, "torchrun");
  EXPECT_EQ(t.rank, 3);
  EXPECT_EQ(t.world_size, 8);
  EXPECT_EQ(t.local_rank, 1);
  EXPECT_EQ(t.master_addr, "node7");
  EXPECT_EQ(t.master_port, 29411);

  auto s = dist::read_environment(vars({{"SLURM_PROCID", "5"},
                                        {"SLURM_NTASKS", "6"},
                                        {"SLURM_LOCALID", "2"},
                                        {"SLURM_JOB_NODELIST", "gpu[03-05,07],cpu1"}}));
  EXPECT_EQ(s.launcher, "slurm");
  EXPECT_EQ(s.rank, 5);
  EXPECT_EQ(s.world_size, 6);
  EXPECT_EQ(s.local_rank, 2);
  EXPECT_EQ(s.master_addr, "gpu03");
  EXPECT_EQ(s.master_port, 29500);

  auto m = dist::read_environment(vars({{"OMPI_COMM_WORLD_RANK", "1"},
                                        {"OMPI_COMM_WORLD_SIZE", "2"},
                                        {"OMPI_COMM_WORLD_LOCAL_RANK", "1"},
                                        {"OMPI_COMM_WORLD_LOCAL_SIZE", "2"},
                                        {"HOIGPT_DIST_TIMEOUT", "42"}}));
  EXPECT_EQ(m.launcher, "mpi");
  EXPECT_EQ(m.rank, 1);
  EXPECT_EQ(m.master_addr, "127.0.0.1");
  EXPECT_EQ(m.timeout_s, 42);

  EXPECT_EQ(dist::first_slurm_host("a1,a2"), "a1");
  EXPECT_EQ(dist::first_slurm_host("node[12,14]"), "node12");
  EXPECT_EQ(dist::first_slurm_host("solo"), "solo");
}

TEST(DistEnvironment, MalformedVariablesNameTheVariable) {
  EXPECT_NE(message_of([] {
              dist::read_environment(vars({{"RANK", "2"}, {"WORLD_SIZE", "2"}}));
            }).find("RANK='2'"),
            std::string::npos);
  EXPECT_NE(message_of([] {
              dist::read_environment(vars({{"RANK", "0"}, {"WORLD_SIZE", "two"}}));
            }).find("WORLD_SIZE"),
            std::string::npos);
  EXPECT_NE(message_of([] {
              dist::read_environment(vars({{"RANK", "0"}, {"WORLD_SIZE", "2"}, {"MASTER_PORT", "70000"}}));
            }).find("MASTER_PORT"),
            std::string::npos);
  EXPECT_NE(message_of([] {
              dist::read_environment(vars(
                  {{"OMPI_COMM_WORLD_RANK", "0"}, {"OMPI_COMM_WORLD_SIZE", "4"}, {"OMPI_COMM_WORLD_LOCAL_SIZE", "2"}}));
            }).find("MASTER_ADDR"),
            std::string::npos);
}

TEST(DistShard, ShardsAreDisjointAndCoverTheBatch) {
  for (int64_t count : {0, 1, 7, 16, 33})
    for (int64_t world : {1, 2, 3, 5}) {
      std::vector<int> seen(static_cast<size_t>(count), 0);
      int64_t lo = count, hi = 0, prev_end = 0;
      for (int64_t r = 0; r < world; ++r) {
        const auto s = dist::shard(count, r, world);
        EXPECT_EQ(s.begin, prev_end) << "rank order";
        prev_end = s.end;
        lo = std::min(lo, s.size());
        hi = std::max(hi, s.size());
        for (int64_t i = s.begin; i < s.end; ++i) ++seen[static_cast<size_t>(i)];
      }
      EXPECT_EQ(prev_end, count);
      EXPECT_LE(hi - lo, 1);
      for (int v : seen) EXPECT_EQ(v, 1);
    }
  EXPECT_NE(message_of([] { dist::shard(4, 2, 2); }).find("rank 2"), std::string::npos);
}

TEST(DistLocal, OneProcessIsTheSameCodeWithNothingToDo) {
  auto comm = dist::local();
  EXPECT_EQ(comm->world_size(), 1);
  EXPECT_TRUE(comm->main());
  torch::nn::Linear lin(3, 2);
  auto before = lin->weight.clone();
  dist::broadcast_module(*comm, *lin);
  EXPECT_TRUE(torch::equal(before, lin->weight));
  EXPECT_DOUBLE_EQ(dist::sum(*comm, 2.5), 2.5);
}

// ---- the ranks' side ------------------------------------------------------------------------

namespace {

std::shared_ptr<dist::Communicator> join() { return dist::connect(dist::read_environment()); }

}  // namespace

TEST(DistWorker, Collectives) {
  if (test_support::dist_scenario() != "collectives") GTEST_SKIP() << "run by DistProcesses.CollectivesAgree";
  auto comm = join();
  const int64_t r = comm->rank(), n = comm->world_size();
  ASSERT_EQ(n, 2);
  EXPECT_EQ(comm->backend(), "gloo");
  // Differently seeded modules become rank 0's.
  torch::manual_seed(100 + static_cast<uint64_t>(r));
  torch::nn::Sequential net(torch::nn::Linear(4, 8), torch::nn::BatchNorm1d(8), torch::nn::Linear(8, 2));
  dist::broadcast_module(*comm, *net);
  torch::manual_seed(100);
  torch::nn::Sequential ref(torch::nn::Linear(4, 8), torch::nn::BatchNorm1d(8), torch::nn::Linear(8, 2));
  auto p = net->parameters(), q = ref->parameters();
  for (size_t i = 0; i < p.size(); ++i) EXPECT_TRUE(torch::equal(p[i], q[i])) << "parameter " << i;
  // Sums of tensors of several dtypes and sizes, each summed on its own.
  std::vector<torch::Tensor> t{torch::full({3}, static_cast<float>(r + 1)), torch::arange(5, torch::kLong) * (r + 1),
                               torch::full({2, 2}, 0.5 * static_cast<double>(r), torch::kDouble)};
  comm->all_reduce_sum(t);
  EXPECT_TRUE(torch::allclose(t[0], torch::full({3}, 3.0f)));
  EXPECT_TRUE(torch::equal(t[1], torch::arange(5, torch::kLong) * 3));
  EXPECT_TRUE(torch::allclose(t[2], torch::full({2, 2}, 0.5, torch::kDouble)));
  auto s = dist::sum(*comm, {1.0, static_cast<double>(r)});
  EXPECT_DOUBLE_EQ(s[0], 2.0);
  EXPECT_DOUBLE_EQ(s[1], 1.0);
  // Gathers in rank order.
  auto g = comm->all_gather(torch::full({2}, static_cast<float>(10 * r)));
  ASSERT_EQ(g.size(), 2u);
  EXPECT_EQ(g[1][0].item<float>(), 10.0f);
  // Gradients summed over ranks.
  net->zero_grad();
  net->forward(torch::ones({4, 4}) * static_cast<float>(r + 1)).sum().backward();
  auto local = net->parameters()[0].grad().clone();
  dist::sum_gradients(*comm, *net);
  auto both = comm->all_gather(local);
  EXPECT_TRUE(torch::allclose(net->parameters()[0].grad(), both[0] + both[1]));
  // A map of named tensors takes rank 0's values; different names are refused.
  std::map<std::string, torch::Tensor> named{{"m.a", torch::full({2}, static_cast<float>(r))}, {"t", torch::tensor(r)}};
  dist::broadcast_tensors(*comm, named);
  EXPECT_EQ(named.at("m.a")[1].item<float>(), 0.0f);
  std::map<std::string, torch::Tensor> odd{{r == 0 ? "x" : "y", torch::zeros({1})}};
  EXPECT_NE(message_of([&] { dist::broadcast_tensors(*comm, odd); }).find("different training states"),
            std::string::npos);
  comm->barrier();
}

TEST(DistWorker, PeerStops) {
  const auto scenario = test_support::dist_scenario();
  if (scenario != "dies" && scenario != "silent") GTEST_SKIP() << "run by DistProcesses.*";
  auto comm = join();
  comm->barrier();
  if (comm->rank() == 1) {
    if (scenario == "dies") ::raise(SIGKILL);
    std::this_thread::sleep_for(std::chrono::seconds(8));  // longer than the test's timeout
    return;
  }
  const auto t0 = std::chrono::steady_clock::now();
  std::vector<torch::Tensor> t{torch::ones({1000})};
  const auto msg = message_of([&] { comm->all_reduce_sum(t); });
  const double s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  EXPECT_NE(msg.find("rank 0 of 2: the all-reduce failed"), std::string::npos) << msg;
  EXPECT_LT(s, 6.0) << msg;
  std::ofstream(std::getenv("HOIGPT_TEST_OUT")) << msg << "\n" << s << "\n";
}

// ---- the parent's side ----------------------------------------------------------------------

TEST(DistProcesses, CollectivesAgree) {
  if (!dist::gloo_available()) GTEST_SKIP() << "this LibTorch has no c10d Gloo";
  const auto codes = test_support::run_ranks(2, "DistWorker.Collectives", "collectives");
  EXPECT_EQ(codes, (std::vector<int>{0, 0}));
}

TEST(DistProcesses, HoigptLaunchStartsTheRanks) {
  if (!dist::gloo_available()) GTEST_SKIP() << "this LibTorch has no c10d Gloo";
  ::setenv("HOIGPT_TEST_SCENARIO", "collectives", 1);
  std::ostringstream log;
  dist::LaunchOptions o;
  o.nproc = 2;
  const int code = dist::launch({"/proc/self/exe", "--gtest_filter=DistWorker.Collectives"}, o, log);
  ::unsetenv("HOIGPT_TEST_SCENARIO");
  EXPECT_EQ(code, 0) << log.str();
  // A failing rank's status comes back and the others are stopped.
  o.grace_s = 1;
  EXPECT_EQ(dist::launch({"/bin/sh", "-c", "if [ \"$RANK\" = 1 ]; then exit 3; fi; sleep 30"}, o, log), 3);
  EXPECT_NE(log.str().find("rank 1 of 2 failed (exit status 3)"), std::string::npos) << log.str();
  EXPECT_NE(message_of([&] { dist::launch({}, o, log); }).find("give the command"), std::string::npos);
}

TEST(DistProcesses, ADeadOrSilentRankEndsTheOtherWithAnError) {
  if (!dist::gloo_available()) GTEST_SKIP() << "this LibTorch has no c10d Gloo";
  const auto dir = test_support::scratch_dir("dist", "peer");
  for (const std::string scenario : {"dies", "silent"}) {
    const auto out = (dir / (scenario + ".txt")).string();
    const auto codes = test_support::run_ranks(2, "DistWorker.PeerStops", scenario,
                                               {{"HOIGPT_DIST_TIMEOUT", "3"}, {"HOIGPT_TEST_OUT", out}});
    EXPECT_EQ(codes[0], 0) << scenario << ": rank 0 must report the failure and go on";
    std::ifstream in(out);
    std::string line;
    std::getline(in, line);
    EXPECT_NE(line.find("failed"), std::string::npos) << scenario;
  }
}
