#include "src/util/shell_words.h"

namespace posereg::util {

bool SplitShellWords(const std::string& text, std::vector<std::string>* words,
                     std::string* error) {
  words->clear();
  std::string word;
  bool in_word = false;  // a word has started (it may be empty: '')
  char quote = 0;        // the open quote, or 0
  for (size_t i = 0; i < text.size(); ++i) {
    const char c = text[i];
    if (quote == '\'') {
      if (c == '\'') {
        quote = 0;
      } else {
        word += c;
      }
      continue;
    }
    if (quote == '"') {
      if (c == '"') {
        quote = 0;
      } else if (c == '\\' && i + 1 < text.size() &&
                 (text[i + 1] == '"' || text[i + 1] == '\\')) {
        word += text[++i];
      } else {
        word += c;
      }
      continue;
    }
    if (c == ' ' || c == '\t' || c == '\n') {
      if (in_word) words->push_back(word);
      word.clear();
      in_word = false;
      continue;
    }
    in_word = true;
    if (c == '\'' || c == '"') {
      quote = c;
    } else if (c == '\\') {
      if (i + 1 == text.size()) {
        *error = "'" + text + "': trailing backslash";
        return false;
      }
      word += text[++i];
    } else {
      word += c;
    }
  }
  if (quote != 0) {
    *error = "'" + text + "': unclosed " + std::string(1, quote);
    return false;
  }
  if (in_word) words->push_back(word);
  return true;
}

}  // namespace posereg::util
