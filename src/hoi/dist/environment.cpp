#include "hoi/dist/environment.h"

#include <cstdlib>

#include "hoi/core/error.h"
#include "hoi/core/whole_number.h"

namespace hoi::dist {

namespace {

int64_t integer(const Lookup& env, const std::string& name, int64_t lo, int64_t hi) {
  const auto v = env(name);
  check(v.has_value(), name + " is not set");
  const auto x = whole_number(*v);
  check(x && *x >= lo && *x <= hi,
        name + "='" + *v + "' is not a whole number from " + std::to_string(lo) + " to " + std::to_string(hi) +
            "; the launcher sets it (torchrun, srun, mpirun or `hoigpt launch`), or unset it to run one process");
  return *x;
}

}  // namespace

Lookup process_environment() {
  return [](const std::string& name) -> std::optional<std::string> {
    const char* v = std::getenv(name.c_str());
    if (v == nullptr) return std::nullopt;
    return std::string(v);
  };
}

std::string first_slurm_host(const std::string& nodelist) {
  // "prefix[a-b,c],other" -> prefix + a; "host1,host2" -> host1.
  const size_t comma = nodelist.find(',');
  const size_t bracket = nodelist.find('[');
  if (bracket == std::string::npos || (comma != std::string::npos && comma < bracket)) return nodelist.substr(0, comma);
  const size_t end = nodelist.find_first_of("-,]", bracket + 1);
  check(end != std::string::npos, "SLURM_JOB_NODELIST='" + nodelist + "' has an unclosed '['; set MASTER_ADDR");
  return nodelist.substr(0, bracket) + nodelist.substr(bracket + 1, end - bracket - 1);
}

Environment read_environment(const Lookup& env) {
  Environment e;
  constexpr int64_t kMaxWorld = 1 << 20;
  bool one_machine = false;
  if (env("WORLD_SIZE") || env("RANK")) {
    e.launcher = "torchrun";
    e.world_size = integer(env, "WORLD_SIZE", 1, kMaxWorld);
    e.rank = integer(env, "RANK", 0, e.world_size - 1);
    e.local_rank = env("LOCAL_RANK") ? integer(env, "LOCAL_RANK", 0, e.world_size - 1) : e.rank;
    if (env("LOCAL_WORLD_SIZE")) one_machine = integer(env, "LOCAL_WORLD_SIZE", 1, kMaxWorld) == e.world_size;
  } else if (env("SLURM_PROCID") && env("SLURM_NTASKS")) {
    e.launcher = "slurm";
    e.world_size = integer(env, "SLURM_NTASKS", 1, kMaxWorld);
    e.rank = integer(env, "SLURM_PROCID", 0, e.world_size - 1);
    e.local_rank = env("SLURM_LOCALID") ? integer(env, "SLURM_LOCALID", 0, e.world_size - 1) : 0;
    if (!env("MASTER_ADDR")) {
      const auto nodes = env("SLURM_STEP_NODELIST") ? env("SLURM_STEP_NODELIST") : env("SLURM_JOB_NODELIST");
      check(nodes.has_value() || e.world_size == 1,
            "Slurm set SLURM_PROCID but no SLURM_JOB_NODELIST; set MASTER_ADDR to the first node's host name");
      if (nodes) e.master_addr = first_slurm_host(*nodes);
    }
  } else if (env("OMPI_COMM_WORLD_RANK") && env("OMPI_COMM_WORLD_SIZE")) {
    e.launcher = "mpi";
    e.world_size = integer(env, "OMPI_COMM_WORLD_SIZE", 1, kMaxWorld);
    e.rank = integer(env, "OMPI_COMM_WORLD_RANK", 0, e.world_size - 1);
    e.local_rank =
        env("OMPI_COMM_WORLD_LOCAL_RANK") ? integer(env, "OMPI_COMM_WORLD_LOCAL_RANK", 0, e.world_size - 1) : 0;
    one_machine =
        env("OMPI_COMM_WORLD_LOCAL_SIZE") && integer(env, "OMPI_COMM_WORLD_LOCAL_SIZE", 1, kMaxWorld) == e.world_size;
    check(env("MASTER_ADDR").has_value() || one_machine || e.world_size == 1,
          "mpirun over several machines: export MASTER_ADDR (rank 0's host name) with mpirun -x MASTER_ADDR");
  }
  if (const auto a = env("MASTER_ADDR")) {
    check(!a->empty(), "MASTER_ADDR is empty; set it to rank 0's host name or address");
    e.master_addr = *a;
  } else if (e.launcher == "torchrun" && e.world_size > 1 && !one_machine && e.rank != e.local_rank) {
    throw Error(
        "MASTER_ADDR is not set; set it to rank 0's host name (torchrun --rdzv-endpoint or --master-addr sets it)");
  }
  if (env("MASTER_PORT")) e.master_port = static_cast<int>(integer(env, "MASTER_PORT", 1, 65535));
  if (env("HOIGPT_DIST_TIMEOUT")) e.timeout_s = integer(env, "HOIGPT_DIST_TIMEOUT", 1, 7 * 24 * 3600);
  return e;
}

}  // namespace hoi::dist
