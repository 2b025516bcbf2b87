#include "network/gemm.h"

#include <omp.h>

#include <algorithm>

#include "network/gemm_parts.h"

namespace posereg::network {

using gemm::GemmPart;
using gemm::KeepBlock;
using gemm::RunParts;
using gemm::ThreadsFor;
using gemm::ZeroBlock;

int KernelThreads() { return std::max(1, omp_get_max_threads()); }

template <typename T>
void Gemm(bool trans_a, bool trans_b, int64_t m, int64_t n, int64_t k,
          const T* a, int64_t lda, const T* b, int64_t ldb, T* c, int64_t ldc,
          bool accumulate) {
  if (m <= 0 || n <= 0) return;
  RunParts(ThreadsFor(m * n * k), [&](int part, int parts) {
    if (accumulate) {
      GemmPart(part, parts, trans_a, trans_b, m, n, k, a, lda, b, ldb, c, ldc,
               KeepBlock());
    } else {
      GemmPart(part, parts, trans_a, trans_b, m, n, k, a, lda, b, ldb, c, ldc,
               ZeroBlock<T>{c, ldc});
    }
  });
}

void SetMinParallelWork(int64_t work) { gemm::g_min_parallel_work.store(work); }
int64_t MinParallelWork() { return gemm::g_min_parallel_work.load(); }

template void Gemm<float>(bool, bool, int64_t, int64_t, int64_t, const float*,
                          int64_t, const float*, int64_t, float*, int64_t,
                          bool);
template void Gemm<double>(bool, bool, int64_t, int64_t, int64_t, const double*,
                           int64_t, const double*, int64_t, double*, int64_t,
                           bool);

}  // namespace posereg::network
