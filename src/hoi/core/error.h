// The one exception type of hoigpt: every user-facing failure (bad file, bad shape, unknown
// name) throws hoi::Error with a message naming the thing, what is wrong and the fix.
#pragma once
#include <stdexcept>
#include <string>

namespace hoi {

class Error : public std::runtime_error {
 public:
  explicit Error(const std::string& what) : std::runtime_error(what) {}
};

// Throws hoi::Error(message) when cond is false.
inline void check(bool cond, const std::string& message) {
  if (!cond) throw Error(message);
}

}  // namespace hoi
