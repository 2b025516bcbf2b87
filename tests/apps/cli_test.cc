// Tests of the posereg command line (apps/main.cc, apps/command.cc): runs the
// built binary POSEREG_BIN and checks exit codes and messages. Commands added
// later are covered generically: each must print its --help and reject
// unknown, foreign and positional arguments through ParseCommandFlags.
#include <gmock/gmock.h>
#include <gtest/gtest.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <map>
#include <regex>
#include <set>
#include <sstream>
#include <string>
#include <vector>

#include "tests/cli_test_util.h"
#include "tests/fixtures/scoped_temp_dir.h"

namespace posereg::apps {
namespace {

using ::testing::HasSubstr;
using ::testing::IsEmpty;
using ::testing::StartsWith;

struct RunResult {
  int exit_code = -1;
  std::string out;  // stdout
  std::string err;  // stderr
};

// Runs `posereg <args>` (args are passed through the shell, so quote them)
// under a timeout, so that a command that ignores its flags and starts
// working cannot hang the test: timeout exits 124.
RunResult RunPosereg(const std::string& args) {
  RunResult result;
  const test_util::ScopedTempDir dir("posereg_cli_test");
  const std::string err_path = dir.File("stderr");
  const std::string command = "timeout 60 '" + std::string(POSEREG_BIN) + "' " +
                              args + " 2>'" + err_path + "'";
  result.exit_code = posereg::test_util::RunShell(command, &result.out);
  std::ifstream err(err_path);
  std::stringstream err_text;
  err_text << err.rdbuf();
  result.err = err_text.str();
  return result;
}

struct ListedCommand {
  std::string name;
  std::string summary;
};

// The "Commands:" block: lines "  <name><spaces><summary>".
std::vector<ListedCommand> ParseCommandList(const std::string& text) {
  std::vector<ListedCommand> commands;
  std::istringstream in(text);
  std::string line;
  bool in_list = false;
  const std::regex entry("^  (\\S+) +(.*)$");
  while (std::getline(in, line)) {
    if (line == "Commands:") {
      in_list = true;
      continue;
    }
    std::smatch match;
    if (in_list && std::regex_match(line, match, entry)) {
      commands.push_back({match[1], match[2]});
    } else if (in_list && !line.empty()) {
      break;
    }
  }
  return commands;
}

// Flag names of the "Flags:" section of a command's --help (its own flags,
// not the common ones).
std::vector<std::string> OwnFlags(const std::string& help) {
  std::vector<std::string> flags;
  const size_t begin = help.find("\nFlags:\n");
  if (begin == std::string::npos) return flags;
  const size_t end = help.find("\nCommon flags:", begin);
  const std::string section = help.substr(begin, end - begin);
  const std::regex flag("\\n  --(\\w+) \\(");
  for (std::sregex_iterator it(section.begin(), section.end(), flag), last;
       it != last; ++it) {
    flags.push_back((*it)[1]);
  }
  return flags;
}

// `posereg help` and `posereg <command> --help`, run once per test binary
// (each launch of the binary costs up to a second on a loaded machine).
const std::string& HelpText() {
  static const std::string* help = new std::string(RunPosereg("help").out);
  return *help;
}

std::vector<ListedCommand> RegisteredCommands() {
  return ParseCommandList(HelpText());
}

const RunResult& CommandHelp(const std::string& command) {
  static auto* cache = new std::map<std::string, RunResult>();
  auto it = cache->find(command);
  if (it == cache->end()) {
    it = cache->emplace(command, RunPosereg(command + " --help")).first;
  }
  return it->second;
}

TEST(CliTest, HelpListsTheCommandsAndExitsZero) {
  const RunResult help = RunPosereg("help");
  EXPECT_EQ(help.exit_code, 0);
  EXPECT_THAT(help.err, IsEmpty());
  EXPECT_THAT(help.out, StartsWith("posereg "));
  EXPECT_THAT(help.out, HasSubstr("Usage: posereg <command>"));
  const std::vector<ListedCommand> commands = ParseCommandList(help.out);
  std::set<std::string> names;
  for (const ListedCommand& c : commands) {
    EXPECT_FALSE(c.summary.empty()) << c.name;
    EXPECT_TRUE(names.insert(c.name).second) << "listed twice: " << c.name;
  }
  EXPECT_EQ(names.count("help"), 1u);
  EXPECT_EQ(names.count("version"), 1u);
  ASSERT_GE(commands.size(), 2u);
  EXPECT_EQ(commands[0].name, "help");  // registration order 0, then 1
  EXPECT_EQ(commands[1].name, "version");
}

TEST(CliTest, HelpAliases) {
  const std::string& help = HelpText();
  for (const char* alias : {"--help", "-h"}) {
    const RunResult r = RunPosereg(alias);
    EXPECT_EQ(r.exit_code, 0) << alias;
    EXPECT_EQ(r.out, help) << alias;
  }
}

TEST(CliTest, UnknownCommandFailsWithTheCommandList) {
  const RunResult r = RunPosereg("frobnicate");
  EXPECT_NE(r.exit_code, 0);
  EXPECT_NE(r.exit_code, 124) << "timed out";
  EXPECT_THAT(r.out, IsEmpty());
  EXPECT_THAT(r.err, HasSubstr("unknown command 'frobnicate'"));
  EXPECT_THAT(r.err, HasSubstr("Commands:"));
  // The same list as `posereg help` prints.
  const std::vector<ListedCommand> listed = ParseCommandList(r.err);
  const std::vector<ListedCommand> expected = RegisteredCommands();
  ASSERT_EQ(listed.size(), expected.size());
  for (size_t i = 0; i < listed.size(); ++i) {
    EXPECT_EQ(listed[i].name, expected[i].name);
  }
}

TEST(CliTest, NoCommandFailsWithTheCommandList) {
  const RunResult r = RunPosereg("");
  EXPECT_NE(r.exit_code, 0);
  EXPECT_THAT(r.err, HasSubstr("no command given"));
  EXPECT_THAT(r.err, HasSubstr("Commands:"));
  EXPECT_THAT(r.err, HasSubstr("version"));
}

TEST(CliTest, VersionPrintsOneLineAndExitsZero) {
  const std::regex version_line("^posereg [0-9]+\\.[0-9]+\\.[0-9]+\n$");
  for (const char* args : {"version", "--version"}) {
    const RunResult r = RunPosereg(args);
    EXPECT_EQ(r.exit_code, 0) << args;
    EXPECT_TRUE(std::regex_match(r.out, version_line)) << args << ": " << r.out;
    EXPECT_THAT(r.err, IsEmpty());
  }
  // `help` names the same version.
  const std::string version = RunPosereg("version").out;
  EXPECT_THAT(HelpText(), StartsWith(version.substr(0, version.size() - 1)));
}

// Every command other than help and version parses its flags with
// ParseCommandFlags: --help prints its summary, own flags and the common
// flags and exits 0 before doing any work.
TEST(CliTest, EveryCommandPrintsItsHelp) {
  for (const ListedCommand& c : RegisteredCommands()) {
    if (c.name == "help" || c.name == "version") continue;
    SCOPED_TRACE(c.name);
    const RunResult& r = CommandHelp(c.name);
    EXPECT_EQ(r.exit_code, 0);
    EXPECT_THAT(r.out, StartsWith("posereg " + c.name + ": " + c.summary));
    EXPECT_THAT(r.out, HasSubstr("Common flags:"));
    EXPECT_THAT(r.out, HasSubstr("--threads"));
    EXPECT_THAT(r.out, HasSubstr("--quiet"));
  }
}

TEST(CliTest, EveryCommandRejectsUnknownFlagsAndPositionalArguments) {
  for (const ListedCommand& c : RegisteredCommands()) {
    if (c.name == "help" || c.name == "version") continue;
    SCOPED_TRACE(c.name);
    const RunResult unknown = RunPosereg(c.name + " --no_such_flag_xyz=1");
    EXPECT_EQ(unknown.exit_code, 2);
    EXPECT_THAT(unknown.err, HasSubstr("unknown flag --no_such_flag_xyz"));
    const RunResult positional = RunPosereg(c.name + " stray_argument");
    EXPECT_EQ(positional.exit_code, 2);
    EXPECT_THAT(positional.err,
                HasSubstr("unexpected argument 'stray_argument'"));
  }
}

TEST(CliTest, CommandsRejectFlagsOfOtherCommands) {
  // A flag listed under one command's own "Flags:" and absent from another
  // command's help belongs to the first command only.
  std::vector<std::pair<std::string, std::string>> helps;
  for (const ListedCommand& c : RegisteredCommands()) {
    if (c.name == "help" || c.name == "version") continue;
    helps.emplace_back(c.name, CommandHelp(c.name).out);
  }
  // One flag per owning command, tried on up to two other commands.
  int checked = 0;
  for (const auto& [owner, owner_help] : helps) {
    const std::vector<std::string> flags = OwnFlags(owner_help);
    if (flags.empty()) continue;
    const std::string& flag = flags.front();
    int tried = 0;
    for (const auto& [other, other_help] : helps) {
      if (tried == 2) break;
      // Skip commands that list the flag, or accept it as the short
      // spelling of their own prefixed flag (render, pretrain, predict:
      // "--<command>_<name> ... --<name> is accepted too").
      if (other == owner ||
          other_help.find("--" + flag + " (") != std::string::npos ||
          other_help.find("--" + other + "_" + flag + " (") !=
              std::string::npos) {
        continue;
      }
      SCOPED_TRACE(other + " given --" + flag + " of " + owner);
      const RunResult r = RunPosereg(other + " --" + flag + "=1");
      EXPECT_EQ(r.exit_code, 2);
      EXPECT_THAT(r.err, HasSubstr("unknown flag --" + flag));
      ++tried;
      ++checked;
    }
  }
  if (checked == 0) {
    GTEST_SKIP() << "fewer than two commands with their own flags";
  }
}

TEST(CliTest, HelpAndVersionRejectUnknownFlags) {
  for (const char* command : {"help", "version"}) {
    const RunResult r = RunPosereg(std::string(command) + " --bogus");
    EXPECT_EQ(r.exit_code, 2) << command;
    EXPECT_THAT(r.err, HasSubstr("unknown flag --bogus")) << command;
  }
}

// A kind of value several commands take is parsed by one flag type
// (apps/flags.h, apps/shared_flags.h): each command refuses a bad value with
// the same one-line message, before it reads any file.
TEST(CliTest, SharedValueKindsRefuseBadValuesWithOneMessage) {
  const std::string all_classes =
      "(aeroplane, bicycle, boat, bottle, bus, car, chair, diningtable, "
      "motorbike, sofa, train, tvmonitor)";
  struct Case {
    std::string args;
    std::string message;
  };
  const std::vector<Case> cases = {
      {"render --out=unused --classes=car,truck",
       "--classes: unknown class 'truck' " + all_classes},
      {"cache --classes=plane", "--classes: unknown class 'plane' "},
      {"finetune --classes=truck", "--classes: unknown class 'truck' "},
      {"eval --tta=twice", "--tta: unknown value 'twice' (none, flip)"},
      {"predict --tta=mirror", "--tta: unknown value 'mirror' (none, flip)"},
      {"import --mean=104,x,123", "--mean: 'x' is not a number"},
      {"import --mean=104,117,", "--mean: '' is not a number"},
      {"predict --box=1,2,,4", "--box: '' is not a number"},
      {"fit --weight_decay=1,nan", "--weight_decay: 'nan' is not a number"},
      {"fit --weight_decay=1,-3",
       "--weight_decay: '-3' is not a non-negative number"},
      {"import --match=fuzzy",
       "--match: unknown value 'fuzzy' (auto, name, order)"},
      {"predict --resize=stretch",
       "--resize: unknown value 'stretch' (warp, keep_aspect_pad, "
       "keep_aspect_context)"},
      {"cache --border=mirror",
       "--border: unknown value 'mirror' (replicate, constant)"},
      {"cache --no_azimuth=drop",
       "--no_azimuth: unknown value 'drop' (tilt_flip, skip)"},
  };
  for (const Case& c : cases) {
    SCOPED_TRACE(c.args);
    const RunResult r = RunPosereg(c.args);
    EXPECT_NE(r.exit_code, 0);
    EXPECT_THAT(r.err, HasSubstr(c.message));
    EXPECT_EQ(std::count(r.err.begin(), r.err.end(), '\n'), 1) << r.err;
  }
}

// A parsed value is shown the way it reads back: --help prints each
// default in the form the flag accepts.
TEST(CliTest, ParsedDefaultsArePrintedInTheFormTheFlagReads) {
  const std::string& cache = CommandHelp("cache").out;
  EXPECT_THAT(cache,
              HasSubstr("default: \"tilt=-4:4:1,azimuth=-2:2:0.5,flip=1\""));
  EXPECT_THAT(cache, HasSubstr("default: \"all\""));
  EXPECT_THAT(cache, HasSubstr("default: \"tilt_flip\""));
  EXPECT_THAT(CommandHelp("predict").out, HasSubstr("default: \"none\""));
  EXPECT_THAT(CommandHelp("import").out, HasSubstr("default: \"auto\""));
}

}  // namespace
}  // namespace posereg::apps
