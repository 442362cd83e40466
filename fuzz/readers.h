// Every reader of outside bytes, each as one function of a byte string: the fuzz targets
// (fuzz/fuzz_main.cpp, one libFuzzer program per reader) and the replay test (tests/test_fuzz.cpp)
// run the same list. A reader may reject its input with hoi::Error; any other exception, a
// crash or a sanitizer report is a defect.
#pragma once
#include <string>
#include <vector>

namespace hoi::fuzz {

struct Reader {
  std::string name;   // fuzz_<name>, tests/fuzz/<name>/
  std::string reads;  // what the bytes are, in a few words
  void (*read)(const std::string& bytes);
};

// The readers, in a fixed order.
const std::vector<Reader>& readers();
// The reader `name`, or a hoi::Error listing the names.
const Reader& reader(const std::string& name);

// Inputs made of several files hold them one after another, each part ending at this line.
inline constexpr const char* kPartSeparator = "\n=====\n";
// `bytes` cut at kPartSeparator into `parts` pieces (the last one takes the rest; missing ones are empty).
std::vector<std::string> split_parts(const std::string& bytes, int parts);

}  // namespace hoi::fuzz
