// A small deterministic random generator (the renderer, sampling). The standard
// library's distributions are implementation-defined, so the renderer draws
// everything from this one (xoshiro256** seeded through SplitMix64) to make
// a dataset depend only on --seed, on any platform and thread count: every
// image has its own generator seeded by DeriveSeed(seed, class, index).
#ifndef POSEREG_SRC_UTIL_RANDOM_H_
#define POSEREG_SRC_UTIL_RANDOM_H_

#include <cmath>
#include <cstdint>
#include <initializer_list>

namespace posereg::util {

inline uint64_t SplitMix64(uint64_t* state) {
  uint64_t z = (*state += 0x9E3779B97F4A7C15ull);
  z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
  z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
  return z ^ (z >> 31);
}

// Mixes a list of integers into one seed.
inline uint64_t DeriveSeed(std::initializer_list<uint64_t> values) {
  uint64_t state = 0x5EEDF00Dull;
  uint64_t out = 0;
  for (uint64_t v : values) {
    state ^= v + 0x9E3779B97F4A7C15ull + (state << 6) + (state >> 2);
    out = SplitMix64(&state);
  }
  return out;
}

class Random {
 public:
  explicit Random(uint64_t seed) {
    uint64_t s = seed;
    for (auto& word : state_) word = SplitMix64(&s);
  }

  uint64_t Next() {
    const uint64_t result = Rotl(state_[1] * 5, 7) * 9;
    const uint64_t t = state_[1] << 17;
    state_[2] ^= state_[0];
    state_[3] ^= state_[1];
    state_[1] ^= state_[2];
    state_[0] ^= state_[3];
    state_[2] ^= t;
    state_[3] = Rotl(state_[3], 45);
    return result;
  }

  // [0, 1)
  double Uniform() { return (Next() >> 11) * (1.0 / 9007199254740992.0); }
  double Uniform(double lo, double hi) { return lo + (hi - lo) * Uniform(); }
  // [0, n)
  int Int(int n) { return n <= 0 ? 0 : static_cast<int>(Uniform() * n); }
  // [lo, hi] inclusive
  int Int(int lo, int hi) { return lo + Int(hi - lo + 1); }
  bool Bernoulli(double p) { return Uniform() < p; }
  // Standard normal by Box-Muller (one value per call, no caching so the
  // stream stays simple to reason about).
  double Normal() {
    const double u1 = 1.0 - Uniform();  // (0, 1]
    const double u2 = Uniform();
    return std::sqrt(-2.0 * std::log(u1)) * std::cos(6.283185307179586 * u2);
  }
  double Normal(double mean, double sd) { return mean + sd * Normal(); }

 private:
  static uint64_t Rotl(uint64_t x, int k) { return (x << k) | (x >> (64 - k)); }
  uint64_t state_[4];
};

}  // namespace posereg::util

#endif  // POSEREG_SRC_UTIL_RANDOM_H_
