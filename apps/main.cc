// posereg: one binary, many commands (`posereg help`).
#include <malloc.h>

#include <cstring>
#include <iostream>
#include <string>

#include "apps/command.h"
#include "apps/stop_signal.h"
#include "src/util/openmp_wait_policy.h"

namespace posereg::apps {
namespace {

int RunHelp(int argc, char** argv) {
  FlagTable flags;
  ParseCommandFlags("help", &flags, argc, argv);  // rejects stray arguments
  std::cout << "posereg " << POSEREG_VERSION
            << ": 3D pose regression on SO(3) with Ceres.\n\n"
            << "Usage: posereg <command> [--flag=value ...]\n"
            << "       posereg <command> --help   lists the command's flags\n\n"
            << CommandList();
  return 0;
}

int RunVersion(int argc, char** argv) {
  FlagTable flags;
  ParseCommandFlags("version", &flags, argc, argv);
  std::cout << "posereg " << POSEREG_VERSION << std::endl;
  return 0;
}

POSEREG_COMMAND(0, "help", "List the commands", "", RunHelp);
POSEREG_COMMAND(1, "version", "Print the version", "", RunVersion);

}  // namespace
}  // namespace posereg::apps

int main(int argc, char** argv) {
  using posereg::apps::CommandRegistry;
  // Keep freed blocks of up to 32 MiB (glibc's largest mmap threshold) in the
  // heap instead of returning them to the kernel: Ceres' line search
  // allocates parameter-sized vectors (10 MB for a 1024,256 head) at every
  // step, and on this machine touching fresh pages cost more than the head's
  // own forward and backward (a profile of `fit --solver=ceres_lbfgs`: 26%
  // of the time in page faults, 8.5% in GEMM).
  mallopt(M_MMAP_THRESHOLD, 32 << 20);
  mallopt(M_TRIM_THRESHOLD, 1 << 30);
  if (argc < 2) {
    std::cerr << "posereg: no command given\n\n"
              << posereg::apps::CommandList();
    return 2;
  }
  std::string name = argv[1];
  // posereg cache decodes JPEGs on a thread beside the OpenMP forward pass:
  // it runs with waiting OpenMP threads asleep (src/util/openmp_wait_policy.h).
  if (name == "cache") posereg::util::ReexecWithPassiveOpenMpWait(argv);
  posereg::apps::InstallStopSignalHandler();
  if (name == "--help" || name == "-h") name = "help";
  if (name == "--version") name = "version";
  for (const auto& command : CommandRegistry()) {
    if (command.name == name) {
      // The command sees its own name as argv[0] and parses its flags with
      // ParseCommandFlags.
      return command.run(argc - 1, argv + 1);
    }
  }
  std::cerr << "posereg: unknown command '" << name << "'\n\n"
            << posereg::apps::CommandList();
  return 2;
}
