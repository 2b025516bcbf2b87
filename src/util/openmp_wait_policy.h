// The OpenMP wait policy of programs that run an input thread beside the
// OpenMP forward pass (posereg cache).
//
// libgomp's default ("active") lets a thread that waits for the next
// parallel region spin for a while. On 2 cores with a third, busy thread
// (posereg cache's JPEG decoding), the spinning threads take the core the
// input thread needs, and a forward thread descheduled mid-region stalls the
// other at the barrier: the small network's cache ran at 817-969 rows/s
// active and 1064-1092 passive, three alternating runs each (bench/README.md),
// while the VGG-M cache and head training did not change beyond noise.
//
// libgomp reads OMP_WAIT_POLICY once, in its own initialiser, before main()
// runs, and glibc re-installs the original environment after an executable's
// .preinit_array functions, so setting it in-process is too late. The
// process instead executes itself again with the variable set (same PID,
// same arguments; one more start-up, 0.15 s here).
#ifndef POSEREG_SRC_UTIL_OPENMP_WAIT_POLICY_H_
#define POSEREG_SRC_UTIL_OPENMP_WAIT_POLICY_H_

#include <unistd.h>

#include <cstdlib>

namespace posereg::util {

// When OMP_WAIT_POLICY is unset: sets it to passive and re-executes
// /proc/self/exe with `argv`; does not return then. Returns (changing
// nothing else) when the policy is already set, e.g. by the user, or when
// the exec fails; the program then runs with the policy it has.
inline void ReexecWithPassiveOpenMpWait(char** argv) {
  if (std::getenv("OMP_WAIT_POLICY") != nullptr) return;
  if (setenv("OMP_WAIT_POLICY", "passive", /*overwrite=*/1) != 0) return;
  execv("/proc/self/exe", argv);
  unsetenv("OMP_WAIT_POLICY");  // exec failed: the process is unchanged
}

// The policy this process runs with, as the environment says ("default"
// when unset).
inline const char* OpenMpWaitPolicy() {
  const char* policy = std::getenv("OMP_WAIT_POLICY");
  return policy != nullptr ? policy : "default";
}

}  // namespace posereg::util

#endif  // POSEREG_SRC_UTIL_OPENMP_WAIT_POLICY_H_
