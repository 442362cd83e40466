// Whole files in and out: what every reader and writer of the project (safetensors, PNG, glTF,
// JSON) builds on. Writes are atomic, so a stop or a full disk never leaves half a file.
#pragma once
#include <string>

namespace hoi {

// Writes `bytes` to `path` atomically: temp file in the same folder + fsync + rename; creates the
// folder when missing. Throws hoi::Error naming the path (and the previous file stays intact).
void write_file_atomic(const std::string& path, const std::string& bytes);
// Whole file as bytes; throws hoi::Error naming the file when it cannot be read.
std::string read_file(const std::string& path);

}  // namespace hoi
