// SkipCounter: what a reader or a filter left out or patched, by reason.
#ifndef POSEREG_SRC_DATA_SKIP_COUNTER_H_
#define POSEREG_SRC_DATA_SKIP_COUNTER_H_

#include <map>
#include <string>
#include <vector>

namespace posereg::data {

// Counts what a reader or a filter left out or patched, by reason, keeping
// the first few details ("file: what") for the report.
class SkipCounter {
 public:
  static constexpr size_t kMaxExamples = 10;

  void Add(const std::string& reason, const std::string& detail = "");
  void Merge(const SkipCounter& other);
  int Count(const std::string& reason) const;
  int Total() const;
  bool empty() const { return counts_.empty(); }
  const std::map<std::string, int>& counts() const { return counts_; }
  // "reason: detail" for the first kMaxExamples additions.
  const std::vector<std::string>& examples() const { return examples_; }
  // One line per reason, "  <count>  <reason>", sorted by reason.
  std::string Summary() const;

 private:
  std::map<std::string, int> counts_;
  std::vector<std::string> examples_;
};

}  // namespace posereg::data

#endif  // POSEREG_SRC_DATA_SKIP_COUNTER_H_
