// `hoigpt launch --nproc N -- <command>`: N local processes of one command with the variables
// torchrun sets (RANK, WORLD_SIZE, LOCAL_RANK, LOCAL_WORLD_SIZE, MASTER_ADDR, MASTER_PORT), for
// users without a launcher. When one process fails, the others are stopped.
#pragma once
#include <cstdint>
#include <iosfwd>
#include <string>
#include <vector>

namespace hoi::dist {

struct LaunchOptions {
  int64_t nproc = 2;                      // processes to start on this machine
  std::string master_addr = "127.0.0.1";  // the rendezvous address they are given
  int master_port = 0;                    // its port; 0 = a free one this machine picks
  double grace_s = 10;                    // seconds between SIGTERM and SIGKILL for the others after a failure
};

// Starts `command` (argv[0] found on PATH, or a path) nproc times and waits for all. Returns 0
// when every process exits 0; else the first failure's exit status (128 + signal for a signal),
// after stopping the others. Throws hoi::Error when a process cannot be started.
int launch(const std::vector<std::string>& command, const LaunchOptions& options, std::ostream& log);

// A TCP port on `addr` that nothing listens on right now.
int free_port(const std::string& addr = "127.0.0.1");

}  // namespace hoi::dist
