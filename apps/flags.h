// The one flag parser of the posereg binary. Each command's options struct
// lists its flags once, in AddFlags(FlagTable*), binding each plain flag name
// (as users type it: `posereg cache --out=...`) to one of its fields, with a
// description; the field's initial value is the default. From that table
// come the parsing (ParseCommandFlags in apps/command.h), `--help`, the
// struct's ToJson() and ToArgs():
//
//   struct FitCommandOptions {
//     std::string out;
//     train::FitOptions fit;
//     void AddFlags(FlagTable* flags) {
//       flags->Add("out", &out, "Output heads file");
//       flags->Add("learning_rate", &fit.learning_rate, "adam/sgd: rate");
//     }
//     nlohmann::json ToJson() const { return FlagsToJson(*this); }
//     std::vector<std::string> ToArgs() const {
//       return FlagsToArgs("fit", *this);
//     }
//   };
//
// Flags are per command, so two commands may each have an --out of their
// own; a flag of another command is unknown here.
#ifndef POSEREG_APPS_FLAGS_H_
#define POSEREG_APPS_FLAGS_H_

#include <cstdint>
#include <functional>
#include <nlohmann/json.hpp>
#include <optional>
#include <string>
#include <vector>

#include "src/util/option_error.h"

namespace posereg::apps {

class FlagTable {
 public:
  // A flag whose value text is parsed by `parse` (false with *error saying
  // why, without the flag's name) and shown by `show` (the default in
  // --help, ToJson, ToArgs). `type` is what --help prints as its type.
  struct Custom {
    std::string type = "string";
    std::function<bool(const std::string& text, std::string* error)> parse;
    std::function<std::string()> show;
  };

  void Add(const std::string& name, std::string* field,
           const std::string& help);
  void Add(const std::string& name, bool* field, const std::string& help);
  void Add(const std::string& name, int* field, const std::string& help);
  void Add(const std::string& name, int64_t* field, const std::string& help);
  void Add(const std::string& name, uint64_t* field, const std::string& help);
  void Add(const std::string& name, double* field, const std::string& help);
  // Comma-separated numbers (ParseNumberList); "" is the empty list.
  void Add(const std::string& name, std::vector<double>* field,
           const std::string& help);
  // Unset unless given; --help shows `shown_default`.
  void Add(const std::string& name, std::optional<double>* field,
           const std::string& help, const std::string& shown_default);
  void Add(const std::string& name, std::optional<std::string>* field,
           const std::string& help, const std::string& shown_default);
  void AddCustom(const std::string& name, Custom custom,
                 const std::string& help);
  // Another spelling of flag `name`, accepted but not listed.
  void AddAlias(const std::string& alias, const std::string& name);
  // The flags added after this call are listed under "Common flags:".
  void BeginCommonFlags();
  // Flag `flag` sets the library options field `field`, whose name is not
  // the flag's (e.g. --finetune_epochs sets FinetuneOptions::epochs), so
  // that Explain names the flag.
  void SetsField(const std::string& flag, const std::string& field);
  // A library Check()'s error as the command line says it: the field
  // replaced by the flag that sets it ("--finetune_epochs must be >= 1, got
  // 0"): the flag declared by SetsField, else the flag of the field's name.
  // A field that no flag sets keeps its library name.
  std::string Explain(const util::OptionError& error) const;

  // Parses argv[1..argc) ("--name=value", "--name value", "-name=value";
  // for booleans also "--name" and "--noname"). Arguments that do not
  // start with '-', and all after "--", are appended to *positional when it
  // is given; otherwise the former are refused and the latter ignored. False
  // with *error, one line naming the flag, on an unknown flag, a bad value or a
  // refused argument.
  bool Parse(int argc, char** argv, std::vector<std::string>* positional,
             std::string* error);
  // True when Parse saw --help (or -h, -help, --helpfull).
  bool help_requested() const { return help_requested_; }
  // True when the flag was on the command line.
  bool Given(const std::string& name) const;

  // "Flags:" and "Common flags:": each flag with its description, type and
  // default.
  std::string Help() const;
  // {name: value} of every flag but the common ones; optional flags that
  // are unset are null.
  nlohmann::json ToJson() const;
  // "--name=value" for every flag (not the common ones) whose value differs
  // from `defaults`' (the same table over a default-constructed struct).
  std::vector<std::string> ArgsDifferentFrom(const FlagTable& defaults) const;

