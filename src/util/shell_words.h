// Splits a flag list typed as one string (compare's --fit_args) into words
// the way a POSIX shell would, without expansion: whitespace separates
// words; '...' keeps everything literally; "..." keeps everything but lets
// \" and \\ stand for " and \; outside quotes a backslash keeps the next
// character. So --fit_args="--loss=log:huber:0.5 --schedule='step:5:0.1'"
// gives two words, and a value with a space can be quoted.
#ifndef POSEREG_SRC_UTIL_SHELL_WORDS_H_
#define POSEREG_SRC_UTIL_SHELL_WORDS_H_

#include <string>
#include <vector>

namespace posereg::util {

// False with *error on an unclosed quote or a trailing backslash.
bool SplitShellWords(const std::string& text, std::vector<std::string>* words,
                     std::string* error);

}  // namespace posereg::util

#endif  // POSEREG_SRC_UTIL_SHELL_WORDS_H_
