// Temporary file + rename, the one way the render module puts files on disk.
#include "hoi/render/atomic_file.h"

#include <unistd.h>

#include <cerrno>
#include <cstdio>
#include <cstring>
#include <filesystem>

#include "hoi/core/error.h"

namespace hoi::render {

void write_file_atomically(const std::string& path, const std::vector<uint8_t>& bytes,
                           const std::string& what) {
  check(!path.empty(), what + ": the output path is empty; pass a file name");
  const std::string tmp = path + ".tmp" + std::to_string(::getpid());
  std::FILE* f = std::fopen(tmp.c_str(), "wb");
  if (!f)
    throw Error(what + ": cannot write '" + path + "' (" + std::strerror(errno) +
                "); check that its folder exists and is writable");
  bool ok = bytes.empty() || std::fwrite(bytes.data(), 1, bytes.size(), f) == bytes.size();
  int err = ok ? 0 : errno;
  if (std::fclose(f) != 0 && ok) {
    ok = false;
    err = errno;
  }
  if (!ok) {
    std::remove(tmp.c_str());
    throw Error(what + ": writing '" + path + "' failed (" + std::strerror(err) +
                "); check the free disk space");
  }
  std::error_code ec;
  std::filesystem::rename(tmp, path, ec);
  if (ec) {
    std::remove(tmp.c_str());
    throw Error(what + ": cannot move the finished file to '" + path + "' (" + ec.message() +
                "); check that the path is not a folder and is writable");
  }
}

}  // namespace hoi::render
