// SplitMix64 (Steele, Lea and Flood 2014): a fast 64-bit mixer for seeds and counter-based draws.
#pragma once
#include <cstdint>

namespace hoi {

// The finaliser: a bijection of 64-bit words whose every output bit depends on every input bit.
inline uint64_t splitmix64_mix(uint64_t z) {
  z = (z ^ (z >> 30)) * 0xbf58476d1ce4e5b9ULL;
  z = (z ^ (z >> 27)) * 0x94d049bb133111ebULL;
  return z ^ (z >> 31);
}

// One step of the generator from state `x`: the golden-ratio increment, then the finaliser.
inline uint64_t splitmix64(uint64_t x) { return splitmix64_mix(x + 0x9e3779b97f4a7c15ULL); }

}  // namespace hoi
