// CSV files as RFC 4180 defines them: records of fields separated by
// commas, a field in double quotes (inner quotes doubled) when it holds a
// comma, a double quote, CR or LF. Records end with "\n" (posereg's files
// always did; RFC 4180 readers accept it). Every CSV posereg writes goes
// through CsvTable (a file built in memory, then written atomically) or
// CsvAppender (a log that grows a flushed row at a time), and every CSV it
// reads back splits its lines with SplitCsvRecord.
//
//   util::CsvTable table({"name", "value"});
//   table.AddRow({"a, b", util::StrFormat("%.3f", 1.0)});  // "a, b" quoted
//   util::WriteFileAtomically(path, table.text(), &error);
#ifndef POSEREG_SRC_UTIL_CSV_H_
#define POSEREG_SRC_UTIL_CSV_H_

#include <fstream>
#include <string>
#include <vector>

namespace posereg::util {

// `field` as one CSV field: unchanged unless it needs quoting (above).
std::string CsvField(const std::string& field);

// One record: the fields, quoted as needed, joined by commas, then "\n".
std::string CsvRecord(const std::vector<std::string>& fields);

// Splits one record (a line without its "\n"; a trailing "\r" is dropped)
// into its fields, undoing CsvField. An empty line is one empty field.
// False with *error on a quote that is not closed or text after a closing
// quote. A field with a line break inside quotes spans two lines and is not
// read by a line-at-a-time reader: posereg writes none.
bool SplitCsvRecord(const std::string& line, std::vector<std::string>* fields,
                    std::string* error);

// A whole CSV file in memory: the header record, then one record per AddRow.
class CsvTable {
 public:
  explicit CsvTable(const std::vector<std::string>& columns);

  // Throws std::logic_error unless there is one field per column: a row
  // that does not match its header is a programming error.
  void AddRow(const std::vector<std::string>& fields);

  const std::string& text() const { return text_; }
  size_t num_columns() const { return num_columns_; }

 private:
  size_t num_columns_;
  std::string text_;
};

// A CSV log appended to one flushed record at a time, so that an
// interrupted run keeps every row written so far and a resumed run
// continues the same file: the header is written only when the file does
// not exist yet. An empty path logs nothing (logging is optional).
class CsvAppender {
 public:
  // Throws std::runtime_error naming the file when it cannot be opened.
  CsvAppender(const std::string& path, const std::vector<std::string>& columns);

  // Throws std::logic_error on a field count other than the header's, and
  // std::runtime_error when the write fails.
  void Write(const std::vector<std::string>& fields);

 private:
  std::string path_;
  size_t num_columns_;
  std::ofstream out_;
};

// printf into a string, for numeric fields in a fixed format.
std::string StrFormat(const char* format, ...)
    __attribute__((format(printf, 1, 2)));

}  // namespace posereg::util

#endif  // POSEREG_SRC_UTIL_CSV_H_
