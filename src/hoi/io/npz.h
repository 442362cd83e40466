// numpy's `.npz` archives (np.savez / np.savez_compressed; GRAB ships its sequences so): a zip
// file of `.npy` members, stored or deflated, with zip64 records for large members and a CRC-32
// check of every member. Deflate needs zlib (HOIGPT_HAVE_ZLIB); stored members never do.
#pragma once
#include <string>
#include <utility>
#include <vector>

#include "hoi/io/pickle.h"

namespace hoi::io {

struct NpzFile {
  std::vector<std::pair<std::string, PyValue>> arrays;  // "name.npy" members by name, archive order
  std::vector<std::string> other_members;               // members not ending in ".npy" (not read)
  std::string source;                                   // the file, for error messages

  bool has(const std::string& name) const;
  // The member `name` (without ".npy"); throws hoi::Error naming the file and the members it has.
  const PyValue& at(const std::string& name) const;
  std::vector<std::string> names() const;
};

NpzFile parse_npz(const std::string& bytes, const std::string& source);
NpzFile load_npz(const std::string& path);

// An archive of `arrays` as numpy writes it: Array values as numeric `.npy` members, any other
// value as a 0-d object array (pickled). `compress` deflates (np.savez_compressed; needs zlib),
// otherwise members are stored (np.savez). Members must stay under 4 GiB.
std::string serialize_npz(const std::vector<std::pair<std::string, PyValue>>& arrays, bool compress);
void save_npz(const std::string& path, const std::vector<std::pair<std::string, PyValue>>& arrays,
              bool compress);  // written atomically

// Whether deflated members can be read and written (zlib was found at build time).
bool npz_deflate_available();

}  // namespace hoi::io
