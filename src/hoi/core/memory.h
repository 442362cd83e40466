// Process-wide allocator setting for tensor-heavy programs (the CLI, the benchmarks).
#pragma once

namespace hoi {

// Tells glibc to keep freed large blocks in the process instead of returning each to the kernel
// and page-faulting it back on the next allocation: measured to slow batched hand skinning
// (B = 256) from ~10 ms to 150-350 ms per call. Call once at start-up.
void keep_freed_memory();

}  // namespace hoi
