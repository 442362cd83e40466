// The one main() of every benchmark program: the CLI's allocator setting, then Google Benchmark.
#include <benchmark/benchmark.h>

#include "hoi/core/memory.h"

int main(int argc, char** argv) {
  hoi::keep_freed_memory();
  benchmark::Initialize(&argc, argv);
  if (benchmark::ReportUnrecognizedArguments(argc, argv)) return 1;
  benchmark::RunSpecifiedBenchmarks();
  benchmark::Shutdown();
  return 0;
}