 private:
  struct Flag {
    std::string name;
    std::string help;
    std::string type;
    std::string default_text;  // at Add time
    bool common = false;
    bool is_bool = false;
    bool optional = false;
    std::function<bool(const std::string&, std::string*)> parse;
    std::function<std::string()> show;
    std::function<nlohmann::json()> json;
    std::function<bool()> unset;  // optional flags: no value
  };
  static Flag NewFlag(const std::string& name, const std::string& help,
                      const std::string& type);
  void AddFlag(Flag flag);
  const Flag* Find(const std::string& name) const;

  std::vector<Flag> flags_;
  std::vector<std::pair<std::string, std::string>> aliases_;
  std::vector<std::pair<std::string, std::string>> field_to_flag_;
  std::vector<std::string> given_;
  bool in_common_ = false;
  bool help_requested_ = false;
};

// "a,b,c" -> the numbers; "" -> none. False with *error naming the item
// that is not a finite number ("'x' is not a number").
bool ParseNumberList(const std::string& text, std::vector<double>* values,
                     std::string* error);
// The text ParseNumberList reads back to the same values.
std::string ShowNumberList(const std::vector<double>& values);

// A flag for an enumerated field, parsed by the library's own parser:
// `parse(text, field)` (false on an unknown name, which is refused as
// "unknown value 'x' (<allowed>)") and shown by `name(*field)`, e.g.
//   AddEnumFlag(flags, "solver", &fit.solver, train::ParseSolver,
//               train::SolverName, "ceres_lbfgs, ceres_lm, adam, sgd", help);
template <typename Enum, typename Parse, typename Name>
void AddEnumFlag(FlagTable* flags, const std::string& flag, Enum* field,
                 Parse parse, Name name, const std::string& allowed,
                 const std::string& help) {
  flags->AddCustom(
      flag,
      {"string",
       [field, parse, allowed](const std::string& text, std::string* error) {
         if (parse(text, field)) return true;
         *error = "unknown value '" + text + "' (" + allowed + ")";
         return false;
       },
       [field, name] { return std::string(name(*field)); }},
      help);
}

// The same for a field that is unset unless given; --help shows
// `shown_default`.
template <typename Enum, typename Parse, typename Name>
void AddEnumFlag(FlagTable* flags, const std::string& flag,
                 std::optional<Enum>* field, Parse parse, Name name,
                 const std::string& allowed, const std::string& shown_default,
                 const std::string& help) {
  flags->AddCustom(
      flag,
      {"string",
       [field, parse, allowed](const std::string& text, std::string* error) {
         Enum value{};
         if (parse(text, &value)) {
           *field = value;
           return true;
         }
         *error = "unknown value '" + text + "' (" + allowed + ")";
         return false;
       },
       [field, name, shown_default] {
         return field->has_value() ? std::string(name(**field)) : shown_default;
       }},
      help);
}

template <typename Options>
nlohmann::json FlagsToJson(const Options& options) {
  Options copy = options;
  FlagTable table;
  copy.AddFlags(&table);
  return table.ToJson();
}

// `error` (from the Check() of the library options inside `options`) with
// its field named by its flag in `options`' table (FlagTable::Explain).
template <typename Options>
std::string FlagsExplain(const Options& options,
                         const util::OptionError& error) {
  Options copy = options;
  FlagTable table;
  copy.AddFlags(&table);
  return table.Explain(error);
}

// `command` and the flags that reproduce `options` (those that differ from
// the defaults): the argv of the command run as a child (apps/subprocess.h).
template <typename Options>
std::vector<std::string> FlagsToArgs(const std::string& command,
                                     const Options& options) {
  Options copy = options;
  Options defaults;
  FlagTable table, default_table;
  copy.AddFlags(&table);
  defaults.AddFlags(&default_table);
  std::vector<std::string> args = table.ArgsDifferentFrom(default_table);
  args.insert(args.begin(), command);
  return args;
}

}  // namespace posereg::apps

#endif  // POSEREG_APPS_FLAGS_H_
