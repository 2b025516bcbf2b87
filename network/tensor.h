// Dense float32 (or double) tensors in NCHW layout.
//
// A TensorT<T> is a shape (rank <= 4, row-major / C order, so the last index
// varies fastest) plus either
//   - owned storage: 64-byte aligned, zero-initialised, with a capacity that
//     only grows (Resize to a smaller or equal size never reallocates), or
//   - a view: a non-owning pointer into someone else's storage (used for the
//     parameters and gradients of a network, which live in one flat buffer).
// Copying a tensor makes an owning deep copy; moving transfers the storage.
//
// Every owning (re)allocation increments a process-wide counter,
// TensorAllocationCount(), so tests can assert that a training step
// allocates nothing.
#ifndef POSEREG_NETWORK_TENSOR_H_
#define POSEREG_NETWORK_TENSOR_H_

#include <glog/logging.h>

#include <Eigen/Core>
#include <array>
#include <cstdint>
#include <cstdlib>
#include <cstring>
#include <initializer_list>
#include <memory>
#include <string>
#include <utility>
#include <vector>

namespace posereg::network {

constexpr int kMaxRank = 4;
constexpr std::size_t kTensorAlignment = 64;  // bytes; one AVX-512 register

// A tensor shape of rank 0..4. No heap storage, so copying shapes inside a
// training step never allocates. Rank 0 means "empty" (0 elements).
class Shape {
 public:
  Shape() = default;
  Shape(std::initializer_list<int> dims) {
    CHECK_LE(dims.size(), static_cast<std::size_t>(kMaxRank));
    for (int d : dims) dims_[rank_++] = d;
  }
  static Shape FromVector(const std::vector<int>& dims) {
    Shape s;
    CHECK_LE(dims.size(), static_cast<std::size_t>(kMaxRank));
    for (int d : dims) s.dims_[s.rank_++] = d;
    return s;
  }
  std::vector<int> ToVector() const {
    return std::vector<int>(dims_.begin(), dims_.begin() + rank_);
  }

  int rank() const { return rank_; }
  int operator[](int i) const { return dims_[i]; }
  int& operator[](int i) { return dims_[i]; }

  // Product of all dimensions (0 for rank 0).
  int64_t NumElements() const {
    if (rank_ == 0) return 0;
    int64_t n = 1;
    for (int i = 0; i < rank_; ++i) n *= dims_[i];
    return n;
  }
  // Product of dimensions 1..rank-1: the size of one sample of a batch.
  int64_t SampleSize() const {
    int64_t n = 1;
    for (int i = 1; i < rank_; ++i) n *= dims_[i];
    return n;
  }
  // [batch, dims...]; the per-sample shape must have rank <= 3.
  Shape WithBatch(int batch) const {
    CHECK_LT(rank_, kMaxRank);
    Shape s;
    s.dims_[s.rank_++] = batch;
    for (int i = 0; i < rank_; ++i) s.dims_[s.rank_++] = dims_[i];
    return s;
  }
  // Drops dimension 0.
  Shape WithoutBatch() const {
    Shape s;
    for (int i = 1; i < rank_; ++i) s.dims_[s.rank_++] = dims_[i];
    return s;
  }

  bool operator==(const Shape& o) const {
    if (rank_ != o.rank_) return false;
    for (int i = 0; i < rank_; ++i)
      if (dims_[i] != o.dims_[i]) return false;
    return true;
  }
  bool operator!=(const Shape& o) const { return !(*this == o); }

  std::string ToString() const {
    std::string s = "[";
    for (int i = 0; i < rank_; ++i) {
      if (i) s += ",";
      s += std::to_string(dims_[i]);
    }
    return s + "]";
  }

 private:
  std::array<int, kMaxRank> dims_{};
  int rank_ = 0;
};

namespace internal {
void CountTensorAllocation();
// Asks the kernel for transparent huge pages over the 2 MB-aligned part of
// a large fresh allocation: first touching memory is slow on this class of
// machine (one page fault per 4 KiB; VGG-M's 300 MB of fc6 weights took
// 0.94 s to touch, 0.51 s with huge pages). Small blocks are left alone.
void AdviseHugePages(void* p, std::size_t bytes);
struct AlignedFree {
  void operator()(void* p) const { std::free(p); }
};
}  // namespace internal

// Number of owning tensor (re)allocations since program start (all scalar
// types, all threads).
int64_t TensorAllocationCount();

template <typename T>
class TensorT {
 public:
  using Scalar = T;
  // Row-major matrices: a tensor [N, ...] seen as N rows of SampleSize().
  using Matrix =
      Eigen::Matrix<T, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;
  using Vector = Eigen::Matrix<T, Eigen::Dynamic, 1>;
  using MatrixMap = Eigen::Map<Matrix>;
  using ConstMatrixMap = Eigen::Map<const Matrix>;
  using VectorMap = Eigen::Map<Vector>;
  using ConstVectorMap = Eigen::Map<const Vector>;

  TensorT() = default;
  // Owning, zero-initialised.
  explicit TensorT(const Shape& shape) { Resize(shape); }

