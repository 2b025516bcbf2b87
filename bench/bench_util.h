// Helpers shared by the benchmark programs (flags as --name=value without
// gflags, wall-clock intervals).
#ifndef POSEREG_BENCH_BENCH_UTIL_H_
#define POSEREG_BENCH_BENCH_UTIL_H_

#include <chrono>
#include <string>

namespace posereg::bench {

using Clock = std::chrono::steady_clock;

// The value of --name=value in argv, or fallback.
inline std::string Flag(int argc, char** argv, const std::string& name,
                        const std::string& fallback) {
  const std::string prefix = "--" + name + "=";
  for (int i = 1; i < argc; ++i) {
    if (std::string(argv[i]).rfind(prefix, 0) == 0)
      return argv[i] + prefix.size();
  }
  return fallback;
}

inline double Seconds(Clock::time_point a, Clock::time_point b) {
  return std::chrono::duration<double>(b - a).count();
}

}  // namespace posereg::bench

#endif  // POSEREG_BENCH_BENCH_UTIL_H_
