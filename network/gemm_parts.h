// The pieces of the threaded GEMM (gemm.h) that the layer kernels
// (kernels.cc) build on: C is cut into one block per thread, each block is
// prepared (zero, a bias, or kept to accumulate), gets += op(A) op(B) from
// Eigen's single-threaded blocked kernel, and is post-processed (a fused
// ReLU) while it is still in cache. Internal to network/.
#ifndef POSEREG_NETWORK_GEMM_PARTS_H_
#define POSEREG_NETWORK_GEMM_PARTS_H_

#include <glog/logging.h>
#include <omp.h>

#include <Eigen/Core>
#include <algorithm>
#include <atomic>
#include <cstdint>
#include <cstdlib>
#include <utility>

namespace posereg::network::gemm {

template <typename T>
using RowMatrix =
    Eigen::Matrix<T, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;

// MinParallelWork(), read by every kernel call (one instance: inline).
inline std::atomic<int64_t> g_min_parallel_work{int64_t{1} << 18};
inline bool Parallel(int64_t work) {
  return work > g_min_parallel_work.load(std::memory_order_relaxed);
}

// Eigen's packing buffers for one thread, kept for the thread's lifetime and
// grown as needed: Eigen's product allocates them per call, and on this
// machine a fresh multi-megabyte buffer costs hundreds of page faults per
// product (Eigen's own threaded product allocates once in the calling
// thread; a worker thread's allocation goes through its own malloc arena,
// which returns large blocks to the system).
template <typename T>
T* ThreadPackingBuffer(int which, int64_t elements) {
  struct Buffer {
    T* data = nullptr;
    int64_t capacity = 0;
    ~Buffer() { std::free(data); }
  };
  static thread_local Buffer buffers[2];
  Buffer& b = buffers[which];
  if (elements > b.capacity) {
    std::free(b.data);
    const std::size_t bytes = (sizeof(T) * elements + 63) / 64 * 64;
    b.data = static_cast<T*>(std::aligned_alloc(64, bytes));
    CHECK(b.data != nullptr) << "out of memory: GEMM packing buffer";
    b.capacity = elements;
  }
  return b.data;
}

// Blocking sizes as Eigen computes them for a single-threaded product with a
// row-major destination (the problem is transposed to a column-major one,
// hence mc from the columns), with this thread's persistent buffers.
template <typename T>
class ThreadBlocking : public Eigen::internal::level3_blocking<T, T> {
 public:
  ThreadBlocking(int64_t rows, int64_t cols, int64_t depth) {
    Eigen::Index kc = depth, mc = cols, nc = rows;
    Eigen::internal::computeProductBlockingSizes<T, T, 1, Eigen::Index>(
        kc, mc, nc, Eigen::Index(1));
    this->m_kc = kc;
    this->m_mc = mc;
    this->m_nc = nc;
    this->m_blockA = ThreadPackingBuffer<T>(0, kc * mc);
    this->m_blockB = ThreadPackingBuffer<T>(1, kc * nc);
  }
};

// C [m, n] += op(A) op(B) on one thread. Eigen's blocked kernel is called
// directly (internal::general_matrix_matrix_product with no parallel info,
// as Eigen's own product evaluator does per thread) so that it never starts
// threads of its own; the row-major destination with LhsOrder/RhsOrder
// describing op(A)/op(B) mirrors what Eigen's evaluator passes.
template <typename T, int LhsOrder, int RhsOrder>
void BlockedGemm(int64_t m, int64_t n, int64_t k, const T* a, int64_t lda,
                 const T* b, int64_t ldb, T* c, int64_t ldc) {
  using Eigen::Index;
  ThreadBlocking<T> blocking(m, n, k);
  Eigen::internal::general_matrix_matrix_product<
      Index, T, LhsOrder, false, T, RhsOrder, false, Eigen::RowMajor,
      1>::run(m, n, k, a, lda, b, ldb, c, 1, ldc, T(1), blocking, nullptr);
}

template <typename T>
using StridedMap = Eigen::Map<const RowMatrix<T>, 0, Eigen::OuterStride<>>;

// The stored matrix behind op(X) [rows, cols]: X [rows, cols] with row
// stride ld, or X [cols, rows] when trans (op(X) = X^T).
template <typename T>
StridedMap<T> StoredMap(const T* x, bool trans, int64_t rows, int64_t cols,
                        int64_t ld) {
  return trans ? StridedMap<T>(x, cols, rows, Eigen::OuterStride<>(ld))
               : StridedMap<T>(x, rows, cols, Eigen::OuterStride<>(ld));
}

// C [m, n] += op(A) op(B), single-threaded.
template <typename T>
void GemmAccumulate(bool ta, bool tb, int64_t m, int64_t n, int64_t k,
                    const T* a, int64_t lda, const T* b, int64_t ldb, T* c,
                    int64_t ldc) {
  if (m <= 0 || n <= 0 || k <= 0) return;
  if (m == 1 || n == 1) {
    // Matrix-vector products: Eigen's product of a one-row (one-column)
    // destination is a GEMV, which Eigen never threads.
    Eigen::Map<RowMatrix<T>, 0, Eigen::OuterStride<>> C(
        c, m, n, Eigen::OuterStride<>(ldc));
    const StridedMap<T> A = StoredMap(a, ta, m, k, lda);
    const StridedMap<T> B = StoredMap(b, tb, k, n, ldb);
    auto run = [&](const auto& op_a, const auto& op_b) {
      C.noalias() += op_a * op_b;
    };
    if (ta && tb) {
      run(A.transpose(), B.transpose());
    } else if (ta) {
      run(A.transpose(), B);
    } else if (tb) {
      run(A, B.transpose());
    } else {
      run(A, B);
    }
    return;
  }
  constexpr int R = Eigen::RowMajor, Cm = Eigen::ColMajor;
  if (!ta && !tb) {
    BlockedGemm<T, R, R>(m, n, k, a, lda, b, ldb, c, ldc);
  } else if (!ta && tb) {
    BlockedGemm<T, R, Cm>(m, n, k, a, lda, b, ldb, c, ldc);
  } else if (ta && !tb) {
    BlockedGemm<T, Cm, R>(m, n, k, a, lda, b, ldb, c, ldc);
  } else {
    BlockedGemm<T, Cm, Cm>(m, n, k, a, lda, b, ldb, c, ldc);
  }
}

// The block [row0, row1) x [col0, col1) of C that part `part` of `parts`
// computes: the larger dimension of C is cut (the operand it indexes is the
// larger one, so each thread reads only its share of it), columns in
// multiples of 16 (one AVX-512 register of floats), rows in multiples of 4.
struct GemmBlock {
  int64_t row0 = 0, row1 = 0, col0 = 0, col1 = 0;
  bool empty() const { return row1 <= row0 || col1 <= col0; }
};

inline std::pair<int64_t, int64_t> SplitRange(int64_t size, int part, int parts,
                                              int64_t granule) {
  const int64_t chunk = (size + parts - 1) / parts;
  const int64_t step = (chunk + granule - 1) / granule * granule;
  const int64_t begin = std::min(size, part * step);
  return {begin, std::min(size, begin + step)};
}

inline GemmBlock GemmPartBlock(int64_t m, int64_t n, int part, int parts) {
  GemmBlock b;
  if (parts <= 1) {
    b.row1 = m;
    b.col1 = n;
    return b;
  }
  constexpr int64_t kColGranule = 16, kRowGranule = 4;
  const bool split_cols =
      n >= m ? n >= parts * kColGranule : m < parts * kRowGranule;
  if (split_cols) {
    std::tie(b.col0, b.col1) = SplitRange(n, part, parts, kColGranule);
    b.row1 = m;
  } else {
    std::tie(b.row0, b.row1) = SplitRange(m, part, parts, kRowGranule);
    b.col1 = n;
  }
  return b;
}

// Part `part` of `parts` of C = op(A) op(B) (see Gemm): init(block) prepares
// the block of C (zero, bias, or nothing to accumulate), then the block gets
// += op(A) op(B), then post(block) runs on it while it is still in cache
// (e.g. a fused ReLU).
struct NoPost {
  void operator()(const GemmBlock&) const {}
};
template <typename T, typename Init, typename Post = NoPost>
void GemmPart(int part, int parts, bool ta, bool tb, int64_t m, int64_t n,
              int64_t k, const T* a, int64_t lda, const T* b, int64_t ldb, T* c,
              int64_t ldc, Init&& init, Post&& post = Post()) {
  const GemmBlock blk = GemmPartBlock(m, n, part, parts);
  if (blk.empty()) return;
  init(blk);
  // op(A)[row0.., :] starts at row row0 of A, or column row0 of A^T.
  const T* a0 = ta ? a + blk.row0 : a + blk.row0 * lda;
  const T* b0 = tb ? b + blk.col0 * ldb : b + blk.col0;
  GemmAccumulate(ta, tb, blk.row1 - blk.row0, blk.col1 - blk.col0, k, a0, lda,
                 b0, ldb, c + blk.row0 * ldc + blk.col0, ldc);
  post(blk);
}

// max(C, 0) on a block when `enabled` (a ReLU fused into the layer).
template <typename T>
struct ReluBlock {
  T* c;
  int64_t ldc;
  bool enabled;
  void operator()(const GemmBlock& b) const {
    if (!enabled) return;
    for (int64_t r = b.row0; r < b.row1; ++r) {
      T* row = c + r * ldc;
#pragma omp simd
      for (int64_t j = b.col0; j < b.col1; ++j)
        row[j] = row[j] > T(0) ? row[j] : T(0);
    }
  }
};

// Sets a block of C to zero.
template <typename T>
struct ZeroBlock {
  T* c;
  int64_t ldc;
  void operator()(const GemmBlock& b) const {
    for (int64_t r = b.row0; r < b.row1; ++r)
      std::fill(c + r * ldc + b.col0, c + r * ldc + b.col1, T(0));
  }
};
// Leaves a block of C as it is (accumulate).
struct KeepBlock {
  void operator()(const GemmBlock&) const {}
};
// C[r, j] = bias[j] (kPerColumn) or bias[r] (null bias: zero).
template <typename T, bool kPerColumn>
struct BiasBlock {
  T* c;
  int64_t ldc;
  const T* bias;
  void operator()(const GemmBlock& b) const {
    for (int64_t r = b.row0; r < b.row1; ++r) {
      T* row = c + r * ldc;
      if (bias == nullptr) {
        std::fill(row + b.col0, row + b.col1, T(0));
      } else if constexpr (kPerColumn) {
        std::copy(bias + b.col0, bias + b.col1, row + b.col0);
      } else {
        std::fill(row + b.col0, row + b.col1, bias[r]);
      }
    }
  }
};
template <typename T>
using ColumnBiasBlock = BiasBlock<T, true>;  // inner product: bias per output
template <typename T>
using RowBiasBlock = BiasBlock<T, false>;  // convolution: bias per channel

// Runs fn(part, parts) on `threads` threads (one parallel region), or
// fn(0, 1) inline when threads <= 1.
template <typename Fn>
void RunParts(int threads, Fn&& fn) {
  if (threads <= 1) {
    fn(0, 1);
    return;
  }
#pragma omp parallel num_threads(threads)
  fn(omp_get_thread_num(), omp_get_num_threads());
}

// Threads to use for `work` scalar operations.
inline int ThreadsFor(int64_t work) {
  return Parallel(work) ? std::max(1, omp_get_max_threads()) : 1;
}

}  // namespace posereg::network::gemm

#endif  // POSEREG_NETWORK_GEMM_PARTS_H_
