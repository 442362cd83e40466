// What an importer of a captured data set reports (`data import arctic` / `grab`).
#pragma once

#include <cstdint>
#include <map>
#include <string>
#include <vector>

namespace hoi::importers {

struct ImportReport {
  int64_t sequences = 0;
  std::vector<std::string> objects;         // library names of the imported objects ("arctic_box" …)
  std::string up;                           // the up axis used (estimated or given)
  std::vector<std::string> warnings;        // what is approximate or suspect
  std::map<std::string, int64_t> splits;    // sequences per split
};

}  // namespace hoi::importers
