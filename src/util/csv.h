// CSV files as RFC 4180 defines them: records of fields separated by
// commas, a field in double quotes (inner quotes doubled) when it holds a
// comma, a double quote, CR or LF. Records end with "\n" (posereg's files
// always did; RFC 4180 readers accept it). Every CSV posereg writes goes
// through CsvTable (a file built in memory, then written atomically) or
// CsvAppender (a log that grows a flushed row at a time). Every CSV it reads
// splits its records with SplitCsvRecord: files a user gives (poses,
// detections), whose quoted fields may hold line breaks, through
// CsvRecordReader, which joins a record's physical lines; posereg's own logs,
// which hold no line break in a field, a line at a time.
//
//   util::CsvTable table({"name", "value"});
//   table.AddRow({"a, b", util::StrFormat("%.3f", 1.0)});  // "a, b" quoted
//   util::WriteFileAtomically(path, table.text(), &error);
//
//   util::CsvRecordReader records(text);  // the whole file
//   std::vector<std::string> fields;
//   while (records.Next(&fields) == util::CsvRecordReader::Status::kRecord) {
//     ...  // fields of the record starting on line records.line()
//   }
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
// quote. `line` may be a whole record holding line breaks inside quotes
// (CsvRecordReader passes one); a reader that splits a file a line at a time
// cannot read such a field, and posereg writes none.
bool SplitCsvRecord(const std::string& line, std::vector<std::string>* fields,
                    std::string* error);

// The records of a whole RFC 4180 text, one per Next():
// - a UTF-8 byte order mark at the start is dropped;
// - physical lines end with "\n" (a "\r" before it is dropped, so CRLF files
//   read as LF files) and are numbered from 1;
// - a quoted field may hold line breaks: physical lines are joined with "\n"
//   while the record holds an odd number of double quotes, i.e. while a
//   quoted field is open (inside quotes every literal quote is doubled, so
//   the count is even exactly when no field is open);
// - a blank record (only white space) is skipped;
// - the record is split by SplitCsvRecord and every field is Trim()med.
class CsvRecordReader {
 public:
  enum class Status {
    kRecord,        // *fields holds the next record
    kEnd,           // no record is left
    kUnterminated,  // a quoted field is still open at the end: open_quote()
    kMalformed,     // SplitCsvRecord refused the record: problem()
  };

  // Where the quoted field that is never closed starts.
  struct OpenQuote {
    int line = 0;   // physical line of its opening quote
    int field = 0;  // zero-based field index in the record
  };

  explicit CsvRecordReader(std::string text);

  // The next record that is not blank. After kRecord, kUnterminated and
  // kMalformed, line() is the record's first physical line. Once it has
  // returned kUnterminated, every later call returns kEnd.
  Status Next(std::vector<std::string>* fields);

  int line() const { return first_line_; }
  const OpenQuote& open_quote() const { return open_quote_; }
  // SplitCsvRecord's words, after kMalformed.
  const std::string& problem() const { return problem_; }

 private:
  bool NextLine(std::string* line);

  std::string text_;
  size_t pos_ = 0;
  int line_ = 0;  // the physical line NextLine returned last
  int first_line_ = 0;
  OpenQuote open_quote_;
  std::string problem_;
};

// `s` without leading and trailing white space (std::isspace; in the
// default "C" locale space, \t, \n, \v, \f, \r), as CsvRecordReader trims
// fields.
std::string Trim(const std::string& s);

// `s` with every byte std::tolower'ed (ASCII lower case in the default "C"
// locale), for header names matched case-insensitively.
std::string ToLower(std::string s);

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
