// Helpers shared by the benchmark programs (flags as --name=value without
// gflags, wall-clock intervals, process CPU time, load).
#ifndef POSEREG_BENCH_BENCH_UTIL_H_
#define POSEREG_BENCH_BENCH_UTIL_H_

#include <time.h>

#include <chrono>
#include <cstdlib>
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

// CPU time (user + system) of all threads of this process, in seconds: on a
// machine shared with other work the wall-clock time of a step includes the
// time its threads waited for a core, the CPU time does not (it does include
// OpenMP threads spin-waiting), so benchmarks report both.
inline double ProcessCpuSeconds() {
  timespec t;
  clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &t);
  return t.tv_sec + 1e-9 * t.tv_nsec;
}

// The 1-minute load average (other processes competing for the cores), or
// -1 when unknown.
inline double LoadAverage() {
  double load[1] = {0};
  return getloadavg(load, 1) == 1 ? load[0] : -1;
}

}  // namespace posereg::bench

#endif  // POSEREG_BENCH_BENCH_UTIL_H_
