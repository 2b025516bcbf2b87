#include "src/util/csv.h"

#include <gtest/gtest.h>

#include <stdexcept>
#include <string>
#include <vector>

#include "src/util/atomic_file.h"
#include "tests/fixtures/scoped_temp_dir.h"

namespace posereg::util {
namespace {

TEST(CsvFieldTest, QuotesOnlyWhatRfc4180Requires) {
  EXPECT_EQ(CsvField("plain text; with (punctuation)"),
            "plain text; with (punctuation)");
  EXPECT_EQ(CsvField(""), "");
  EXPECT_EQ(CsvField("a,b"), "\"a,b\"");
  EXPECT_EQ(CsvField("say \"hi\""), "\"say \"\"hi\"\"\"");
  EXPECT_EQ(CsvField("two\nlines"), "\"two\nlines\"");
  EXPECT_EQ(CsvField("cr\r"), "\"cr\r\"");
}

TEST(CsvRecordTest, JoinsWithCommasAndEndsTheLine) {
  EXPECT_EQ(CsvRecord({"a", "1.5", "", "x,y"}), "a,1.5,,\"x,y\"\n");
  EXPECT_EQ(CsvRecord({}), "\n");
}

TEST(SplitCsvRecordTest, UndoesTheQuoting) {
  const std::vector<std::string> fields = {
      "skipped: the head has 10, 20 parameters",
      "",
      "\"quoted\"",
      "3.25",
      "a\"b",
      ","};
  std::string line = CsvRecord(fields);
  line.pop_back();  // the "\n"
  std::vector<std::string> back;
  std::string error;
  ASSERT_TRUE(SplitCsvRecord(line, &back, &error)) << error;
  EXPECT_EQ(back, fields);
}

TEST(SplitCsvRecordTest, EmptyFieldsAndLineEnds) {
  std::vector<std::string> f;
  std::string error;
  ASSERT_TRUE(SplitCsvRecord("a,,b,", &f, &error));
  EXPECT_EQ(f, (std::vector<std::string>{"a", "", "b", ""}));
  ASSERT_TRUE(SplitCsvRecord("", &f, &error));
  EXPECT_EQ(f, (std::vector<std::string>{""}));
  ASSERT_TRUE(SplitCsvRecord("x,y\r", &f, &error));
  EXPECT_EQ(f, (std::vector<std::string>{"x", "y"}));
  ASSERT_TRUE(SplitCsvRecord("\"\",1", &f, &error));
  EXPECT_EQ(f, (std::vector<std::string>{"", "1"}));
}

TEST(SplitCsvRecordTest, RefusesBrokenQuoting) {
  std::vector<std::string> f;
  std::string error;
  EXPECT_FALSE(SplitCsvRecord("a,\"open", &f, &error));
  EXPECT_NE(error.find("column 3"), std::string::npos) << error;
  EXPECT_FALSE(SplitCsvRecord("\"closed\"x,b", &f, &error));
  EXPECT_NE(error.find("after the closing quote"), std::string::npos) << error;
}

using Status = CsvRecordReader::Status;
using Fields = std::vector<std::string>;

TEST(CsvRecordReaderTest, AQuotedFieldSpansLinesAndTheRecordIsAtItsFirst) {
  CsvRecordReader records("h1,h2\n1,\"two\nlines, \"\"quoted\"\"\"\n3,4");
  Fields f;
  ASSERT_EQ(records.Next(&f), Status::kRecord);
  EXPECT_EQ(f, (Fields{"h1", "h2"}));
  EXPECT_EQ(records.line(), 1);
  ASSERT_EQ(records.Next(&f), Status::kRecord);
  EXPECT_EQ(f, (Fields{"1", "two\nlines, \"quoted\""}));
  EXPECT_EQ(records.line(), 2);
  ASSERT_EQ(records.Next(&f), Status::kRecord);  // no "\n" at the end
  EXPECT_EQ(f, (Fields{"3", "4"}));
  EXPECT_EQ(records.line(), 4);
  EXPECT_EQ(records.Next(&f), Status::kEnd);
  EXPECT_EQ(records.Next(&f), Status::kEnd);
}

TEST(CsvRecordReaderTest, CrlfReadsAsLf) {
  CsvRecordReader records("a,b\r\n\"x\r\ny\",2\r\nc,\r\n");
  Fields f;
  ASSERT_EQ(records.Next(&f), Status::kRecord);
  EXPECT_EQ(f, (Fields{"a", "b"}));
  ASSERT_EQ(records.Next(&f), Status::kRecord);
  EXPECT_EQ(f, (Fields{"x\ny", "2"}));
  EXPECT_EQ(records.line(), 2);
  ASSERT_EQ(records.Next(&f), Status::kRecord);
  EXPECT_EQ(f, (Fields{"c", ""}));
  EXPECT_EQ(records.line(), 4);
  EXPECT_EQ(records.Next(&f), Status::kEnd);
}

TEST(CsvRecordReaderTest, DropsAUtf8ByteOrderMark) {
  CsvRecordReader records("\xEF\xBB\xBFsample_id,class\nx,car\n");
  Fields f;
  ASSERT_EQ(records.Next(&f), Status::kRecord);
  EXPECT_EQ(f, (Fields{"sample_id", "class"}));
  EXPECT_EQ(records.line(), 1);
  ASSERT_EQ(records.Next(&f), Status::kRecord);
  EXPECT_EQ(f, (Fields{"x", "car"}));
  EXPECT_EQ(records.line(), 2);
}

TEST(CsvRecordReaderTest, SkipsBlankRecordsAndTrimsFields) {
  CsvRecordReader records("\n a , b\t\n\n   \n\t\r\n\" q \",,c \n\n");
  Fields f;
  ASSERT_EQ(records.Next(&f), Status::kRecord);
  EXPECT_EQ(f, (Fields{"a", "b"}));
  EXPECT_EQ(records.line(), 2);
  ASSERT_EQ(records.Next(&f), Status::kRecord);
  EXPECT_EQ(f, (Fields{"q", "", "c"}));  // inside quotes too
  EXPECT_EQ(records.line(), 6);
  EXPECT_EQ(records.Next(&f), Status::kEnd);
  EXPECT_EQ(CsvRecordReader("").Next(&f), Status::kEnd);
  EXPECT_EQ(CsvRecordReader("\xEF\xBB\xBF\r\n \n").Next(&f), Status::kEnd);
}

TEST(CsvRecordReaderTest, AnUnterminatedQuoteIsFoundWhereItOpens) {
  // Line 3 opens a quoted field that line 4 closes; line 4's third field
  // opens one that nothing closes.
  CsvRecordReader records("h1,h2,h3\n1,2,3\n4,\"closed\nx\",\"open\nz\n");
  Fields f;
  ASSERT_EQ(records.Next(&f), Status::kRecord);
  ASSERT_EQ(records.Next(&f), Status::kRecord);
  ASSERT_EQ(records.Next(&f), Status::kUnterminated);
  EXPECT_EQ(records.line(), 3);
  EXPECT_EQ(records.open_quote().line, 4);
  EXPECT_EQ(records.open_quote().field, 2);
  EXPECT_EQ(records.Next(&f), Status::kEnd);

  CsvRecordReader first("\"a,b\n");
  ASSERT_EQ(first.Next(&f), Status::kUnterminated);
  EXPECT_EQ(first.line(), 1);
  EXPECT_EQ(first.open_quote().line, 1);
  EXPECT_EQ(first.open_quote().field, 0);
}

TEST(CsvRecordReaderTest, AMalformedRecordGivesSplitCsvRecordsProblem) {
  CsvRecordReader records("a,b\n\n\"x\"y,\"2\n\"\nc,d\n");
  Fields f;
  ASSERT_EQ(records.Next(&f), Status::kRecord);
  ASSERT_EQ(records.Next(&f), Status::kMalformed);
  EXPECT_EQ(records.line(), 3);
  EXPECT_EQ(records.problem(), "text after the closing quote at column 3");
  ASSERT_EQ(records.Next(&f), Status::kRecord);  // the next record
  EXPECT_EQ(f, (Fields{"c", "d"}));
  EXPECT_EQ(records.line(), 5);
}

TEST(TrimTest, DropsBlanksAtBothEnds) {
  EXPECT_EQ(Trim(" \t a b \r\n"), "a b");
  EXPECT_EQ(Trim("ab"), "ab");
  EXPECT_EQ(Trim(" \t "), "");
  EXPECT_EQ(Trim(""), "");
}

TEST(ToLowerTest, LowersAsciiOnly) {
  EXPECT_EQ(ToLower("Azimuth_DEG 1"), "azimuth_deg 1");
  EXPECT_EQ(ToLower("\xC3\x89t\xC3\xA9"), "\xC3\x89t\xC3\xA9");
}

TEST(CsvTableTest, HeaderThenRows) {
  CsvTable table({"solver", "status", "seconds"});
  table.AddRow({"adam", "ok", StrFormat("%.4f", 1.5)});
  table.AddRow({"ceres_bfgs", "skipped: 3 parameters, too many", "-1.0000"});
  EXPECT_EQ(table.num_columns(), 3u);
  EXPECT_EQ(table.text(),
            "solver,status,seconds\n"
            "adam,ok,1.5000\n"
            "ceres_bfgs,\"skipped: 3 parameters, too many\",-1.0000\n");
}

TEST(CsvTableTest, ARowThatDoesNotMatchTheHeaderThrows) {
  CsvTable table({"a", "b"});
  EXPECT_THROW(table.AddRow({"1"}), std::logic_error);
  EXPECT_THROW(table.AddRow({"1", "2", "3"}), std::logic_error);
  EXPECT_EQ(table.text(), "a,b\n");
}

TEST(CsvAppenderTest, WritesTheHeaderOnceAndContinuesAnExistingFile) {
  const test_util::ScopedTempDir dir("csv_appender");
  const std::string path = dir.File("log.csv");
  {
    CsvAppender log(path, {"class", "cost"});
    log.Write({"car", "0.5"});
  }
  std::string text;
  ASSERT_TRUE(ReadFile(path, &text));
  EXPECT_EQ(text, "class,cost\ncar,0.5\n");  // flushed row by row
  {
    CsvAppender log(path, {"class", "cost"});  // a resumed run
    log.Write({"dining,table", "0.25"});
    EXPECT_THROW(log.Write({"too", "many", "fields"}), std::logic_error);
  }
  ASSERT_TRUE(ReadFile(path, &text));
  EXPECT_EQ(text, "class,cost\ncar,0.5\n\"dining,table\",0.25\n");
}

TEST(CsvAppenderTest, AnEmptyPathLogsNothing) {
  CsvAppender log("", {"a"});
  EXPECT_NO_THROW(log.Write({"1"}));
}

TEST(CsvAppenderTest, AnUnwritablePathThrowsNamingIt) {
  try {
    CsvAppender log("/nonexistent_dir_for_csv_test/log.csv", {"a"});
    FAIL() << "no exception";
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find("/nonexistent_dir_for_csv_test"),
              std::string::npos);
  }
}

TEST(StrFormatTest, FormatsLikePrintf) {
  EXPECT_EQ(StrFormat("%d,%.4f,%.9g,%lld", 3, 0.5, 1.0 / 3, 12345678901LL),
            "3,0.5000,0.333333333,12345678901");
  EXPECT_EQ(StrFormat("%s", std::string(300, 'x').c_str()),
            std::string(300, 'x'));
  EXPECT_EQ(StrFormat("%s", ""), "");
}

}  // namespace
}  // namespace posereg::util
