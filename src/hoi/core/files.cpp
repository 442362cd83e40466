#include "hoi/core/files.h"

#include <unistd.h>
#include <cerrno>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <random>
#include <sstream>

#include "hoi/core/error.h"
#include "hoi/core/fault.h"

namespace hoi {

std::string read_file(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw Error("cannot open '" + path + "' for reading: check the path and permissions");
  std::ostringstream ss;
  ss << in.rdbuf();
  if (in.bad()) throw Error("error while reading '" + path + "'");
  return ss.str();
}

void write_file_atomic(const std::string& path, const std::string& bytes) {
  namespace fs = std::filesystem;
  fs::path target(path);
  if (target.has_parent_path() && !fs::exists(target.parent_path())) {
    std::error_code ec;
    fs::create_directories(target.parent_path(), ec);
    if (ec)
      throw Error("cannot write '" + path + "': cannot create its folder '" + target.parent_path().string() +
                  "': " + ec.message());
  }
  std::random_device rd;
  std::string tmp = path + ".tmp." + std::to_string(::getpid()) + "." + std::to_string(rd());
  FILE* f = std::fopen(tmp.c_str(), "wb");
  if (!f)
    throw Error("cannot write '" + path + "': cannot open '" + tmp +
                "' for writing; check that the folder exists and is writable");
  // The first failure's errno names the cause (No space left on device, File too large, …).
  int err = 0;
  auto step = [&](bool fine) {
    if (!fine && err == 0) err = errno != 0 ? errno : EIO;
  };
  errno = 0;
  step(std::fwrite(bytes.data(), 1, bytes.size(), f) == bytes.size());
  step(std::fflush(f) == 0);
  step(::fsync(::fileno(f)) == 0);
  step(std::fclose(f) == 0);
  if (err != 0) {
    std::remove(tmp.c_str());
    throw Error("writing '" + path + "' failed: " + std::strerror(err) +
                "; free disk space (or raise the file-size limit) and retry; the previous file, if any, is untouched");
  }
  fault_point("write");
  std::error_code ec;
  fs::rename(tmp, target, ec);
  if (ec) {
    std::remove(tmp.c_str());
    throw Error("cannot move '" + tmp + "' to '" + path + "': " + ec.message());
  }
}

void write_folder_atomic(const std::string& dir, const std::function<void(const std::string& partial)>& fill) {
  namespace fs = std::filesystem;
  fs::path final_dir(dir);
  if (final_dir.filename().empty()) final_dir = final_dir.parent_path();
  if (final_dir.empty()) throw Error("'" + dir + "' names no folder; give a path for the folder to write");
  const std::string partial = final_dir.string() + ".partial";
  fs::remove_all(partial);
  try {
    fill(partial);
    fs::rename(partial, final_dir);
  } catch (...) {
    std::error_code ec;
    fs::remove_all(partial, ec);
    throw;
  }
}

}  // namespace hoi
