// Writes a whole file through a temporary name and a rename, so a crash or a full disk never
// leaves a half-written picture or .glb where a finished one is expected.
#pragma once
#include <cstdint>
#include <string>
#include <vector>

namespace hoi::render {

// Writes `bytes` to `path` atomically; throws hoi::Error naming `what` and the path on failure.
void write_file_atomically(const std::string& path, const std::vector<uint8_t>& bytes,
                           const std::string& what);

}  // namespace hoi::render
