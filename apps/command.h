// The posereg command registry. Each command group lives in one file of apps/
// and registers its commands with POSEREG_COMMAND; main.cc dispatches on
// argv[1]. A command's gflags flags are the ones defined in its own file, so
// `posereg <command> --help` lists exactly those (plus the common flags), and
// flags of other commands are rejected.
#ifndef POSEREG_APPS_COMMAND_H_
#define POSEREG_APPS_COMMAND_H_

#include <functional>
#include <string>
#include <vector>

namespace posereg::apps {

using CommandFn = std::function<int(int argc, char** argv)>;

struct Command {
  std::string name;
  std::string summary;  // one line for `posereg help`
  std::string usage;    // shown above the flag list in --help
  std::string source;   // __FILE__ of the defining file: owns the flags
  CommandFn run;
  int order = 0;  // position in `posereg help`
};

std::vector<Command>& CommandRegistry();

struct CommandRegistrar {
  CommandRegistrar(Command command);
};

// gflags names are global, so flags that several commands use (--out,
// --seed, ...) are defined once in shared_flags.cc and declared in
// shared_flags.h; a command lists the shared flags it accepts with
// POSEREG_SHARED_FLAGS("name", "out", "seed"), and only those appear in (and
// are accepted by) that command.
struct SharedFlagsRegistrar {
  SharedFlagsRegistrar(const char* command, std::vector<std::string> flags);
};

// Parses argv (argv[0] is the command name) into this command's gflags.
// Prints the command's help and exits 0 on --help; prints one line naming an
// unknown or foreign flag, or a stray positional argument, and exits 2.
// Also initialises glog.
void ParseCommandFlags(const std::string& command_name, int* argc,
                       char*** argv);

// Prints "posereg: <message>" to stderr and returns the exit code 1; for
// commands to report bad input in one line.
int Fail(const std::string& message);

std::string CommandList();

}  // namespace posereg::apps

#define POSEREG_CONCAT_INNER(a, b) a##b
#define POSEREG_CONCAT(a, b) POSEREG_CONCAT_INNER(a, b)
#define POSEREG_COMMAND(order, name, summary, usage, fn)   \
  static ::posereg::apps::CommandRegistrar POSEREG_CONCAT( \
      posereg_command_registrar_, __LINE__)(               \
      ::posereg::apps::Command{name, summary, usage, __FILE__, fn, order})

#define POSEREG_SHARED_FLAGS(command, ...)                     \
  static ::posereg::apps::SharedFlagsRegistrar POSEREG_CONCAT( \
      posereg_shared_flags_registrar_, __LINE__)(command, {__VA_ARGS__})

#endif  // POSEREG_APPS_COMMAND_H_
