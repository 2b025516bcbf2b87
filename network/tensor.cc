#include "network/tensor.h"

#include <sys/mman.h>

#include <atomic>

namespace posereg::network {
namespace {
std::atomic<int64_t> g_tensor_allocations{0};
}  // namespace

namespace internal {
void CountTensorAllocation() {
  g_tensor_allocations.fetch_add(1, std::memory_order_relaxed);
}
void AdviseHugePages(void* p, std::size_t bytes) {
  constexpr std::uintptr_t kHugePage = 2 << 20;
  if (bytes < 2 * kHugePage) return;
  const std::uintptr_t begin =
      (reinterpret_cast<std::uintptr_t>(p) + kHugePage - 1) & ~(kHugePage - 1);
  const std::uintptr_t end =
      (reinterpret_cast<std::uintptr_t>(p) + bytes) & ~(kHugePage - 1);
  // Advice only: where the kernel has no huge pages this changes nothing.
  if (end > begin)
    madvise(reinterpret_cast<void*>(begin), end - begin, MADV_HUGEPAGE);
}
}  // namespace internal

int64_t TensorAllocationCount() {
  return g_tensor_allocations.load(std::memory_order_relaxed);
}

}  // namespace posereg::network
