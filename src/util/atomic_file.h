// Outputs are written atomically: to "<path>.tmp.<pid>" beside the target,
// then renamed over it, so a crash or Ctrl-C never leaves a half-written file
// under the final name.
#ifndef POSEREG_SRC_UTIL_ATOMIC_FILE_H_
#define POSEREG_SRC_UTIL_ATOMIC_FILE_H_

#include <string>

namespace posereg::util {

// Temporary name in the same directory (rename is atomic only within one
// file system).
std::string TemporaryPathFor(const std::string& path);

// Renames tmp to path; returns false and fills *error on failure.
bool CommitTemporary(const std::string& tmp, const std::string& path,
                     std::string* error);

// Writes the whole string atomically.
bool WriteFileAtomically(const std::string& path, const std::string& contents,
                         std::string* error);

// Reads a whole file; false if it cannot be opened.
bool ReadFile(const std::string& path, std::string* contents);

// Creates a directory and its parents; false with *error on failure.
bool MakeDirectories(const std::string& path, std::string* error);

bool FileExists(const std::string& path);

}  // namespace posereg::util

#endif  // POSEREG_SRC_UTIL_ATOMIC_FILE_H_
