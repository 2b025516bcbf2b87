#include "network/kernels.h"

#include <glog/logging.h>
#include <omp.h>

#include <Eigen/Core>
#include <algorithm>
#include <atomic>
#include <cmath>
#include <cstdlib>
#include <cstring>
#include <limits>
#include <utility>

#include "network/gemm_parts.h"

namespace posereg::network {
namespace {

template <typename T>
using RowMatrix =
    Eigen::Matrix<T, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;
template <typename T>
using ArrayMap = Eigen::Map<Eigen::Array<T, Eigen::Dynamic, 1>>;
template <typename T>
using ConstArrayMap = Eigen::Map<const Eigen::Array<T, Eigen::Dynamic, 1>>;
template <typename T>
using RowVec = Eigen::Matrix<T, 1, Eigen::Dynamic>;

using gemm::ColumnBiasBlock;
using gemm::GemmPart;
using gemm::KeepBlock;
using gemm::Parallel;
using gemm::ReluBlock;
using gemm::RowBiasBlock;
using gemm::RunParts;
using gemm::SplitRange;
using gemm::ThreadsFor;
using gemm::ZeroBlock;

}  // namespace

// ---------------------------------------------------------------------------
// Convolution

bool ComputeConvOutput(ConvGeometry* g) {
  const int eh = g->height + 2 * g->pad_h - g->kernel_h;
  const int ew = g->width + 2 * g->pad_w - g->kernel_w;
  if (eh < 0 || ew < 0 || g->stride_h <= 0 || g->stride_w <= 0) return false;
  g->out_height = eh / g->stride_h + 1;
  g->out_width = ew / g->stride_w + 1;
  return true;
}

int64_t ConvColWorkspaceSize(const ConvGeometry& g, int threads) {
  if (g.IsPointwise()) return 0;
  return static_cast<int64_t>(threads) * g.ColRows() * g.groups * g.ColCols();
}

int64_t ConvGradWorkspaceSize(const ConvGeometry& g, int threads) {
  return static_cast<int64_t>(threads) * (g.WeightSize() + g.num_output);
}

namespace {

// Output columns [begin, end) whose input column ow*stride - pad + j lies
// inside [0, width).
inline std::pair<int, int> InsideColumns(int out_width, int width, int stride,
                                         int pad, int j) {
  // ow*stride >= pad - j  and  ow*stride < width + pad - j.
  const int lo = pad - j, hi = width + pad - j;
  const int begin = lo <= 0 ? 0 : (lo + stride - 1) / stride;
  const int end = hi <= 0 ? 0 : (hi + stride - 1) / stride;
  return {std::min(begin, out_width),
          std::min(std::max(end, begin), out_width)};
}

// Rows [r_begin, r_end) of col (row (c*kh + i)*kw + j, see Im2Col): rows are
// independent, so threads can split them.
template <typename T>
void Im2ColRows(const T* image, const ConvGeometry& g, int64_t r_begin,
                int64_t r_end, T* col) {
  const int H = g.height, W = g.width, Ho = g.out_height, Wo = g.out_width;
  for (int64_t r = r_begin; r < r_end; ++r) {
    const int c = static_cast<int>(r / (g.kernel_h * g.kernel_w));
    const int i = static_cast<int>(r / g.kernel_w % g.kernel_h);
    const int j = static_cast<int>(r % g.kernel_w);
    const T* plane = image + static_cast<int64_t>(c) * H * W;
    T* row = col + r * Ho * Wo;
    const auto [ow_begin, ow_end] =
        InsideColumns(Wo, W, g.stride_w, g.pad_w, j);
    const int shift = j - g.pad_w;  // iw = ow * stride_w + shift
    const int sw = g.stride_w;
    for (int oh = 0; oh < Ho; ++oh) {
      const int ih = oh * g.stride_h - g.pad_h + i;
      T* out = row + static_cast<int64_t>(oh) * Wo;
      if (ih < 0 || ih >= H) {
        std::fill(out, out + Wo, T(0));
        continue;
      }
      const T* in = plane + static_cast<int64_t>(ih) * W;
      std::fill(out, out + ow_begin, T(0));
      if (sw == 1) {
        std::memcpy(out + ow_begin, in + ow_begin + shift,
                    sizeof(T) * (ow_end - ow_begin));
      } else {
#pragma omp simd
        for (int ow = ow_begin; ow < ow_end; ++ow)
          out[ow] = in[ow * sw + shift];
      }
      std::fill(out + ow_end, out + Wo, T(0));
    }
  }
}

// Image planes [c_begin, c_end) from their rows of col (see Col2Im); a
// channel's plane depends only on its own rows, so channel ranges can run in
// parallel.
template <typename T>
void Col2ImChannels(const T* col, const ConvGeometry& g, int c_begin, int c_end,
                    T* image) {
  const int H = g.height, W = g.width, Ho = g.out_height, Wo = g.out_width;
  std::fill(image + static_cast<int64_t>(c_begin) * H * W,
            image + static_cast<int64_t>(c_end) * H * W, T(0));
  for (int c = c_begin; c < c_end; ++c) {
    T* plane = image + static_cast<int64_t>(c) * H * W;
    for (int i = 0; i < g.kernel_h; ++i) {
      for (int j = 0; j < g.kernel_w; ++j) {
        const T* row =
            col +
            ((static_cast<int64_t>(c) * g.kernel_h + i) * g.kernel_w + j) * Ho *
                Wo;
        for (int oh = 0; oh < Ho; ++oh) {
          const int ih = oh * g.stride_h - g.pad_h + i;
          if (ih < 0 || ih >= H) continue;
          const T* in = row + static_cast<int64_t>(oh) * Wo;
          T* out = plane + static_cast<int64_t>(ih) * W;
          if (g.stride_w == 1) {
            const int shift = j - g.pad_w;
            const int ow_begin = std::min(Wo, std::max(0, -shift));
            const int ow_end = std::max(ow_begin, std::min(Wo, W - shift));
            for (int ow = ow_begin; ow < ow_end; ++ow)
              out[ow + shift] += in[ow];
          } else {
            for (int ow = 0; ow < Wo; ++ow) {
              const int iw = ow * g.stride_w - g.pad_w + j;
              if (iw >= 0 && iw < W) out[iw] += in[ow];
            }
          }
        }
      }
    }
  }
}

}  // namespace

template <typename T>
void Im2Col(const T* image, const ConvGeometry& g, T* col) {
  Im2ColRows(image, g, 0,
             static_cast<int64_t>(g.channels) * g.kernel_h * g.kernel_w, col);
}

template <typename T>
void Col2Im(const T* col, const ConvGeometry& g, T* image) {
  Col2ImChannels(col, g, 0, g.channels, image);
}

namespace {

// One sample of the convolution forward, output [M, Ho*Wo], as part `part` of
// `parts` threads working on the same sample (parts == 1: the whole sample
// on this thread). Every part must call it (it contains a barrier when
// parts > 1).
template <typename T>
void ConvForwardSamplePart(const T* image, const T* weight, const T* bias,
                           const ConvGeometry& g, T* col, T* output, int part,
                           int parts, bool relu) {
  const int64_t K = g.ColRows(), P = g.ColCols();
  const int Mg = g.num_output / g.groups;
  const T* cols = image;
  if (!g.IsPointwise()) {
    const auto [r0, r1] = SplitRange(
        int64_t{g.channels} * g.kernel_h * g.kernel_w, part, parts, 1);
    Im2ColRows(image, g, r0, r1, col);
    if (parts > 1) {
#pragma omp barrier
    }
    cols = col;
  }
  for (int gi = 0; gi < g.groups; ++gi) {
    T* out = output + gi * Mg * P;
    GemmPart(part, parts, false, false, Mg, P, K, weight + gi * Mg * K, K,
             cols + gi * K * P, P, out, P,
             RowBiasBlock<T>{out, P, bias ? bias + gi * Mg : nullptr},
             ReluBlock<T>{out, P, relu});
  }
}

// One sample of the convolution backward as part `part` of `parts` threads
// (every part must call it). Accumulates into grad_weight and grad_bias
// (when non-null) and writes grad_image (when non-null).
template <typename T>
void ConvBackwardSamplePart(const T* image, const T* weight, const T* grad_out,
                            const ConvGeometry& g, T* col, T* grad_image,
                            T* grad_weight, T* grad_bias, int part, int parts) {
  const int64_t K = g.ColRows(), P = g.ColCols();
  const int Mg = g.num_output / g.groups;
  auto barrier = [parts] {
    if (parts > 1) {
#pragma omp barrier
    }
  };
  if (grad_bias != nullptr) {
    const auto [m0, m1] = SplitRange(g.num_output, part, parts, 1);
    for (int64_t m = m0; m < m1; ++m) {
      grad_bias[m] += ConstArrayMap<T>(grad_out + m * P, P).sum();
    }
  }
  if (grad_weight != nullptr) {
    const T* cols = image;
    if (!g.IsPointwise()) {
      const auto [r0, r1] = SplitRange(
          int64_t{g.channels} * g.kernel_h * g.kernel_w, part, parts, 1);
      Im2ColRows(image, g, r0, r1, col);
      barrier();
      cols = col;
    }
    // dW_g [Mg, K] += dOut_g [Mg, P] col_g^T.
    for (int gi = 0; gi < g.groups; ++gi) {
      GemmPart(part, parts, false, true, Mg, K, P, grad_out + gi * Mg * P, P,
               cols + gi * K * P, P, grad_weight + gi * Mg * K, K, KeepBlock());
    }
    barrier();  // col is overwritten below
  }
  if (grad_image != nullptr) {
    // dcol_g = W_g^T dOut_g [K, P]; written straight into grad_image for 1x1.
    T* dcol = g.IsPointwise() ? grad_image : col;
    for (int gi = 0; gi < g.groups; ++gi) {
      T* dc = dcol + gi * K * P;
      GemmPart(part, parts, true, false, K, P, Mg, weight + gi * Mg * K, K,
               grad_out + gi * Mg * P, P, dc, P, ZeroBlock<T>{dc, P});
    }
    if (!g.IsPointwise()) {
      barrier();
      const auto [c0, c1] = SplitRange(g.channels, part, parts, 1);
      Col2ImChannels(col, g, static_cast<int>(c0), static_cast<int>(c1),
                     grad_image);
    }
  }
}

}  // namespace

template <typename T>
void ConvolutionForward(const T* input, const T* weight, const T* bias,
                        int batch, const ConvGeometry& g, T* col_workspace,
                        T* output, bool relu) {
  const int64_t in_size = static_cast<int64_t>(g.channels) * g.height * g.width;
  const int64_t out_size = static_cast<int64_t>(g.num_output) * g.ColCols();
  const int64_t col_size =
      g.IsPointwise() ? 0 : g.ColRows() * g.groups * g.ColCols();
  const int threads = ThreadsFor(batch * g.WeightSize() * g.ColCols());
  // Samples [0, split) one per thread; the rest with all threads each.
  const int split = threads > 1 ? batch - batch % threads : 0;
  RunParts(threads, [&](int part, int parts) {
    if (parts > 1) {
      T* col = col_workspace + part * col_size;
#pragma omp for schedule(static) nowait
      for (int n = 0; n < split; ++n)
        ConvForwardSamplePart(input + n * in_size, weight, bias, g, col,
                              output + n * out_size, 0, 1, relu);
    }
    // The shared samples use thread 0's col buffer: the barrier waits for
    // the per-thread samples above and for the previous shared sample.
    for (int n = parts > 1 ? split : 0; n < batch; ++n) {
      if (parts > 1) {
#pragma omp barrier
      }
      ConvForwardSamplePart(input + n * in_size, weight, bias, g, col_workspace,
                            output + n * out_size, part, parts, relu);
    }
  });
}

template <typename T>
void ConvolutionBackward(const T* input, const T* weight, const T* grad_output,
                         int batch, const ConvGeometry& g, T* col_workspace,
                         T* grad_workspace, T* grad_input, T* grad_weight,
                         T* grad_bias) {
  const int64_t in_size = static_cast<int64_t>(g.channels) * g.height * g.width;
  const int64_t out_size = static_cast<int64_t>(g.num_output) * g.ColCols();
  const int64_t col_size =
      g.IsPointwise() ? 0 : g.ColRows() * g.groups * g.ColCols();
  const int64_t wsize = g.WeightSize();
  const int M = g.num_output;
  const int threads = ThreadsFor(batch * g.WeightSize() * g.ColCols());
  const int split = threads > 1 ? batch - batch % threads : 0;
  if (grad_weight) std::fill(grad_weight, grad_weight + wsize, T(0));
  if (grad_bias) std::fill(grad_bias, grad_bias + M, T(0));
  // Per-thread accumulators [wsize + M] for the samples [0, split).
  const int64_t acc_size = wsize + M;
  RunParts(threads, [&](int part, int parts) {
    if (parts > 1 && split > 0) {
      T* acc = grad_workspace + part * acc_size;
      std::fill(acc, acc + acc_size, T(0));
      T* col = col_workspace + part * col_size;
#pragma omp for schedule(static)
      for (int n = 0; n < split; ++n) {
        ConvBackwardSamplePart(input + n * in_size, weight,
                               grad_output + n * out_size, g, col,
                               grad_input ? grad_input + n * in_size : nullptr,
                               grad_weight ? acc : nullptr,
                               grad_bias ? acc + wsize : nullptr, 0, 1);
      }
      // Reduce the accumulators (split over elements; implicit barrier above).
      if (grad_weight != nullptr || grad_bias != nullptr) {
#pragma omp for schedule(static)
        for (int64_t i = 0; i < acc_size; ++i) {
          T s = 0;
          for (int t = 0; t < parts; ++t) s += grad_workspace[t * acc_size + i];
          if (i < wsize) {
            if (grad_weight) grad_weight[i] = s;
          } else if (grad_bias) {
            grad_bias[i - wsize] = s;
          }
        }
      }
    }
    for (int n = parts > 1 ? split : 0; n < batch; ++n) {
      if (parts > 1) {
#pragma omp barrier
      }
      ConvBackwardSamplePart(input + n * in_size, weight,
                             grad_output + n * out_size, g, col_workspace,
                             grad_input ? grad_input + n * in_size : nullptr,
                             grad_weight, grad_bias, part, parts);
    }
  });
}

// ---------------------------------------------------------------------------
// LRN

int64_t LrnWorkspaceSize(int channels, int spatial, int threads) {
  return static_cast<int64_t>(threads) * (channels + 1) * spatial;
}

namespace {

// x^-beta element-wise on arrays, vectorised, with a fast path for Caffe's
// usual beta = 0.75: x^-0.75 = 1 / sqrt(x * sqrt(x)) (IEEE sqrt and
// division).
template <typename T, typename In, typename Out>
void ArrayPowMinusBeta(const In& x, T beta, Out&& out) {
  if (beta == T(0.75)) {
    out = (x * x.sqrt()).sqrt().inverse();
  } else {
    for (Eigen::Index i = 0; i < x.size(); ++i) out[i] = std::pow(x[i], -beta);
  }
}

// LRN work is split into (sample, spatial segment) items: one segment per
// sample when there are at least as many samples as threads, otherwise each
// sample's H*W positions are cut so that every thread gets work (the
// channel window is independent per position).
struct LrnSplit {
  int segments = 1;
  int64_t segment = 0;  // positions per segment (multiple of 16)
};
inline LrnSplit SplitLrn(int batch, int64_t spatial, bool parallel) {
  LrnSplit split;
  const int threads = KernelThreads();
  if (parallel && batch < threads)
    split.segments = (threads + batch - 1) / batch;
  split.segment =
      ((spatial + split.segments - 1) / split.segments + 15) / 16 * 16;
  split.segments =
      static_cast<int>((spatial + split.segment - 1) / split.segment);
  return split;
}

// Item `item` of the (sample, segment) work list: positions
// [s0, s0 + len) of sample n's planes, whose first run starts at `offset`.
struct LrnItem {
  int64_t len;
  int64_t offset;
};
inline LrnItem LrnItemAt(const LrnSplit& split, int item, int channels,
                         int64_t spatial) {
  const int n = item / split.segments;
  const int64_t s0 = (item % split.segments) * split.segment;
  return {std::min(spatial, s0 + split.segment) - s0,
          static_cast<int64_t>(n) * channels * spatial + s0};
}

}  // namespace

template <typename T>
void LrnForward(const T* input, int batch, int channels, int spatial,
                const LrnParams& p, T* scale, T* output) {
  const int pre = (p.local_size - 1) / 2;
  const int post = p.local_size - pre - 1;
  const T alpha_over_n = static_cast<T>(p.alpha / p.local_size);
  const T k = static_cast<T>(p.k), beta = static_cast<T>(p.beta);
  const int64_t S = spatial;
  const int64_t work = static_cast<int64_t>(batch) * channels * S * 8;
  const bool parallel = Parallel(work);
  const LrnSplit split = SplitLrn(batch, S, parallel);
  const int items = batch * split.segments;
#pragma omp parallel for schedule(static) if (parallel)
  for (int item = 0; item < items; ++item) {
    const auto [len, base] = LrnItemAt(split, item, channels, S);
    const T* a = input + base;
    T* sc = scale + base;
    T* b = output + base;
    // Sliding window sum of squares over channels, kept in plane c of scale:
    // sum_c = sum_{c-1} + a_{c+post}^2 - a_{c-pre-1}^2.
    ArrayMap<T> sum0(sc, len);
    sum0.setZero();
    for (int j = 0; j <= std::min(post, channels - 1); ++j)
      sum0 += ConstArrayMap<T>(a + j * S, len).square();
    for (int c = 1; c < channels; ++c) {
      ArrayMap<T> sum(sc + c * S, len);
      sum = ArrayMap<T>(sc + (c - 1) * S, len);
      const int add = c + post, sub = c - pre - 1;
      if (add < channels) sum += ConstArrayMap<T>(a + add * S, len).square();
      if (sub >= 0) sum -= ConstArrayMap<T>(a + sub * S, len).square();
    }
    for (int c = 0; c < channels; ++c) {
      ArrayMap<T> scale_c(sc + c * S, len);
      scale_c = k + alpha_over_n * scale_c;
      ArrayMap<T> b_c(b + c * S, len);
      ArrayPowMinusBeta(scale_c, beta, b_c);
      b_c *= ConstArrayMap<T>(a + c * S, len);
    }
  }
}

template <typename T>
void LrnBackward(const T* input, const T* output, const T* scale,
                 const T* grad_output, int batch, int channels, int spatial,
                 const LrnParams& p, T* workspace, T* grad_input) {
  const int pre = (p.local_size - 1) / 2;
  const int post = p.local_size - pre - 1;
  const T beta = static_cast<T>(p.beta);
  const T coeff = static_cast<T>(2.0 * p.alpha * p.beta / p.local_size);
  const int64_t S = spatial;
  const int threads = KernelThreads();
  const int64_t work = static_cast<int64_t>(batch) * channels * S * 8;
  const bool parallel = Parallel(work);
  const LrnSplit split = SplitLrn(batch, S, parallel);
  const int items = batch * split.segments;
#pragma omp parallel for schedule(static) num_threads(threads) if (parallel)
  for (int item = 0; item < items; ++item) {
    const auto [len, off] = LrnItemAt(split, item, channels, S);
    const T* a = input + off;
    const T* b = output + off;
    const T* sc = scale + off;
    const T* db = grad_output + off;
    T* da = grad_input + off;
    // ratio [channels, len] and acc [len] in this thread's workspace.
    T* ratio = workspace + omp_get_thread_num() * (channels + 1) * S;
    T* acc = ratio + channels * len;
    // ratio_j = db_j b_j / scale_j
    for (int c = 0; c < channels; ++c) {
      ArrayMap<T>(ratio + c * len, len) = ConstArrayMap<T>(db + c * S, len) *
                                          ConstArrayMap<T>(b + c * S, len) /
                                          ConstArrayMap<T>(sc + c * S, len);
    }
    // acc_i = sum_{j in [i - post, i + pre]} ratio_j (the channels whose
    // window contains i), slid over i.
    ArrayMap<T> accum(acc, len);
    accum.setZero();
    for (int j = 0; j <= std::min(pre, channels - 1); ++j)
      accum += ConstArrayMap<T>(ratio + j * len, len);
    for (int c = 0; c < channels; ++c) {
      if (c > 0) {
        const int add = c + pre, sub = c - post - 1;
        if (add < channels) accum += ConstArrayMap<T>(ratio + add * len, len);
        if (sub >= 0) accum -= ConstArrayMap<T>(ratio + sub * len, len);
      }
      ArrayMap<T> da_c(da + c * S, len);
      ArrayPowMinusBeta(ConstArrayMap<T>(sc + c * S, len), beta, da_c);
      da_c = da_c * ConstArrayMap<T>(db + c * S, len) -
             coeff * ConstArrayMap<T>(a + c * S, len) * accum;
    }
  }
}

// ---------------------------------------------------------------------------
// Max pooling

bool ComputePoolOutput(PoolGeometry* g) {
  if (g->kernel_h <= 0 || g->kernel_w <= 0 || g->stride_h <= 0 ||
      g->stride_w <= 0 || g->pad_h < 0 || g->pad_w < 0)
    return false;
  if (g->pad_h >= g->kernel_h || g->pad_w >= g->kernel_w) return false;
  auto size = [&](int in, int k, int s, int p) {
    const int extent = in + 2 * p - k;
    if (extent < 0) return 0;
    if (!g->ceil_mode) return extent / s + 1;
    int out = (extent + s - 1) / s + 1;  // ceil(extent / s) + 1
    if ((out - 1) * s >= in + p) --out;  // last window must start inside
    return out;
  };
  g->out_height = size(g->height, g->kernel_h, g->stride_h, g->pad_h);
  g->out_width = size(g->width, g->kernel_w, g->stride_w, g->pad_w);
  return g->out_height > 0 && g->out_width > 0;
}

template <typename T>
void MaxPoolForward(const T* input, int batch, const PoolGeometry& g, T* output,
                    int32_t* argmax) {
  const int H = g.height, W = g.width, Ho = g.out_height, Wo = g.out_width;
  const int64_t planes = static_cast<int64_t>(batch) * g.channels;
  const int64_t work = planes * Ho * Wo * g.kernel_h * g.kernel_w;
  const int sw = g.stride_w, pw = g.pad_w, kw = g.kernel_w;
  // Output columns whose whole window lies inside the row: from the first
  // window starting at >= 0 to the last one ending at <= W.
  const int inner_begin = std::min(Wo, (pw + sw - 1) / sw);
  const int inner_end = std::max(
      inner_begin, std::min(Wo, W + pw - kw < 0 ? 0 : (W + pw - kw) / sw + 1));
#pragma omp parallel for schedule(static) if (Parallel(work))
  for (int64_t pl = 0; pl < planes; ++pl) {
    const T* in = input + pl * H * W;
    T* out = output + pl * Ho * Wo;
    int32_t* idx = argmax + pl * Ho * Wo;
    for (int oh = 0; oh < Ho; ++oh) {
      const int h0 = std::max(oh * g.stride_h - g.pad_h, 0);
      const int h1 = std::min(oh * g.stride_h - g.pad_h + g.kernel_h, H);
      T* best = out + oh * Wo;
      int32_t* best_index = idx + oh * Wo;
      // Clipped windows at the row ends, one by one.
      auto clipped = [&](int ow) {
        const int w0 = std::max(ow * sw - pw, 0);
        const int w1 = std::min(ow * sw - pw + kw, W);
        T b = -std::numeric_limits<T>::infinity();
        int32_t bi = h0 * W + w0;
        for (int h = h0; h < h1; ++h)
          for (int w = w0; w < w1; ++w)
            if (in[h * W + w] > b) {
              b = in[h * W + w];
              bi = h * W + w;
            }
        best[ow] = b;
        best_index[ow] = bi;
      };
      for (int ow = 0; ow < inner_begin; ++ow) clipped(ow);
      for (int ow = inner_end; ow < Wo; ++ow) clipped(ow);
      // Inner windows, vectorised across output columns; each window is
      // scanned in the same row-major order with the same strict '>' (ties:
      // the first maximum).
      for (int ow = inner_begin; ow < inner_end; ++ow) {
        best[ow] = -std::numeric_limits<T>::infinity();
        best_index[ow] = h0 * W + ow * sw - pw;
      }
      for (int h = h0; h < h1; ++h) {
        const T* row = in + h * W;
        for (int j = 0; j < kw; ++j) {
          const int shift = j - pw;
#pragma omp simd
          for (int ow = inner_begin; ow < inner_end; ++ow) {
            const T v = row[ow * sw + shift];
            const bool better = v > best[ow];
            best[ow] = better ? v : best[ow];
            best_index[ow] = better ? h * W + ow * sw + shift : best_index[ow];
          }
        }
      }
    }
  }
}

template <typename T>
void MaxPoolBackward(const T* grad_output, const int32_t* argmax, int batch,
                     const PoolGeometry& g, T* grad_input) {
  const int64_t in_plane = static_cast<int64_t>(g.height) * g.width;
  const int64_t out_plane = static_cast<int64_t>(g.out_height) * g.out_width;
  const int64_t planes = static_cast<int64_t>(batch) * g.channels;
#pragma omp parallel for schedule(static) if (Parallel(planes * in_plane))
  for (int64_t pl = 0; pl < planes; ++pl) {
    T* din = grad_input + pl * in_plane;
    std::fill(din, din + in_plane, T(0));
    const T* dout = grad_output + pl * out_plane;
    const int32_t* idx = argmax + pl * out_plane;
    for (int64_t i = 0; i < out_plane; ++i) din[idx[i]] += dout[i];
  }
}

// ---------------------------------------------------------------------------
// Inner product

template <typename T>
void InnerProductForward(const T* x, const T* weight, const T* bias, int batch,
                         int in_features, int out_features, T* y, bool relu) {
  const int64_t N = batch, K = in_features, M = out_features;
  // y [N, M] = bias + x [N, K] W^T, W [M, K].
  RunParts(ThreadsFor(N * M * K), [&](int part, int parts) {
    GemmPart(part, parts, false, true, N, M, K, x, K, weight, K, y, M,
             ColumnBiasBlock<T>{y, M, bias}, ReluBlock<T>{y, M, relu});
  });
}

template <typename T>
void InnerProductBackward(const T* x, const T* weight, const T* grad_y,
                          int batch, int in_features, int out_features,
                          T* grad_x, T* grad_weight, T* grad_bias) {
  const int64_t N = batch, K = in_features, M = out_features;
  const int64_t work =
      (grad_x ? N * M * K : 0) + (grad_weight ? N * M * K : 0) + N * M;
  RunParts(ThreadsFor(work), [&](int part, int parts) {
    // Each part: its rows of dW = dY^T X [M, K] and of db, its columns of
    // dX = dY W [N, K]; no part waits for another.
    if (grad_weight != nullptr) {
      GemmPart(part, parts, true, false, M, K, N, grad_y, M, x, K, grad_weight,
               K, ZeroBlock<T>{grad_weight, K});
    }
    if (grad_bias != nullptr) {
      const auto [m0, m1] = SplitRange(M, part, parts, 16);
      if (m1 > m0) {
        Eigen::Map<RowVec<T>> db(grad_bias + m0, m1 - m0);
        db.setZero();
        for (int64_t n = 0; n < N; ++n)
          db += Eigen::Map<const RowVec<T>>(grad_y + n * M + m0, m1 - m0);
      }
    }
    if (grad_x != nullptr) {
      GemmPart(part, parts, false, false, N, K, M, grad_y, M, weight, K, grad_x,
               K, ZeroBlock<T>{grad_x, K});
    }
  });
}

// ---------------------------------------------------------------------------
// Element-wise layers

template <typename T>
void ReluForward(const T* x, int64_t size, T* y) {
#pragma omp parallel for simd schedule(static) if (Parallel(size))
  for (int64_t i = 0; i < size; ++i) y[i] = x[i] > T(0) ? x[i] : T(0);
}

template <typename T>
void ReluBackward(const T* y, const T* grad_y, int64_t size, T* grad_x) {
#pragma omp parallel for simd schedule(static) if (Parallel(size))
  for (int64_t i = 0; i < size; ++i) grad_x[i] = y[i] > T(0) ? grad_y[i] : T(0);
}

template <typename T>
void DropoutForwardTrain(const T* x, int64_t size, double ratio,
                         std::mt19937_64* rng, T* mask, T* y) {
  // keep with probability 1 - ratio: a uniform 53-bit draw u < 1 - ratio.
  const T keep_scale = ratio < 1.0 ? static_cast<T>(1.0 / (1.0 - ratio)) : T(0);
  const uint64_t threshold = static_cast<uint64_t>(
      (1.0 - ratio) * static_cast<double>(uint64_t{1} << 53));
  for (int64_t i = 0; i < size; ++i) {
    const uint64_t u = (*rng)() >> 11;  // 53 uniform bits
    mask[i] = u < threshold ? keep_scale : T(0);
  }
#pragma omp parallel for simd schedule(static) if (Parallel(size))
  for (int64_t i = 0; i < size; ++i) y[i] = x[i] * mask[i];
}

template <typename T>
void DropoutBackwardTrain(const T* mask, const T* grad_y, int64_t size,
                          T* grad_x) {
#pragma omp parallel for simd schedule(static) if (Parallel(size))
  for (int64_t i = 0; i < size; ++i) grad_x[i] = grad_y[i] * mask[i];
}

// ---------------------------------------------------------------------------
// Batch normalisation

namespace {

// Columns [c0, c0 + len) of a row-major [N, C] matrix.
template <typename T>
using ColumnBlock = Eigen::Map<RowMatrix<T>, 0, Eigen::OuterStride<>>;
template <typename T>
using ConstColumnBlock =
    Eigen::Map<const RowMatrix<T>, 0, Eigen::OuterStride<>>;

// fn(c0, len) on blocks of the `channels` columns of [N, C] matrices, one
// block per thread (in multiples of 16, one AVX-512 register of floats).
template <typename Fn>
void ForChannelBlocks(int64_t work, int channels, Fn&& fn) {
  RunParts(ThreadsFor(work), [&](int part, int parts) {
    const auto [c0, c1] = SplitRange(channels, part, parts, 16);
    if (c1 > c0) fn(c0, c1 - c0);
  });
}

// One plane of `spatial` values of a channel:
//   xhat = (x - mu) * inv_std,  y = gamma xhat + beta  (then max(y, 0)).
template <typename T>
inline void NormalizePlane(const T* x, int spatial, T mu, T inv_std, T gamma,
                           T beta, bool relu, T* xhat, T* y) {
  for (int s = 0; s < spatial; ++s) {
    const T xh = (x[s] - mu) * inv_std;
    xhat[s] = xh;
    const T v = gamma * xh + beta;
    y[s] = relu && !(v > T(0)) ? T(0) : v;
  }
}

}  // namespace

template <typename T>
void BatchNormForwardTrain(const T* x, int batch, int channels, int spatial,
                           const T* gamma, const T* beta, double epsilon,
                           double momentum, T* running_mean, T* running_var,
                           T* mean, T* inv_std, T* xhat, T* y, bool relu) {
  const int64_t m = static_cast<int64_t>(batch) * spatial;
  const T unbias = m > 1 ? static_cast<T>(double(m) / double(m - 1)) : T(1);
  const T mom = static_cast<T>(momentum);
  const T eps = static_cast<T>(epsilon);
  if (spatial == 1) {
    // [N, C]: column statistics of a row-major matrix, vectorised over C;
    // threads take blocks of channels (columns).
    ForChannelBlocks(m * channels * 4, channels, [&](int64_t c0, int64_t len) {
      const Eigen::OuterStride<> stride(channels);
      ConstColumnBlock<T> X(x + c0, batch, len, stride);
      ColumnBlock<T> Xh(xhat + c0, batch, len, stride);
      ColumnBlock<T> Y(y + c0, batch, len, stride);
      Eigen::Map<RowVec<T>> mu(mean + c0, len), is(inv_std + c0, len);
      mu = X.colwise().sum() / T(batch);
      Xh = X.rowwise() - mu;
      // inv_std first holds the biased variance, then 1/sqrt(var + eps).
      is = Xh.array().square().colwise().sum().matrix() / T(batch);
      for (int64_t j = 0; j < len; ++j) {
        const int64_t c = c0 + j;
        const T var = is[j];
        running_mean[c] = (T(1) - mom) * running_mean[c] + mom * mu[j];
        running_var[c] = (T(1) - mom) * running_var[c] + mom * unbias * var;
        is[j] = T(1) / std::sqrt(var + eps);
      }
      Xh.array().rowwise() *= is.array();
      if (gamma != nullptr) {
        const auto affine =
            (Xh.array().rowwise() *
             Eigen::Map<const Eigen::Array<T, 1, Eigen::Dynamic>>(gamma + c0,
                                                                  len))
                .rowwise() +
            Eigen::Map<const Eigen::Array<T, 1, Eigen::Dynamic>>(beta + c0,
                                                                 len);
        if (relu) {
          Y.array() = affine.max(T(0));
        } else {
          Y.array() = affine;
        }
      } else if (relu) {
        Y.array() = Xh.array().max(T(0));
      } else {
        Y = Xh;
      }
    });
    return;
  }
#pragma omp parallel for schedule(static) if (Parallel(m * channels * 4))
  for (int c = 0; c < channels; ++c) {
    double sum = 0;
    for (int n = 0; n < batch; ++n) {
      const T* xp = x + (static_cast<int64_t>(n) * channels + c) * spatial;
      for (int s = 0; s < spatial; ++s) sum += xp[s];
    }
    const T mu = static_cast<T>(sum / m);
    double sq = 0;
    for (int n = 0; n < batch; ++n) {
      const T* xp = x + (static_cast<int64_t>(n) * channels + c) * spatial;
      for (int s = 0; s < spatial; ++s) sq += double(xp[s] - mu) * (xp[s] - mu);
    }
    const T var = static_cast<T>(sq / m);
    const T is = T(1) / std::sqrt(var + eps);
    mean[c] = mu;
    inv_std[c] = is;
    running_mean[c] = (T(1) - mom) * running_mean[c] + mom * mu;
    running_var[c] = (T(1) - mom) * running_var[c] + mom * unbias * var;
    const T gm = gamma ? gamma[c] : T(1), bt = gamma ? beta[c] : T(0);
    for (int n = 0; n < batch; ++n) {
      const int64_t off = (static_cast<int64_t>(n) * channels + c) * spatial;
      NormalizePlane(x + off, spatial, mu, is, gm, bt, relu, xhat + off,
                     y + off);
    }
  }
}

template <typename T>
void BatchNormForwardInference(const T* x, int batch, int channels, int spatial,
                               const T* gamma, const T* beta, double epsilon,
                               const T* running_mean, const T* running_var,
                               T* inv_std, T* xhat, T* y, bool relu) {
  const T eps = static_cast<T>(epsilon);
  for (int c = 0; c < channels; ++c)
    inv_std[c] = T(1) / std::sqrt(running_var[c] + eps);
  const int64_t total = static_cast<int64_t>(batch) * channels * spatial;
#pragma omp parallel for schedule(static) if (Parallel(total))
  for (int64_t row = 0; row < static_cast<int64_t>(batch) * channels; ++row) {
    const int c = static_cast<int>(row % channels);
    const T mu = running_mean[c], is = inv_std[c];
    const T gm = gamma ? gamma[c] : T(1), bt = gamma ? beta[c] : T(0);
    const int64_t off = row * spatial;
    NormalizePlane(x + off, spatial, mu, is, gm, bt, relu, xhat + off, y + off);
  }
}

template <typename T>
void BatchNormBackward(const T* grad_y, const T* xhat, const T* inv_std,
                       const T* gamma, int batch, int channels, int spatial,
                       bool training, T* grad_x, T* grad_gamma, T* grad_beta) {
  const int64_t m = static_cast<int64_t>(batch) * spatial;
  if (spatial == 1) {
    // Threads take blocks of channels (columns of the [N, C] matrices).
    ForChannelBlocks(m * channels * 4, channels, [&](int64_t c0, int64_t len) {
      const Eigen::OuterStride<> stride(channels);
      ConstColumnBlock<T> dY(grad_y + c0, batch, len, stride);
      ConstColumnBlock<T> Xh(xhat + c0, batch, len, stride);
      const RowVec<T> sum_dy = dY.colwise().sum();
      const RowVec<T> sum_dy_xhat =
          (dY.array() * Xh.array()).colwise().sum().matrix();
      if (grad_gamma) Eigen::Map<RowVec<T>>(grad_gamma + c0, len) = sum_dy_xhat;
      if (grad_beta) Eigen::Map<RowVec<T>>(grad_beta + c0, len) = sum_dy;
      if (grad_x == nullptr) return;
      RowVec<T> scale = Eigen::Map<const RowVec<T>>(inv_std + c0, len);
      if (gamma)
        scale.array() *= Eigen::Map<const RowVec<T>>(gamma + c0, len).array();
      ColumnBlock<T> dX(grad_x + c0, batch, len, stride);
      if (training) {
        // dx = scale / m (m dy - sum dy - xhat sum(dy xhat))
        const RowVec<T> mean_dy = sum_dy / T(m);
        const RowVec<T> mean_dy_xhat = sum_dy_xhat / T(m);
        dX.array() = ((dY.rowwise() - mean_dy).array() -
                      Xh.array().rowwise() * mean_dy_xhat.array())
                         .rowwise() *
                     scale.array();
      } else {
        dX.array() = dY.array().rowwise() * scale.array();
      }
    });
    return;
  }
#pragma omp parallel for schedule(static) if (Parallel(m * channels * 4))
  for (int c = 0; c < channels; ++c) {
    double sdy = 0, sdyx = 0;
    for (int n = 0; n < batch; ++n) {
      const int64_t off = (static_cast<int64_t>(n) * channels + c) * spatial;
      for (int s = 0; s < spatial; ++s) {
        sdy += grad_y[off + s];
        sdyx += double(grad_y[off + s]) * xhat[off + s];
      }
    }
    if (grad_gamma) grad_gamma[c] = static_cast<T>(sdyx);
    if (grad_beta) grad_beta[c] = static_cast<T>(sdy);
    if (grad_x == nullptr) continue;
    const T scale = inv_std[c] * (gamma ? gamma[c] : T(1));
    const T mdy = static_cast<T>(sdy / m), mdyx = static_cast<T>(sdyx / m);
    for (int n = 0; n < batch; ++n) {
      const int64_t off = (static_cast<int64_t>(n) * channels + c) * spatial;
      for (int s = 0; s < spatial; ++s) {
        grad_x[off + s] =
            training ? scale * (grad_y[off + s] - mdy - xhat[off + s] * mdyx)
                     : scale * grad_y[off + s];
      }
    }
  }
}

// ---------------------------------------------------------------------------
// Pose outputs

template <typename T>
void ScaledTanhForward(const T* x, int64_t size, double scale, T* y) {
  const T s = static_cast<T>(scale);
  for (int64_t i = 0; i < size; ++i) y[i] = s * std::tanh(x[i]);
}

template <typename T>
void ScaledTanhBackward(const T* y, const T* grad_y, int64_t size, double scale,
                        T* grad_x) {
  const T s = static_cast<T>(scale);
  for (int64_t i = 0; i < size; ++i)
    grad_x[i] = grad_y[i] * (s - y[i] * y[i] / s);
}

template <typename T>
void L2NormalizeForward(const T* x, int batch, int dim, double eps, T* norm,
                        T* y) {
  for (int n = 0; n < batch; ++n) {
    const T* xr = x + static_cast<int64_t>(n) * dim;
    T* yr = y + static_cast<int64_t>(n) * dim;
    T sq = 0;
    for (int d = 0; d < dim; ++d) sq += xr[d] * xr[d];
    const T r = std::max(std::sqrt(sq), static_cast<T>(eps));
    norm[n] = r;
    for (int d = 0; d < dim; ++d) yr[d] = xr[d] / r;
  }
}

template <typename T>
void L2NormalizeBackward(const T* y, const T* norm, const T* grad_y, int batch,
                         int dim, double eps, T* grad_x) {
  for (int n = 0; n < batch; ++n) {
    const T* yr = y + static_cast<int64_t>(n) * dim;
    const T* dyr = grad_y + static_cast<int64_t>(n) * dim;
    T* dxr = grad_x + static_cast<int64_t>(n) * dim;
    const T r = norm[n];
    if (r <= static_cast<T>(eps)) {  // clamped: y = x / eps is linear
      for (int d = 0; d < dim; ++d) dxr[d] = dyr[d] / r;
      continue;
    }
    T dot = 0;
    for (int d = 0; d < dim; ++d) dot += yr[d] * dyr[d];
    for (int d = 0; d < dim; ++d) dxr[d] = (dyr[d] - yr[d] * dot) / r;
  }
}

// ---------------------------------------------------------------------------
// Losses

template <typename T>
double SoftmaxCrossEntropy(const T* logits, const int* labels, int batch,
                           int num_classes, T* grad_logits) {
  double loss = 0;
  for (int n = 0; n < batch; ++n) {
    const T* z = logits + static_cast<int64_t>(n) * num_classes;
    CHECK_GE(labels[n], 0);
    CHECK_LT(labels[n], num_classes);
    T zmax = z[0];
    for (int k = 1; k < num_classes; ++k) zmax = std::max(zmax, z[k]);
    double denom = 0;
    for (int k = 0; k < num_classes; ++k)
      denom += std::exp(double(z[k] - zmax));
    const double log_denom = std::log(denom);
    loss -= double(z[labels[n]] - zmax) - log_denom;
    if (grad_logits != nullptr) {
      T* g = grad_logits + static_cast<int64_t>(n) * num_classes;
      for (int k = 0; k < num_classes; ++k) {
        const double p = std::exp(double(z[k] - zmax) - log_denom);
        g[k] = static_cast<T>((p - (k == labels[n] ? 1.0 : 0.0)) / batch);
      }
    }
  }
  return loss / batch;
}

template <typename T>
double MeanSquaredError(const T* y, const T* target, int batch, int dim,
                        T* grad_y) {
  double loss = 0;
  const int64_t size = static_cast<int64_t>(batch) * dim;
  for (int64_t i = 0; i < size; ++i) {
    const double d = double(y[i]) - double(target[i]);
    loss += d * d;
    if (grad_y) grad_y[i] = static_cast<T>(2.0 * d / batch);
  }
  return loss / batch;
}

// ---------------------------------------------------------------------------
// Instantiations

#define POSEREG_INSTANTIATE_KERNELS(T)                                         \
  template void Im2Col<T>(const T*, const ConvGeometry&, T*);                  \
  template void Col2Im<T>(const T*, const ConvGeometry&, T*);                  \
  template void ConvolutionForward<T>(const T*, const T*, const T*, int,       \
                                      const ConvGeometry&, T*, T*, bool);      \
  template void ConvolutionBackward<T>(const T*, const T*, const T*, int,      \
                                       const ConvGeometry&, T*, T*, T*, T*,    \
                                       T*);                                    \
  template void LrnForward<T>(const T*, int, int, int, const LrnParams&, T*,   \
                              T*);                                             \
  template void LrnBackward<T>(const T*, const T*, const T*, const T*, int,    \
                               int, int, const LrnParams&, T*, T*);            \
  template void MaxPoolForward<T>(const T*, int, const PoolGeometry&, T*,      \
                                  int32_t*);                                   \
  template void MaxPoolBackward<T>(const T*, const int32_t*, int,              \
                                   const PoolGeometry&, T*);                   \
  template void InnerProductForward<T>(const T*, const T*, const T*, int, int, \
                                       int, T*, bool);                         \
  template void InnerProductBackward<T>(const T*, const T*, const T*, int,     \
                                        int, int, T*, T*, T*);                 \
  template void ReluForward<T>(const T*, int64_t, T*);                         \
  template void ReluBackward<T>(const T*, const T*, int64_t, T*);              \
  template void DropoutForwardTrain<T>(const T*, int64_t, double,              \
                                       std::mt19937_64*, T*, T*);              \
  template void DropoutBackwardTrain<T>(const T*, const T*, int64_t, T*);      \
  template void BatchNormForwardTrain<T>(const T*, int, int, int, const T*,    \
                                         const T*, double, double, T*, T*, T*, \
                                         T*, T*, T*, bool);                    \
  template void BatchNormForwardInference<T>(                                  \
      const T*, int, int, int, const T*, const T*, double, const T*, const T*, \
      T*, T*, T*, bool);                                                       \
  template void BatchNormBackward<T>(const T*, const T*, const T*, const T*,   \
                                     int, int, int, bool, T*, T*, T*);         \
  template void ScaledTanhForward<T>(const T*, int64_t, double, T*);           \
  template void ScaledTanhBackward<T>(const T*, const T*, int64_t, double,     \
                                      T*);                                     \
  template void L2NormalizeForward<T>(const T*, int, int, double, T*, T*);     \
  template void L2NormalizeBackward<T>(const T*, const T*, const T*, int, int, \
                                       double, T*);                            \
  template double SoftmaxCrossEntropy<T>(const T*, const int*, int, int, T*);  \
  template double MeanSquaredError<T>(const T*, const T*, int, int, T*);

POSEREG_INSTANTIATE_KERNELS(float)
POSEREG_INSTANTIATE_KERNELS(double)

}  // namespace posereg::network
