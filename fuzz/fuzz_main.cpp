// One libFuzzer program per reader of fuzz/readers.h, named by HOIGPT_FUZZ_READER at compile
// time. A rejected input (hoi::Error) is a normal outcome; anything else escapes and libFuzzer
// reports it as a crash, with the input saved.
#include <cstddef>
#include <cstdint>
#include <string>

#include "fuzz/readers.h"
#include "hoi/core/error.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  static const auto& target = hoi::fuzz::reader(HOIGPT_FUZZ_READER);
  try {
    target.read(std::string(reinterpret_cast<const char*>(data), size));
  } catch (const hoi::Error&) {}
  return 0;
}
