#include "apps/stop_signal.h"

#include <signal.h>

#include <csignal>

namespace posereg::apps {
namespace {

std::atomic<bool> g_stop_requested{false};
std::atomic<int> g_stop_signal{0};
std::atomic<int> g_polling{0};
std::atomic<pid_t> g_child{0};

static_assert(std::atomic<bool>::is_always_lock_free &&
                  std::atomic<int>::is_always_lock_free &&
                  std::atomic<pid_t>::is_always_lock_free,
              "the signal handler may only touch lock-free atomics");

extern "C" void HandleStopSignal(int signal) {
  const pid_t child = g_child.load();
  if (child > 0) {
    g_stop_signal = signal;
    g_stop_requested = true;
    ::kill(child, signal);
    return;
  }
  if (g_polling.load() > 0 && !g_stop_requested.load()) {
    g_stop_signal = signal;
    g_stop_requested = true;
    return;
  }
  // Nobody polls (or this is the second signal): the default action.
  std::signal(signal, SIG_DFL);
  std::raise(signal);
}

}  // namespace

void InstallStopSignalHandler() {
  std::signal(SIGINT, HandleStopSignal);
  std::signal(SIGTERM, HandleStopSignal);
}

bool StopRequested() { return g_stop_requested.load(); }

int StopSignal() { return g_stop_signal.load(); }

StopPolling::StopPolling() { ++g_polling; }

StopPolling::~StopPolling() { --g_polling; }

const std::atomic<bool>* StopPolling::flag() const { return &g_stop_requested; }

void SetForwardingChild(pid_t pid) { g_child = pid; }

}  // namespace posereg::apps
