// Wall time for the benchmarks and profiles: seconds elapsed since a steady_clock reading.
#pragma once
#include <chrono>

namespace hoi {

inline double seconds_since(std::chrono::steady_clock::time_point start) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
}

}  // namespace hoi