  // A non-owning view of `size >= shape.NumElements()` elements at `data`.
  static TensorT View(T* data, const Shape& shape) {
    TensorT t;
    t.data_ = data;
    t.shape_ = shape;
    t.capacity_ = shape.NumElements();
    t.is_view_ = true;
    return t;
  }
  static TensorT View(const T* data, const Shape& shape) {
    return View(const_cast<T*>(data), shape);
  }
  // A view of the same storage with another shape (must fit).
  TensorT ViewAs(const Shape& shape) const {
    CHECK_LE(shape.NumElements(), capacity_);
    return View(data_, shape);
  }

  TensorT(const TensorT& other) { *this = other; }
  TensorT& operator=(const TensorT& other) {
    if (this == &other) return *this;
    if (is_view_) {  // A view keeps pointing at its storage: copy values in.
      CHECK_LE(other.size(), capacity_) << "copy into a too small view";
      shape_ = other.shape_;
    } else {
      Resize(other.shape_);
    }
    if (other.size() > 0)
      std::memcpy(data_, other.data_, sizeof(T) * other.size());
    return *this;
  }
  TensorT(TensorT&& other) noexcept { *this = std::move(other); }
  TensorT& operator=(TensorT&& other) noexcept {
    storage_ = std::move(other.storage_);
    data_ = other.data_;
    shape_ = other.shape_;
    capacity_ = other.capacity_;
    is_view_ = other.is_view_;
    other.data_ = nullptr;
    other.shape_ = Shape();
    other.capacity_ = 0;
    other.is_view_ = false;
    return *this;
  }

  // Sets the shape. Owning tensors reallocate (and zero) only when the new
  // size exceeds the capacity; views must already be large enough. Values
  // are kept when no reallocation happens.
  void Resize(const Shape& shape) {
    const int64_t n = shape.NumElements();
    if (n > capacity_) {
      CHECK(!is_view_) << "view of capacity " << capacity_ << " cannot grow to "
                       << shape.ToString();
      // calloc: zeroed memory whose large (fresh mmap) blocks are zero pages
      // not touched until used; aligned by hand.
      const std::size_t bytes = sizeof(T) * n + kTensorAlignment;
      void* p = std::calloc(bytes, 1);
      CHECK(p != nullptr) << "out of memory allocating " << bytes << " bytes";
      internal::AdviseHugePages(p, bytes);
      storage_.reset(p);
      const std::uintptr_t address = reinterpret_cast<std::uintptr_t>(p);
      data_ = reinterpret_cast<T*>((address + kTensorAlignment - 1) /
                                   kTensorAlignment * kTensorAlignment);
      capacity_ = n;
      internal::CountTensorAllocation();
    }
    shape_ = shape;
  }

  T* data() { return data_; }
  const T* data() const { return data_; }
  const Shape& shape() const { return shape_; }
  int rank() const { return shape_.rank(); }
  int dim(int i) const { return shape_[i]; }
  int64_t size() const { return shape_.NumElements(); }
  int64_t capacity() const { return capacity_; }
  bool is_view() const { return is_view_; }
  bool empty() const { return size() == 0; }

  T& operator[](int64_t i) { return data_[i]; }
  const T& operator[](int64_t i) const { return data_[i]; }
  // Element (n, c, h, w) of a rank-4 tensor.
  T& at(int n, int c, int h, int w) {
    return data_[((static_cast<int64_t>(n) * shape_[1] + c) * shape_[2] + h) *
                     shape_[3] +
                 w];
  }
  // Element (i, j) of a rank-2 tensor.
  T& at(int i, int j) { return data_[static_cast<int64_t>(i) * shape_[1] + j]; }
  const T& at(int i, int j) const {
    return data_[static_cast<int64_t>(i) * shape_[1] + j];
  }
  const T& at(int n, int c, int h, int w) const {
    return const_cast<TensorT*>(this)->at(n, c, h, w);
  }

  void SetZero() {
    if (size() > 0) std::memset(data_, 0, sizeof(T) * size());
  }
  void Fill(T value) { std::fill(data_, data_ + size(), value); }

  // The tensor as a row-major [dim(0), SampleSize()] matrix.
  MatrixMap matrix() {
    return MatrixMap(data_, shape_[0], shape_.SampleSize());
  }
  ConstMatrixMap matrix() const {
    return ConstMatrixMap(data_, shape_[0], shape_.SampleSize());
  }
  // All elements as one column vector.
  VectorMap vector() { return VectorMap(data_, size()); }
  ConstVectorMap vector() const { return ConstVectorMap(data_, size()); }

 private:
  std::unique_ptr<void, internal::AlignedFree> storage_;
  T* data_ = nullptr;
  Shape shape_;
  int64_t capacity_ = 0;
  bool is_view_ = false;
};

using Tensor = TensorT<float>;

// Element-wise conversion (e.g. float parameters to a double network).
template <typename To, typename From>
void ConvertTensor(const TensorT<From>& from, TensorT<To>* to) {
  to->Resize(from.shape());
  for (int64_t i = 0; i < from.size(); ++i) (*to)[i] = static_cast<To>(from[i]);
}

}  // namespace posereg::network

#endif  // POSEREG_NETWORK_TENSOR_H_
