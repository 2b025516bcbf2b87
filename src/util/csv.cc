#include "src/util/csv.h"

#include <cstdarg>
#include <cstdio>
#include <stdexcept>

#include "src/util/atomic_file.h"

namespace posereg::util {
namespace {

void CheckFieldCount(size_t fields, size_t columns) {
  if (fields != columns) {
    throw std::logic_error("CSV row of " + std::to_string(fields) +
                           " fields under a header of " +
                           std::to_string(columns) + " columns");
  }
}

}  // namespace

std::string CsvField(const std::string& field) {
  if (field.find_first_of(",\"\r\n") == std::string::npos) return field;
  std::string out = "\"";
  for (char c : field) {
    if (c == '"') out += '"';
    out += c;
  }
  return out + "\"";
}

std::string CsvRecord(const std::vector<std::string>& fields) {
  std::string out;
  for (size_t i = 0; i < fields.size(); ++i) {
    if (i > 0) out += ',';
    out += CsvField(fields[i]);
  }
  return out + "\n";
}

bool SplitCsvRecord(const std::string& line, std::vector<std::string>* fields,
                    std::string* error) {
  fields->clear();
  const size_t end =
      !line.empty() && line.back() == '\r' ? line.size() - 1 : line.size();
  size_t i = 0;
  for (;;) {
    std::string field;
    if (i < end && line[i] == '"') {
      // Quoted: up to the quote that is not doubled.
      const size_t open = i++;
      for (;;) {
        if (i >= end) {
          *error = "the quote at column " + std::to_string(open + 1) +
                   " is not closed";
          return false;
        }
        if (line[i] == '"') {
          if (i + 1 < end && line[i + 1] == '"') {
            field += '"';
            i += 2;
            continue;
          }
          ++i;
          break;
        }
        field += line[i++];
      }
      if (i < end && line[i] != ',') {
        *error = "text after the closing quote at column " + std::to_string(i);
        return false;
      }
    } else {
      const size_t comma = line.find(',', i);
      const size_t stop =
          comma == std::string::npos || comma > end ? end : comma;
      field = line.substr(i, stop - i);
      i = stop;
    }
    fields->push_back(std::move(field));
    if (i >= end) return true;
    ++i;  // the comma; a comma at the end leaves one more, empty, field
  }
}

CsvTable::CsvTable(const std::vector<std::string>& columns)
    : num_columns_(columns.size()), text_(CsvRecord(columns)) {}

void CsvTable::AddRow(const std::vector<std::string>& fields) {
  CheckFieldCount(fields.size(), num_columns_);
  text_ += CsvRecord(fields);
}

CsvAppender::CsvAppender(const std::string& path,
                         const std::vector<std::string>& columns)
    : path_(path), num_columns_(columns.size()) {
  if (path.empty()) return;
  const bool exists = FileExists(path);
  out_.open(path, std::ios::app);
  if (!out_) throw std::runtime_error("cannot write log " + path);
  if (!exists) {
    out_ << CsvRecord(columns);
    out_.flush();
  }
}

void CsvAppender::Write(const std::vector<std::string>& fields) {
  CheckFieldCount(fields.size(), num_columns_);
  if (!out_.is_open()) return;
  out_ << CsvRecord(fields);
  out_.flush();
  if (!out_) throw std::runtime_error("cannot write log " + path_);
}

std::string StrFormat(const char* format, ...) {
  va_list args;
  va_start(args, format);
  va_list copy;
  va_copy(copy, args);
  const int size = std::vsnprintf(nullptr, 0, format, copy);
  va_end(copy);
  std::string out(size > 0 ? size : 0, '\0');
  if (size > 0) std::vsnprintf(out.data(), out.size() + 1, format, args);
  va_end(args);
  return out;
}

}  // namespace posereg::util
