// Where this process sits in a distributed job, read from the variables the launchers set:
// torchrun's (RANK, WORLD_SIZE, LOCAL_RANK, MASTER_ADDR, MASTER_PORT, and `hoigpt launch`'s, which
// are the same), Slurm's srun (SLURM_PROCID, SLURM_NTASKS, SLURM_LOCALID, the first host of
// SLURM_STEP_NODELIST / SLURM_JOB_NODELIST) and Open MPI's mpirun (OMPI_COMM_WORLD_RANK, _SIZE,
// _LOCAL_RANK). No variables: one process alone.
#pragma once
#include <cstdint>
#include <functional>
#include <optional>
#include <string>

namespace hoi::dist {

struct Environment {
  int64_t rank = 0;                       // this process among all of the job's
  int64_t world_size = 1;                 // processes in the job
  int64_t local_rank = 0;                 // this process among those on its machine (its GPU index)
  std::string master_addr = "127.0.0.1";  // where rank 0 serves the rendezvous store
  int master_port = 29500;                // its TCP port
  std::string launcher = "none";          // "torchrun", "slurm", "mpi" or "none": which variables were read
  int64_t timeout_s = 1800;               // HOIGPT_DIST_TIMEOUT: seconds a collective waits for the others

  bool distributed() const { return world_size > 1; }
};

// A variable lookup: the name's value, or nullopt when unset (tests pass their own).
using Lookup = std::function<std::optional<std::string>(const std::string&)>;
Lookup process_environment();

// Reads the variables; throws hoi::Error naming the variable and the fix when one is malformed
// (not a number, RANK >= WORLD_SIZE, a port out of range) or MASTER_ADDR is missing on a
// multi-machine job.
Environment read_environment(const Lookup& lookup = process_environment());

// The first host of a Slurm node list: "gpu[03-05,07],cpu1" -> "gpu03".
std::string first_slurm_host(const std::string& nodelist);

}  // namespace hoi::dist
