#include "apps/subprocess.h"

#include <fcntl.h>
#include <sys/resource.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cerrno>
#include <cstdio>
#include <iostream>

#include "apps/stop_signal.h"

namespace posereg::apps {

int RunSubcommand(const std::vector<std::string>& args,
                  const std::string& log_path, double* peak_memory_mb) {
  std::vector<std::string> argv_strings = {"posereg"};
  argv_strings.insert(argv_strings.end(), args.begin(), args.end());
  std::vector<char*> argv;
  for (std::string& s : argv_strings) argv.push_back(s.data());
  argv.push_back(nullptr);
  std::cout.flush();
  std::fflush(stdout);
  std::fflush(stderr);
  const pid_t pid = ::fork();
  if (pid < 0) return -1;
  if (pid == 0) {
    // Its own process group, so that a terminal's Ctrl-C reaches only this
    // process, which forwards it once (the child would otherwise see it
    // twice and take the second as "kill now").
    ::setpgid(0, 0);
    if (!log_path.empty()) {
      const int fd =
          ::open(log_path.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
      if (fd >= 0) {
        ::dup2(fd, 1);
        ::dup2(fd, 2);
        ::close(fd);
      }
    }
    // The running binary itself, whatever its path.
    ::execv("/proc/self/exe", argv.data());
    std::perror("posereg: exec");
    ::_exit(127);
  }
  SetForwardingChild(pid);
  int status = 0;
  struct rusage usage {};
  pid_t waited;
  do {
    waited = ::wait4(pid, &status, 0, &usage);
  } while (waited < 0 && errno == EINTR);  // a forwarded signal
  SetForwardingChild(0);
  if (waited < 0) return -1;
  if (peak_memory_mb)
    *peak_memory_mb = usage.ru_maxrss / 1024.0;  // kB on Linux
  return WIFEXITED(status) ? WEXITSTATUS(status) : -1;
}

}  // namespace posereg::apps
