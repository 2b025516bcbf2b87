#include "apps/command.h"

#include <glog/logging.h>

#include <algorithm>
#include <cstdlib>
#include <iostream>
#include <sstream>

namespace posereg::apps {
namespace {

const Command* Find(const std::string& name) {
  for (const Command& c : CommandRegistry()) {
    if (c.name == name) return &c;
  }
  return nullptr;
}

CommonOptions& MutableCommon() {
  static CommonOptions common;
  return common;
}

}  // namespace

void CommonOptions::AddFlags(FlagTable* flags) {
  flags->Add("threads", &threads, "Worker threads (0: all cores)");
  flags->Add("quiet", &quiet, "Only print warnings and errors");
}

std::vector<std::string> CommonOptions::ToArgs() const {
  return {quiet ? "--quiet" : "--quiet=false"};
}

const CommonOptions& Common() { return MutableCommon(); }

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

void ParseCommandFlags(const std::string& command_name, FlagTable* flags,
                       int argc, char** argv,
                       std::vector<std::string>* positional) {
  const Command* command = Find(command_name);
  CHECK(command != nullptr) << "unregistered command " << command_name;
  flags->BeginCommonFlags();
  MutableCommon().AddFlags(flags);
  std::string error;
  if (!flags->Parse(argc, argv, positional, &error)) {
    if (error.rfind("unexpected argument", 0) == 0) {
      std::cerr << "posereg " << command_name << ": " << error
                << " (flags are written --name=value; see 'posereg "
                << command_name << " --help')" << std::endl;
      std::exit(2);
    }
    if (error.rfind("unknown flag", 0) == 0) {
      std::cerr << "posereg " << command_name << ": " << error
                << " (see 'posereg " << command_name
                << " --help' for its flags)" << std::endl;
      std::exit(2);
    }
    // A bad value: one line, as the command's own checks report.
    std::exit(Fail(command_name + ": " + error));
  }
  if (flags->help_requested()) {
    std::cout << "posereg " << command->name << ": " << command->summary
              << "\n";
    if (!command->usage.empty()) std::cout << "\n" << command->usage << "\n";
    std::cout << flags->Help();
    std::exit(0);
  }
  FLAGS_logtostderr = true;
  if (Common().quiet) FLAGS_minloglevel = 1;
  static bool glog_initialised = false;
  if (!glog_initialised) {
    google::InitGoogleLogging("posereg");
    glog_initialised = true;
  }
}

}  // namespace posereg::apps
