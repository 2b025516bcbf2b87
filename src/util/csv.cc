#include "src/util/csv.h"

#include <algorithm>
#include <cctype>
#include <cstdarg>
#include <cstdio>
#include <stdexcept>
#include <utility>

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

size_t QuoteCount(const std::string& s) {
  return static_cast<size_t>(std::count(s.begin(), s.end(), '"'));
}

// The quote that opened the field still open at the end of `record` (which
// starts on `first_line`): quotes toggle inside/outside, commas outside
// separate fields.
CsvRecordReader::OpenQuote FindOpenQuote(const std::string& record,
                                         int first_line) {
  bool inside = false;
  int line = first_line, field = 0;
  CsvRecordReader::OpenQuote open{first_line, 0};
  for (char c : record) {
    if (c == '"') {
      inside = !inside;
      if (inside) open = {line, field};
    } else if (c == ',' && !inside) {
      ++field;
    } else if (c == '\n') {
      ++line;
    }
  }
  return open;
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

CsvRecordReader::CsvRecordReader(std::string text) : text_(std::move(text)) {
  if (text_.rfind("\xEF\xBB\xBF", 0) == 0) pos_ = 3;  // UTF-8 BOM
}

CsvRecordReader::Status CsvRecordReader::Next(
    std::vector<std::string>* fields) {
  std::string record;
  while (NextLine(&record)) {
    first_line_ = line_;
    while (QuoteCount(record) % 2 == 1) {
      std::string more;
      if (!NextLine(&more)) {
        open_quote_ = FindOpenQuote(record, first_line_);
        return Status::kUnterminated;
      }
      record += "\n" + more;
    }
    if (Trim(record).empty()) continue;
    if (!SplitCsvRecord(record, fields, &problem_)) return Status::kMalformed;
    for (std::string& field : *fields) field = Trim(field);
    return Status::kRecord;
  }
  return Status::kEnd;
}

// One physical line without its "\n" and a "\r" before it.
bool CsvRecordReader::NextLine(std::string* line) {
  if (pos_ >= text_.size()) return false;
  size_t end = text_.find('\n', pos_);
  if (end == std::string::npos) end = text_.size();
  *line = text_.substr(pos_, end - pos_);
  if (!line->empty() && line->back() == '\r') line->pop_back();
  pos_ = end + 1;
  ++line_;
  return true;
}

std::string Trim(const std::string& s) {
  size_t begin = 0, end = s.size();
  while (begin < end && std::isspace(static_cast<unsigned char>(s[begin])))
    ++begin;
  while (end > begin && std::isspace(static_cast<unsigned char>(s[end - 1])))
    --end;
  return s.substr(begin, end - begin);
}

std::string ToLower(std::string s) {
  for (char& c : s)
    c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  return s;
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
