#include "src/util/progress.h"

#include <atomic>
#include <cstdio>

namespace posereg::util {
namespace {
std::atomic<bool> g_enabled{true};

std::string FormatSeconds(double s) {
  char buf[32];
  if (s < 120) {
    std::snprintf(buf, sizeof(buf), "%.1fs", s);
  } else if (s < 7200) {
    std::snprintf(buf, sizeof(buf), "%dm%02ds", static_cast<int>(s) / 60,
                  static_cast<int>(s) % 60);
  } else {
    std::snprintf(buf, sizeof(buf), "%dh%02dm", static_cast<int>(s) / 3600,
                  (static_cast<int>(s) / 60) % 60);
  }
  return buf;
}
}  // namespace

Progress::Progress(std::string label, int64_t total, int64_t already_done,
                   double min_interval_seconds)
    : label_(std::move(label)),
      total_(total),
      resumed_(already_done),
      done_(already_done),
      min_interval_(min_interval_seconds),
      start_(std::chrono::steady_clock::now()),
      last_print_(start_) {}

void Progress::SetEnabled(bool enabled) { g_enabled = enabled; }

double Progress::ElapsedSeconds() const {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() -
                                       start_)
      .count();
}

double Progress::Rate() const {
  const double elapsed = ElapsedSeconds();
  return elapsed > 0 ? (done_ - resumed_) / elapsed : 0.0;
}

void Progress::Add(int64_t n) {
  std::lock_guard<std::mutex> lock(mutex_);
  done_ += n;
  const auto now = std::chrono::steady_clock::now();
  if (std::chrono::duration<double>(now - last_print_).count() >=
      min_interval_) {
    last_print_ = now;
    Print(false);
  }
}

void Progress::Finish() {
  std::lock_guard<std::mutex> lock(mutex_);
  if (finished_) return;
  finished_ = true;
  Print(true);
}

void Progress::Print(bool final_line) {
  if (!g_enabled) return;
  const double elapsed = ElapsedSeconds();
  const double rate = elapsed > 0 ? (done_ - resumed_) / elapsed : 0.0;
  std::string line = label_ + ": " + std::to_string(done_);
  char buf[160];
  if (total_ > 0) {
    std::snprintf(buf, sizeof(buf), "/%lld (%.1f%%)",
                  static_cast<long long>(total_), 100.0 * done_ / total_);
    line += buf;
  }
  std::snprintf(buf, sizeof(buf), "  %.1f/s  elapsed %s", rate,
                FormatSeconds(elapsed).c_str());
  line += buf;
  if (!final_line && total_ > 0 && rate > 0) {
    line += "  eta " + FormatSeconds((total_ - done_) / rate);
  }
  if (final_line) line += "  done";
  std::fprintf(stderr, "%s\n", line.c_str());
}

}  // namespace posereg::util
