#include "hoi/dist/launch.h"

#include <arpa/inet.h>
#include <netinet/in.h>
#include <sys/socket.h>
#include <sys/wait.h>
#include <unistd.h>
#include <csignal>

#include <chrono>
#include <cstring>
#include <ostream>
#include <thread>

#include "hoi/core/error.h"

namespace hoi::dist {

int free_port(const std::string& addr) {
  const int fd = ::socket(AF_INET, SOCK_STREAM, 0);
  check(fd >= 0, std::string("launch: cannot open a socket (") + std::strerror(errno) + ")");
  sockaddr_in a{};
  a.sin_family = AF_INET;
  a.sin_port = 0;
  if (::inet_pton(AF_INET, addr.c_str(), &a.sin_addr) != 1) a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  socklen_t len = sizeof(a);
  const bool ok = ::bind(fd, reinterpret_cast<sockaddr*>(&a), sizeof(a)) == 0 &&
                  ::getsockname(fd, reinterpret_cast<sockaddr*>(&a), &len) == 0;
  ::close(fd);
  check(ok, "launch: no free port on " + addr + "; pass --master-port");
  return ntohs(a.sin_port);
}

int launch(const std::vector<std::string>& command, const LaunchOptions& o, std::ostream& log) {
  check(!command.empty(), "launch: give the command to run after --, e.g. hoigpt launch --nproc 2 -- hoigpt train …");
  check(o.nproc >= 1 && o.nproc <= 1024, "launch: --nproc " + std::to_string(o.nproc) + " must be from 1 to 1024");
  const int port = o.master_port > 0 ? o.master_port : free_port(o.master_addr);
  std::vector<pid_t> pids;
  auto stop_all = [&](int sig) {
    for (pid_t p : pids)
      if (p > 0) ::kill(p, sig);
  };
  for (int64_t r = 0; r < o.nproc; ++r) {
    const pid_t pid = ::fork();
    if (pid < 0) {
      stop_all(SIGTERM);
      throw Error(std::string("launch: cannot start process ") + std::to_string(r) + " (" + std::strerror(errno) + ")");
    }
    if (pid == 0) {
      ::setenv("RANK", std::to_string(r).c_str(), 1);
      ::setenv("LOCAL_RANK", std::to_string(r).c_str(), 1);
      ::setenv("WORLD_SIZE", std::to_string(o.nproc).c_str(), 1);
      ::setenv("LOCAL_WORLD_SIZE", std::to_string(o.nproc).c_str(), 1);
      ::setenv("MASTER_ADDR", o.master_addr.c_str(), 1);
      ::setenv("MASTER_PORT", std::to_string(port).c_str(), 1);
      std::vector<char*> argv;
      for (const auto& a : command) argv.push_back(const_cast<char*>(a.c_str()));
      argv.push_back(nullptr);
      ::execvp(argv[0], argv.data());
      const std::string msg = "launch: cannot run '" + command[0] + "' (" + std::strerror(errno) + ")\n";
      (void)!::write(2, msg.data(), msg.size());
      ::_exit(127);
    }
    pids.push_back(pid);
  }
  log << "launch: " << o.nproc << " processes of '" << command[0] << "', rendezvous at " << o.master_addr << ":" << port
      << "\n";
  int result = 0;
  size_t running = pids.size();
  bool stopping = false;
  auto deadline = std::chrono::steady_clock::time_point::max();
  while (running > 0) {
    int status = 0;
    const pid_t pid = ::waitpid(-1, &status, stopping ? WNOHANG : 0);
    if (pid == 0) {  // stopping: the others are still going
      if (std::chrono::steady_clock::now() > deadline) {
        stop_all(SIGKILL);
        deadline = std::chrono::steady_clock::time_point::max();
      }
      std::this_thread::sleep_for(std::chrono::milliseconds(50));
      continue;
    }
    if (pid < 0) {
      if (errno == EINTR) continue;
      break;
    }
    size_t rank = 0;
    while (rank < pids.size() && pids[rank] != pid) ++rank;
    if (rank == pids.size()) continue;
    pids[rank] = -1;
    --running;
    const int code = WIFEXITED(status) ? WEXITSTATUS(status) : 128 + (WIFSIGNALED(status) ? WTERMSIG(status) : 0);
    if (code != 0 && result == 0) {
      result = code;
      log << "launch: rank " << rank << " of " << o.nproc << " failed ("
          << (WIFSIGNALED(status) ? std::string("signal ") + ::strsignal(WTERMSIG(status))
                                  : "exit status " + std::to_string(code))
          << "); stopping the other ranks\n";
      stop_all(SIGTERM);
      stopping = true;
      deadline = std::chrono::steady_clock::now() + std::chrono::milliseconds(static_cast<int64_t>(o.grace_s * 1000));
    }
  }
  return result;
}

}  // namespace hoi::dist
