// Runs another posereg subcommand as a child process of this binary (the
// orchestrating commands `compare` and `demo` use it, so that every step has
// the subcommand's own validation, progress, resume and exit status, and its
// own peak memory).
#ifndef POSEREG_APPS_SUBPROCESS_H_
#define POSEREG_APPS_SUBPROCESS_H_

#include <string>
#include <vector>

namespace posereg::apps {

// Runs `posereg <args...>` (args[0] is the subcommand). With a non-empty
// log_path, the child's stdout and stderr go to that file (truncated);
// otherwise they are this process's. Returns the exit status (-1 if the
// child did not exit normally or could not start); *peak_memory_mb (may be
// null) gets the child's max RSS. SIGINT and SIGTERM that arrive meanwhile
// go to the child (apps/stop_signal.h); the caller then finds
// StopRequested() and stops after it.
int RunSubcommand(const std::vector<std::string>& args,
                  const std::string& log_path,
                  double* peak_memory_mb = nullptr);

}  // namespace posereg::apps

#endif  // POSEREG_APPS_SUBPROCESS_H_
