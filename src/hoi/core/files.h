// Whole files in and out: what every reader and writer of the project (safetensors, PNG, glTF,
// JSON) builds on. Writes are atomic, so a stop or a full disk never leaves half a file.
#pragma once
#include <functional>
#include <string>

namespace hoi {

// Writes `bytes` to `path` atomically: temp file in the same folder + fsync + rename; creates the
// folder when missing. Throws hoi::Error naming the path (and the previous file stays intact).
void write_file_atomic(const std::string& path, const std::string& bytes);
// Builds folder `dir` whole or not at all: `fill` writes into the sibling "<dir>.partial" (emptied
// first), which is renamed to `dir` when `fill` returns; when either throws, the partial folder is
// removed and the error passes on. "out/" names the folder "out"; a path that names no folder ("")
// throws hoi::Error. `dir` itself must not exist yet (the caller's check, with its own message).
void write_folder_atomic(const std::string& dir, const std::function<void(const std::string& partial)>& fill);
// Whole file as bytes; throws hoi::Error naming the file when it cannot be read.
std::string read_file(const std::string& path);

}  // namespace hoi
