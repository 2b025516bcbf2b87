#include "apps/flags.h"

#include <algorithm>
#include <cerrno>
#include <cmath>
#include <cstdlib>
#include <limits>
#include <sstream>

namespace posereg::apps {
namespace {

bool ParseBool(const std::string& text, bool* value) {
  std::string lower = text;
  std::transform(lower.begin(), lower.end(), lower.begin(),
                 [](unsigned char c) { return std::tolower(c); });
  for (const char* yes : {"true", "t", "yes", "y", "1"}) {
    if (lower == yes) {
      *value = true;
      return true;
    }
  }
  for (const char* no : {"false", "f", "no", "n", "0"}) {
    if (lower == no) {
      *value = false;
      return true;
    }
  }
  return false;
}

template <typename Int>
bool ParseInteger(const std::string& text, Int* value) {
  if (text.empty()) return false;
  errno = 0;
  char* end = nullptr;
  if constexpr (std::is_signed_v<Int>) {
    const long long v = std::strtoll(text.c_str(), &end, 10);
    if (errno != 0 || *end != '\0' || v < std::numeric_limits<Int>::min() ||
        v > std::numeric_limits<Int>::max()) {
      return false;
    }
    *value = static_cast<Int>(v);
  } else {
    if (text[0] == '-') return false;
    const unsigned long long v = std::strtoull(text.c_str(), &end, 10);
    if (errno != 0 || *end != '\0' || v > std::numeric_limits<Int>::max())
      return false;
    *value = static_cast<Int>(v);
  }
  return true;
}

bool ParseDouble(const std::string& text, double* value) {
  if (text.empty()) return false;
  errno = 0;
  char* end = nullptr;
  const double v = std::strtod(text.c_str(), &end);
  if (errno != 0 || *end != '\0') return false;
  *value = v;
  return true;
}

// Shortest text that reads back as the same double ("0.001", "1e-05").
std::string ShowDouble(double value) {
  std::ostringstream out;
  out.precision(std::numeric_limits<double>::max_digits10);
  for (int digits = 6; digits <= std::numeric_limits<double>::max_digits10;
       ++digits) {
    std::ostringstream attempt;
    attempt.precision(digits);
    attempt << value;
    double back = 0;
    if (ParseDouble(attempt.str(), &back) && back == value)
      return attempt.str();
  }
  out << value;
  return out.str();
}

std::string Illegal(const std::string& text, const std::string& type) {
  return "illegal value '" + text + "' for a flag of type " + type;
}

}  // namespace

FlagTable::Flag FlagTable::NewFlag(const std::string& name,
                                   const std::string& help,
                                   const std::string& type) {
  Flag flag;
  flag.name = name;
  flag.help = help;
  flag.type = type;
  return flag;
}

void FlagTable::AddFlag(Flag flag) {
  flag.common = in_common_;
  flag.default_text =
      flag.unset && flag.unset() ? flag.default_text : flag.show();
  flags_.push_back(std::move(flag));
}

void FlagTable::Add(const std::string& name, std::string* field,
                    const std::string& help) {
  Flag f = NewFlag(name, help, "string");
  f.parse = [field](const std::string& text, std::string*) {
    *field = text;
    return true;
  };
  f.show = [field] { return *field; };
  f.json = [field] { return nlohmann::json(*field); };
  AddFlag(std::move(f));
}

void FlagTable::Add(const std::string& name, bool* field,
                    const std::string& help) {
  Flag f = NewFlag(name, help, "bool");
  f.is_bool = true;
  f.parse = [field](const std::string& text, std::string* error) {
    if (ParseBool(text, field)) return true;
    *error = Illegal(text, "bool") + " (true or false)";
    return false;
  };
  f.show = [field] { return std::string(*field ? "true" : "false"); };
  f.json = [field] { return nlohmann::json(*field); };
  AddFlag(std::move(f));
}

#define POSEREG_INTEGER_FLAG(Type, type_name)                        \
  void FlagTable::Add(const std::string& name, Type* field,          \
                      const std::string& help) {                     \
    Flag f = NewFlag(name, help, type_name);                         \
    f.parse = [field](const std::string& text, std::string* error) { \
      if (ParseInteger(text, field)) return true;                    \
      *error = Illegal(text, type_name);                             \
      return false;                                                  \
    };                                                               \
    f.show = [field] { return std::to_string(*field); };             \
    f.json = [field] { return nlohmann::json(*field); };             \
    AddFlag(std::move(f));                                           \
  }
POSEREG_INTEGER_FLAG(int, "int32")
POSEREG_INTEGER_FLAG(int64_t, "int64")
POSEREG_INTEGER_FLAG(uint64_t, "uint64")
#undef POSEREG_INTEGER_FLAG

void FlagTable::Add(const std::string& name, double* field,
                    const std::string& help) {
  Flag f = NewFlag(name, help, "double");
  f.parse = [field](const std::string& text, std::string* error) {
    if (ParseDouble(text, field)) return true;
    *error = Illegal(text, "double");
    return false;
  };
  f.show = [field] { return ShowDouble(*field); };
  f.json = [field] { return nlohmann::json(*field); };
  AddFlag(std::move(f));
}

void FlagTable::Add(const std::string& name, std::vector<double>* field,
                    const std::string& help) {
  Flag f = NewFlag(name, help, "numbers");
  f.parse = [field](const std::string& text, std::string* error) {
    return ParseNumberList(text, field, error);
  };
  f.show = [field] { return ShowNumberList(*field); };
  f.json = [field] { return nlohmann::json(*field); };
  AddFlag(std::move(f));
}

void FlagTable::Add(const std::string& name, std::optional<double>* field,
                    const std::string& help, const std::string& shown_default) {
  Flag f = NewFlag(name, help, "double");
  f.optional = true;
  f.default_text = shown_default;
  f.parse = [field](const std::string& text, std::string* error) {
    double value = 0;
    if (!ParseDouble(text, &value)) {
      *error = Illegal(text, "double");
      return false;
    }
    *field = value;
    return true;
  };
  f.show = [field] { return field->has_value() ? ShowDouble(**field) : ""; };
  f.json = [field] {
    return field->has_value() ? nlohmann::json(**field) : nlohmann::json();
  };
  f.unset = [field] { return !field->has_value(); };
  AddFlag(std::move(f));
}

void FlagTable::Add(const std::string& name, std::optional<std::string>* field,
                    const std::string& help, const std::string& shown_default) {
  Flag f = NewFlag(name, help, "string");
  f.optional = true;
  f.default_text = shown_default;
  f.parse = [field](const std::string& text, std::string*) {
    *field = text;
    return true;
  };
  f.show = [field] { return field->value_or(""); };
  f.json = [field] {
    return field->has_value() ? nlohmann::json(**field) : nlohmann::json();
  };
  f.unset = [field] { return !field->has_value(); };
  AddFlag(std::move(f));
}

void FlagTable::AddCustom(const std::string& name, Custom custom,
                          const std::string& help) {
  Flag f = NewFlag(name, help, custom.type);
  f.parse = custom.parse;
  f.show = custom.show;
  f.json = [show = custom.show] { return nlohmann::json(show()); };
  AddFlag(std::move(f));
}

void FlagTable::AddAlias(const std::string& alias, const std::string& name) {
  aliases_.emplace_back(alias, name);
}

void FlagTable::BeginCommonFlags() { in_common_ = true; }

void FlagTable::SetsField(const std::string& flag, const std::string& field) {
  field_to_flag_.emplace_back(field, flag);
}

std::string FlagTable::Explain(const util::OptionError& error) const {
  if (error.field.empty()) return error.problem;
  for (const auto& [field, flag] : field_to_flag_) {
    if (field == error.field) return "--" + flag + error.problem;
  }
  if (Find(error.field) != nullptr) return "--" + error.field + error.problem;
  return error.Message();
}

const FlagTable::Flag* FlagTable::Find(const std::string& name) const {
  std::string target = name;
  for (const auto& [alias, flag] : aliases_) {
    if (alias == name) target = flag;
  }
  for (const Flag& f : flags_) {
    if (f.name == target) return &f;
  }
  return nullptr;
}

bool FlagTable::Given(const std::string& name) const {
  return std::find(given_.begin(), given_.end(), name) != given_.end();
}

bool FlagTable::Parse(int argc, char** argv,
                      std::vector<std::string>* positional,
                      std::string* error) {
  for (int i = 1; i < argc; ++i) {
    const std::string arg = argv[i];
    if (arg == "--help" || arg == "-help" || arg == "-h" ||
        arg == "--helpfull") {
      help_requested_ = true;
      return true;
    }
    if (arg == "--") {
      // Everything after it is positional.
      if (positional != nullptr)
        positional->insert(positional->end(), argv + i + 1, argv + argc);
      break;
    }
    if (arg.rfind('-', 0) != 0 || arg == "-") {
      if (positional != nullptr) {
        positional->push_back(arg);
        continue;
      }
      *error = "unexpected argument '" + arg + "'";
      return false;
    }
    std::string name = arg.substr(arg.rfind("--", 0) == 0 ? 2 : 1);
    const size_t equals = name.find('=');
    std::optional<std::string> value;
    if (equals != std::string::npos) {
      value = name.substr(equals + 1);
      name = name.substr(0, equals);
    }
    const Flag* flag = Find(name);
    if (flag == nullptr && !value && name.rfind("no", 0) == 0) {
      const Flag* negated = Find(name.substr(2));
      if (negated != nullptr && negated->is_bool) {
        flag = negated;
        value = "false";
      }
    }
    if (flag == nullptr) {
      *error = "unknown flag --" + name;
      return false;
    }
    if (!value) {
      if (flag->is_bool) {
        value = "true";
      } else if (i + 1 < argc) {
        value = argv[++i];
      } else {
        *error =
            "--" + flag->name + " needs a value (--" + flag->name + "=VALUE)";
        return false;
      }
    }
    std::string why;
    if (!flag->parse(*value, &why)) {
      *error = "--" + flag->name + ": " + why;
      return false;
    }
    given_.push_back(flag->name);
  }
  return true;
}

std::string FlagTable::Help() const {
  std::ostringstream own, common;
  for (const Flag& f : flags_) {
    std::ostringstream& out = f.common ? common : own;
    out << "  --" << f.name << " (" << f.help << ")\n      type: " << f.type
        << "  default: "
        << (f.type == "string" ? "\"" + f.default_text + "\"" : f.default_text)
        << "\n";
  }
  std::string text;
  if (!own.str().empty()) text += "\nFlags:\n" + own.str();
  text += "\nCommon flags:\n" + common.str();
  return text;
}

nlohmann::json FlagTable::ToJson() const {
  nlohmann::json j = nlohmann::json::object();
  for (const Flag& f : flags_) {
    if (!f.common) j[f.name] = f.json();
  }
  return j;
}

std::vector<std::string> FlagTable::ArgsDifferentFrom(
    const FlagTable& defaults) const {
  std::vector<std::string> args;
  for (const Flag& f : flags_) {
    if (f.common) continue;
    const Flag* d = defaults.Find(f.name);
    const bool unset = f.unset && f.unset();
    if (unset) continue;
    if (d != nullptr && !(d->unset && d->unset()) && d->show() == f.show())
      continue;
    args.push_back("--" + f.name + "=" + f.show());
  }
  return args;
}

bool ParseNumberList(const std::string& text, std::vector<double>* values,
                     std::string* error) {
  std::vector<double> parsed;
  if (!text.empty()) {
    std::stringstream list(text);
    std::string item;
    while (std::getline(list, item, ',')) {
      double v = 0;
      if (!ParseDouble(item, &v) || !std::isfinite(v)) {
        *error = "'" + item + "' is not a number";
        return false;
      }
      parsed.push_back(v);
    }
    if (text.back() == ',') {
      *error = "'' is not a number";
      return false;
    }
  }
  *values = parsed;
  return true;
}

std::string ShowNumberList(const std::vector<double>& values) {
  std::string text;
  for (const double v : values)
    text += (text.empty() ? "" : ",") + ShowDouble(v);
  return text;
}

}  // namespace posereg::apps
