// The matrix product of the layer kernels (kernels.h), threaded without
// Eigen's own threading, and the thread settings all kernels share.
#ifndef POSEREG_NETWORK_GEMM_H_
#define POSEREG_NETWORK_GEMM_H_

#include <cstdint>

namespace posereg::network {

// Number of threads the kernels use (omp_get_max_threads(), at least 1).
int KernelThreads();
// Kernels split work over threads only when it exceeds this many scalar
// operations (default 2^18): waking threads costs far more than tiny layers
// (and on a loaded machine a sleeping thread costs a scheduler time slice).
// Tests set 0 to force the parallel code paths.
void SetMinParallelWork(int64_t work);
int64_t MinParallelWork();

// Matrix product on row-major arrays (the building block of the inner-product
// and convolution kernels):
//   C [m, n] = op(A) op(B)      (C += op(A) op(B) when accumulate)
// op(A) = A [m, k] (row stride lda), or with trans_a A^T for A [k, m]
// (row stride lda); op(B) likewise [k, n], or B^T for B [n, k]; C has row
// stride ldc. With more than MinParallelWork() multiply-adds the larger of
// C's two dimensions is cut into one block per thread (KernelThreads()), and
// each thread runs Eigen's blocked single-threaded kernel on its block: the
// threads never wait for each other inside the product (Eigen's own threading
// shares packed panels through spin-waits, which costs milliseconds per
// product when a core is taken by another process). Products with m == 1 or
// n == 1 are matrix-vector products.
template <typename T>
void Gemm(bool trans_a, bool trans_b, int64_t m, int64_t n, int64_t k,
          const T* a, int64_t lda, const T* b, int64_t ldb, T* c, int64_t ldc,
          bool accumulate = false);

}  // namespace posereg::network

#endif  // POSEREG_NETWORK_GEMM_H_
