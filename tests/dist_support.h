// Multi-process tests on loopback: the test binary starts copies of itself as the ranks of a job
// (torchrun's variables set), each running only the worker test of a scenario. A worker test is
// skipped unless HOIGPT_TEST_SCENARIO names it.
#pragma once
#include <gtest/gtest.h>

#include <sys/wait.h>
#include <unistd.h>

#include <cstdlib>
#include <map>
#include <string>
#include <vector>

#include "hoi/dist/launch.h"

namespace hoi::test_support {

// The scenario this process was started for, or "" in the parent.
inline std::string dist_scenario() {
  const char* s = std::getenv("HOIGPT_TEST_SCENARIO");
  return s ? s : "";
}

// Starts `world` ranks of this binary running the tests `filter` with HOIGPT_TEST_SCENARIO =
// `scenario` and `env`, waits for all, and returns each rank's exit status (128 + signal).
inline std::vector<int> run_ranks(int world, const std::string& filter, const std::string& scenario,
                                  const std::map<std::string, std::string>& env = {}) {
  const int port = hoi::dist::free_port();
  std::vector<pid_t> pids;
  for (int r = 0; r < world; ++r) {
    const pid_t pid = ::fork();
    if (pid == 0) {
      ::setenv("RANK", std::to_string(r).c_str(), 1);
      ::setenv("LOCAL_RANK", std::to_string(r).c_str(), 1);
      ::setenv("WORLD_SIZE", std::to_string(world).c_str(), 1);
      ::setenv("MASTER_ADDR", "127.0.0.1", 1);
      ::setenv("MASTER_PORT", std::to_string(port).c_str(), 1);
      ::setenv("HOIGPT_TEST_SCENARIO", scenario.c_str(), 1);
      for (const auto& [k, v] : env) ::setenv(k.c_str(), v.c_str(), 1);
      const std::string f = "--gtest_filter=" + filter;
      char* argv[] = {const_cast<char*>("/proc/self/exe"), const_cast<char*>(f.c_str()), nullptr};
      ::execv("/proc/self/exe", argv);
      ::_exit(127);
    }
    pids.push_back(pid);
  }
  std::vector<int> codes;
  for (pid_t p : pids) {
    int status = 0;
    ::waitpid(p, &status, 0);
    codes.push_back(WIFEXITED(status) ? WEXITSTATUS(status) : 128 + WTERMSIG(status));
  }
  return codes;
}

}  // namespace hoi::test_support
