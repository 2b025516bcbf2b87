// The one SIGINT/SIGTERM handler of the posereg binary, installed by main.
//
// A job that can stop cleanly (cache, finetune, pretrain: finish the unit in
// flight, keep a resumable checkpoint) holds a StopPolling while it runs and
// polls its flag; the first signal then only sets the flag and a second one
// kills the process the default way. While a child command runs
// (RunSubcommand, for demo and compare) every signal is forwarded to the
// child, which decides for itself, and the parent stops after it. Outside
// both, a signal terminates the process as if no handler were installed.
#ifndef POSEREG_APPS_STOP_SIGNAL_H_
#define POSEREG_APPS_STOP_SIGNAL_H_

#include <sys/types.h>

#include <atomic>

namespace posereg::apps {

// Called once by main before the command runs.
void InstallStopSignalHandler();

// True once SIGINT or SIGTERM has arrived; StopSignal() is that signal
// (0 before). The exit status of a stopped command is 128 + StopSignal().
bool StopRequested();
int StopSignal();

// While alive, the first signal sets flag() instead of terminating.
class StopPolling {
 public:
  StopPolling();
  ~StopPolling();
  StopPolling(const StopPolling&) = delete;
  StopPolling& operator=(const StopPolling&) = delete;
  const std::atomic<bool>* flag() const;
};

// RunSubcommand's bookkeeping: signals go to `pid` until it is cleared (0).
void SetForwardingChild(pid_t pid);

}  // namespace posereg::apps

#endif  // POSEREG_APPS_STOP_SIGNAL_H_
