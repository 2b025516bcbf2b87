#include "src/data/skip_counter.h"

#include <sstream>

namespace posereg::data {

void SkipCounter::Add(const std::string& reason, const std::string& detail) {
  ++counts_[reason];
  if (examples_.size() < kMaxExamples) {
    examples_.push_back(detail.empty() ? reason : reason + ": " + detail);
  }
}

void SkipCounter::Merge(const SkipCounter& other) {
  for (const auto& [reason, count] : other.counts_) counts_[reason] += count;
  for (const auto& example : other.examples_) {
    if (examples_.size() >= kMaxExamples) break;
    examples_.push_back(example);
  }
}

int SkipCounter::Count(const std::string& reason) const {
  auto it = counts_.find(reason);
  return it == counts_.end() ? 0 : it->second;
}

int SkipCounter::Total() const {
  int total = 0;
  for (const auto& entry : counts_) total += entry.second;
  return total;
}

std::string SkipCounter::Summary() const {
  std::ostringstream out;
  for (const auto& [reason, count] : counts_) {
    out << "  " << count << "  " << reason << "\n";
  }
  return out.str();
}

}  // namespace posereg::data
