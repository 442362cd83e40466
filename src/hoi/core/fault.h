// Faults on demand, for the tests of what a kill or a NaN leaves behind (tests/fault_test.sh).
// Off unless the environment variable HOIGPT_FAULT holds specs, separated by commas:
//   kill@write#N   SIGKILL this process the N-th time a file has been written in full but not yet
//                  renamed into place (write_file_atomic: the moment a checkpoint is least whole)
//   nan@TERM#S     the loss term TERM (e.g. recon, t2hoi, contrastive) reads NaN at training step S
// A malformed spec is an error naming the variable.
#pragma once
#include <cstdint>
#include <string>

namespace hoi {

// Counts a pass through `point` ("write") and kills the process when a kill spec names this pass.
void fault_point(const std::string& point);
// True when a nan spec names `term` at `step`.
bool fault_nan(const std::string& term, int64_t step);

}  // namespace hoi
