#include "apps/command.h"

#include <gflags/gflags.h>
#include <glog/logging.h>

#include <algorithm>
#include <cstdio>
#include <cstdlib>
#include <iostream>
#include <map>
#include <set>
#include <sstream>

// Flags every command accepts; kept here so that --help shows them once.
DEFINE_int32(threads, 0, "Worker threads (0: all cores)");
DEFINE_bool(quiet, false, "Only print warnings and errors");

namespace posereg::apps {
namespace {

bool SameFile(const std::string& a, const std::string& b) {
  // gflags records the file as the compiler saw it; compare by basename so
  // that relative and absolute spellings agree.
  auto base = [](const std::string& s) {
    return s.substr(s.find_last_of('/') + 1);
  };
  return base(a) == base(b);
}

const Command* Find(const std::string& name) {
  for (const Command& c : CommandRegistry()) {
    if (c.name == name) return &c;
  }
  return nullptr;
}

std::map<std::string, std::set<std::string>>& SharedFlags() {
  static std::map<std::string, std::set<std::string>> shared;
  return shared;
}

bool IsShared(const gflags::CommandLineFlagInfo& info, const Command& command) {
  const auto it = SharedFlags().find(command.name);
  return it != SharedFlags().end() && it->second.count(info.name) > 0;
}

bool FlagBelongs(const gflags::CommandLineFlagInfo& info,
                 const Command& command) {
  return SameFile(info.filename, command.source) ||
         SameFile(info.filename, __FILE__) || IsShared(info, command);
}

void PrintHelp(const Command& command) {
  std::cout << "posereg " << command.name << ": " << command.summary << "\n";
  if (!command.usage.empty()) std::cout << "\n" << command.usage << "\n";
  std::vector<gflags::CommandLineFlagInfo> flags;
  gflags::GetAllFlags(&flags);
  std::ostringstream own, common;
  for (const auto& f : flags) {
    if (!FlagBelongs(f, command)) continue;
    std::ostringstream& out =
        SameFile(f.filename, __FILE__) && !IsShared(f, command) ? common : own;
    out << "  --" << f.name << " (" << f.description
        << ")\n      type: " << f.type << "  default: "
        << (f.type == "string" ? "\"" + f.default_value + "\""
                               : f.default_value)
        << "\n";
  }
  if (!own.str().empty()) std::cout << "\nFlags:\n" << own.str();
  std::cout << "\nCommon flags:\n" << common.str();
}

}  // namespace

std::vector<Command>& CommandRegistry() {
  static std::vector<Command> registry;
  return registry;
}

CommandRegistrar::CommandRegistrar(Command command) {
  auto& registry = CommandRegistry();
  registry.push_back(std::move(command));
  std::stable_sort(
      registry.begin(), registry.end(),
      [](const Command& a, const Command& b) { return a.order < b.order; });
}

SharedFlagsRegistrar::SharedFlagsRegistrar(const char* command,
                                           std::vector<std::string> flags) {
  SharedFlags()[command].insert(flags.begin(), flags.end());
}

std::string CommandList() {
  std::ostringstream out;
  out << "Commands:\n";
  for (const Command& c : CommandRegistry()) {
    out << "  " << c.name
        << std::string(c.name.size() < 14 ? 14 - c.name.size() : 1, ' ')
        << c.summary << "\n";
  }
  return out.str();
}

int Fail(const std::string& message) {
  std::cerr << "posereg: " << message << std::endl;
  return 1;
}

void ParseCommandFlags(const std::string& command_name, int* argc,
                       char*** argv) {
  const Command* command = Find(command_name);
  CHECK(command != nullptr) << "unregistered command " << command_name;
  for (int i = 1; i < *argc; ++i) {
    std::string arg = (*argv)[i];
    if (arg == "--help" || arg == "-help" || arg == "-h" ||
        arg == "--helpfull") {
      PrintHelp(*command);
      std::exit(0);
    }
    if (arg == "--") break;
    if (arg.rfind('-', 0) != 0) {
      std::cerr << "posereg " << command_name << ": unexpected argument '"
                << arg << "' (flags are written --name=value; see 'posereg "
                << command_name << " --help')" << std::endl;
      std::exit(2);
    }
    std::string name = arg.substr(arg.rfind("--", 0) == 0 ? 2 : 1);
    name = name.substr(0, name.find('='));
    gflags::CommandLineFlagInfo info;
    bool known = gflags::GetCommandLineFlagInfo(name.c_str(), &info);
    if (!known && name.rfind("no", 0) == 0) {  // --noflag for booleans
      known = gflags::GetCommandLineFlagInfo(name.substr(2).c_str(), &info) &&
              info.type == "bool";
    }
    if (!known || !FlagBelongs(info, *command)) {
      std::cerr << "posereg " << command_name << ": unknown flag --" << name
                << " (see 'posereg " << command_name
                << " --help' for its flags)" << std::endl;
      std::exit(2);
    }
    // A non-boolean flag given as "--name value" takes the next argument.
    if (arg.find('=') == std::string::npos && info.type != "bool") ++i;
  }
  gflags::SetUsageMessage(command->summary);
  gflags::ParseCommandLineFlags(argc, argv, /*remove_flags=*/true);
  FLAGS_logtostderr = true;
  if (FLAGS_quiet) FLAGS_minloglevel = 1;
  static bool glog_initialised = false;
  if (!glog_initialised) {
    google::InitGoogleLogging("posereg");
    glog_initialised = true;
  }
}

}  // namespace posereg::apps
