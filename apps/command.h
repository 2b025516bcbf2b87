// The posereg command registry. Each command group lives in one file of apps/
// and registers its commands with POSEREG_COMMAND; main.cc dispatches on
// argv[1]. A command's flags are the FlagTable its options struct builds
// (apps/flags.h), so `posereg <command> --help` lists exactly those (plus
// the common flags), and any other flag is refused.
#ifndef POSEREG_APPS_COMMAND_H_
#define POSEREG_APPS_COMMAND_H_

#include <functional>
#include <string>
#include <vector>

#include "apps/flags.h"

namespace posereg::apps {

using CommandFn = std::function<int(int argc, char** argv)>;

struct Command {
  std::string name;
  std::string summary;  // one line for `posereg help`
  std::string usage;    // shown above the flag list in --help
  CommandFn run;
  int order = 0;  // position in `posereg help`
};

std::vector<Command>& CommandRegistry();

struct CommandRegistrar {
  CommandRegistrar(Command command);
};

// The flags every command accepts (listed under "Common flags:").
struct CommonOptions {
  int threads = 0;     // worker threads (0: all cores)
  bool quiet = false;  // only warnings and errors
  void AddFlags(FlagTable* flags);
  // --quiet=true|false, for a child command.
  std::vector<std::string> ToArgs() const;
};
// The common flags of the running command (set by ParseCommandFlags).
const CommonOptions& Common();

// Parses argv (argv[0] is the command name) into `flags` (the command's
// table; the common flags are added here). Prints the command's help and
// exits 0 on --help; prints one line naming an unknown flag, a bad value or
// a stray positional argument, and exits 2. Positional arguments are
// collected in *positional instead when it is given. Also initialises glog.
void ParseCommandFlags(const std::string& command_name, FlagTable* flags,
                       int argc, char** argv,
                       std::vector<std::string>* positional = nullptr);

// The same for an options struct with AddFlags(FlagTable*): returns its
// table (for FlagTable::Given), which refers to *options.
template <typename Options>
FlagTable ParseCommandOptions(const std::string& command_name, int argc,
                              char** argv, Options* options) {
  FlagTable flags;
  options->AddFlags(&flags);
  ParseCommandFlags(command_name, &flags, argc, argv);
  return flags;
}

// Prints "posereg: <message>" to stderr and returns the exit code 1; for
// commands to report bad input in one line.
int Fail(const std::string& message);

// ParseCommandOptions, then the options' Check(): 0 when they can run, else
// Fail("<command>: " + its error line) (exit code 1). A command whose
// options convert to a library's options struct passes that too
// (`resolved`): its Check(Library* resolved) is where they are converted
// and checked, once, and fills it when they can run.
template <typename Options, typename... Resolved>
int ParseAndCheckCommandOptions(const std::string& command_name, int argc,
                                char** argv, Options* options,
                                Resolved*... resolved) {
  static_assert(sizeof...(Resolved) <= 1, "at most one resolved struct");
  ParseCommandOptions(command_name, argc, argv, options);
  const std::string error = options->Check(resolved...);
  return error.empty() ? 0 : Fail(command_name + ": " + error);
}

std::string CommandList();

}  // namespace posereg::apps

#define POSEREG_CONCAT_INNER(a, b) a##b
#define POSEREG_CONCAT(a, b) POSEREG_CONCAT_INNER(a, b)
#define POSEREG_COMMAND(order, name, summary, usage, fn)   \
  static ::posereg::apps::CommandRegistrar POSEREG_CONCAT( \
      posereg_command_registrar_,                          \
      __LINE__)(::posereg::apps::Command{name, summary, usage, fn, order})

#endif  // POSEREG_APPS_COMMAND_H_
