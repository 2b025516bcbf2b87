#include "src/util/shell_words.h"

#include <gtest/gtest.h>

#include <string>
#include <vector>

namespace posereg::util {
namespace {

std::vector<std::string> Words(const std::string& text) {
  std::vector<std::string> words;
  std::string error;
  EXPECT_TRUE(SplitShellWords(text, &words, &error)) << text << ": " << error;
  return words;
}

TEST(SplitShellWordsTest, WhitespaceSeparatesWords) {
  EXPECT_EQ(Words("  --a=1\t--b=2 \n--c "),
            (std::vector<std::string>{"--a=1", "--b=2", "--c"}));
  EXPECT_TRUE(Words("").empty());
  EXPECT_TRUE(Words("   ").empty());
}

TEST(SplitShellWordsTest, QuotesKeepSpacesAndAreRemoved) {
  EXPECT_EQ(Words("--name='two words' --x=\"a b\""),
            (std::vector<std::string>{"--name=two words", "--x=a b"}));
  EXPECT_EQ(Words("''"), (std::vector<std::string>{""}));
  EXPECT_EQ(Words("'a\"b' \"c'd\""), (std::vector<std::string>{"a\"b", "c'd"}));
}

TEST(SplitShellWordsTest, BackslashesEscapeAsInAShell) {
  EXPECT_EQ(Words("a\\ b"), (std::vector<std::string>{"a b"}));
  EXPECT_EQ(Words("\"q\\\"uote \\\\ \\n\""),
            (std::vector<std::string>{"q\"uote \\ \\n"}));
  EXPECT_EQ(Words("'\\'"), (std::vector<std::string>{"\\"}));
}

TEST(SplitShellWordsTest, RefusesUnclosedQuotesAndTrailingBackslash) {
  std::vector<std::string> words;
  std::string error;
  EXPECT_FALSE(SplitShellWords("--a='x", &words, &error));
  EXPECT_NE(error.find("unclosed '"), std::string::npos) << error;
  EXPECT_FALSE(SplitShellWords("--a=\"x", &words, &error));
  EXPECT_NE(error.find("unclosed \""), std::string::npos) << error;
  EXPECT_FALSE(SplitShellWords("x\\", &words, &error));
  EXPECT_NE(error.find("trailing backslash"), std::string::npos) << error;
}

}  // namespace
}  // namespace posereg::util
