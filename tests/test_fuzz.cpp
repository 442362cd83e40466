// Replays every fuzz target's committed inputs (tests/fuzz/<reader>/) through the normal build:
// the seeds, and the inputs that once crashed a reader. Each is read or rejected with hoi::Error;
// any other exception fails. Seeds named valid_* must be read without an error, so each reader is
// known to accept the kind of file it is fuzzed from.
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <sstream>

#include "fuzz/readers.h"
#include "hoi/core/error.h"

namespace fs = std::filesystem;

namespace {

fs::path inputs_of(const std::string& reader) { return fs::path(HOIGPT_TEST_SOURCE_DIR) / "fuzz" / reader; }

std::string bytes_of(const fs::path& p) {
  std::ifstream in(p, std::ios::binary);
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

}  // namespace

TEST(Fuzz, EveryReaderHasAValidSeed) {
  for (const auto& r : hoi::fuzz::readers()) {
    int valid = 0;
    if (fs::is_directory(inputs_of(r.name)))
      for (const auto& e : fs::directory_iterator(inputs_of(r.name)))
        valid += e.path().filename().string().rfind("valid_", 0) == 0;
    EXPECT_GT(valid, 0) << "tests/fuzz/" << r.name << " has no valid_* seed";
  }
}

TEST(Fuzz, CommittedInputsAreReadOrRejectedCleanly) {
  int replayed = 0;
  for (const auto& r : hoi::fuzz::readers()) {
    if (!fs::is_directory(inputs_of(r.name))) continue;
    for (const auto& e : fs::directory_iterator(inputs_of(r.name))) {
      const auto name = e.path().filename().string();
      const bool valid = name.rfind("valid_", 0) == 0;
      try {
        r.read(bytes_of(e.path()));
      } catch (const hoi::Error& err) {
        EXPECT_FALSE(valid) << r.name << "/" << name << " was rejected: " << err.what();
        EXPECT_FALSE(std::string(err.what()).empty()) << r.name << "/" << name;
      } catch (const std::exception& err) {
        ADD_FAILURE() << r.name << "/" << name << " escaped as a non-hoi exception: " << err.what();
      }
      ++replayed;
    }
  }
  EXPECT_GT(replayed, static_cast<int>(hoi::fuzz::readers().size()));
}

TEST(Fuzz, SplitPartsCutsAtTheSeparator) {
  using hoi::fuzz::split_parts;
  EXPECT_EQ(split_parts("a\n=====\nb", 2), (std::vector<std::string>{"a", "b"}));
  EXPECT_EQ(split_parts("a", 2), (std::vector<std::string>{"a", ""}));
  EXPECT_EQ(split_parts("a\n=====\nb\n=====\nc", 2), (std::vector<std::string>{"a", "b\n=====\nc"}));
  EXPECT_THROW(hoi::fuzz::reader("nope"), hoi::Error);
}
