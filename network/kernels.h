// The layer kernels: every forward and backward pass written out as a plain
// function on raw NCHW arrays (llm.c style). Shapes are given in comments;
// N = batch. All buffers are provided by the caller (the layer objects in
// layers.h allocate them once per batch capacity); no kernel allocates.
//
// Gradient conventions: a backward writes (does not accumulate) grad_input
// and the parameter gradients. Any grad_* pointer may be null to skip it.
//
// Templated on the scalar; instantiated for float (production) and double
// (finite-difference gradient tests, and double evaluation from Ceres code).
#ifndef POSEREG_NETWORK_KERNELS_H_
#define POSEREG_NETWORK_KERNELS_H_

#include <cstdint>
#include <random>

#include "network/gemm.h"  // Gemm, KernelThreads, MinParallelWork

namespace posereg::network {

// ---------------------------------------------------------------------------
// Convolution (cross-correlation, as in Caffe and PyTorch), with groups.
//   input  [N, C, H, W]
//   weight [M, C/groups, kh, kw]
//   bias   [M]
//   output [N, M, Ho, Wo],  Ho = (H + 2 pad_h - kh) / stride_h + 1 (floor)
// Implemented as im2col + GEMM per sample and group:
//   col_g [K, Ho*Wo] (K = C/groups*kh*kw),  out_g = W_g [M/groups, K] * col_g.
// Threads (when the work is large enough): the first N - N % threads samples
// are split over threads (each thread has its own col buffer and
// weight-gradient accumulator); the remaining samples (all of them when
// N < threads) run one by one with all threads: Im2Col/Col2Im split over
// input channels, the GEMMs over output channels or output pixels (Gemm).
struct ConvGeometry {
  int channels = 0, height = 0, width = 0;
  int num_output = 0;
  int kernel_h = 1, kernel_w = 1;
  int stride_h = 1, stride_w = 1;
  int pad_h = 0, pad_w = 0;
  int groups = 1;
  int out_height = 0, out_width = 0;

  int64_t ColRows() const {  // K
    return static_cast<int64_t>(channels / groups) * kernel_h * kernel_w;
  }
  int64_t ColCols() const {  // Ho*Wo
    return static_cast<int64_t>(out_height) * out_width;
  }
  int64_t WeightSize() const {
    return static_cast<int64_t>(num_output) * ColRows();
  }
  bool IsPointwise() const {  // 1x1, stride 1, no padding: col == image
    return kernel_h == 1 && kernel_w == 1 && stride_h == 1 && stride_w == 1 &&
           pad_h == 0 && pad_w == 0;
  }
};
// Fills out_height/out_width (floor rounding). Returns false if the kernel
// does not fit in the padded input.
bool ComputeConvOutput(ConvGeometry* g);
// Size in elements of the col workspace: threads * C*kh*kw * Ho*Wo.
int64_t ConvColWorkspaceSize(const ConvGeometry& g, int threads);
// Size of the per-thread weight+bias gradient accumulators.
int64_t ConvGradWorkspaceSize(const ConvGeometry& g, int threads);

// image [C, H, W] -> col [C*kh*kw, Ho*Wo]; row (c*kh + i)*kw + j, column
// oh*Wo + ow holds image[c, oh*stride_h - pad_h + i, ow*stride_w - pad_w + j]
// (0 outside the image).
template <typename T>
void Im2Col(const T* image, const ConvGeometry& g, T* col);
// The adjoint of Im2Col: image = sum of col entries at their source pixels.
template <typename T>
void Col2Im(const T* col, const ConvGeometry& g, T* image);

// relu: output = max(output, 0) in the same pass, on each thread's block
// while it is in cache (a following in-place ReLU layer fused; the same
// argument on the inner-product and BatchNorm forwards).
template <typename T>
void ConvolutionForward(const T* input, const T* weight, const T* bias,
                        int batch, const ConvGeometry& g, T* col_workspace,
                        T* output, bool relu = false);
// grad_weight = sum_n sum_g dOut_g col_g^T, grad_bias = sum over N, Ho, Wo of
// dOut, grad_input = Col2Im(W_g^T dOut_g).
template <typename T>
void ConvolutionBackward(const T* input, const T* weight, const T* grad_output,
                         int batch, const ConvGeometry& g, T* col_workspace,
                         T* grad_workspace, T* grad_input, T* grad_weight,
                         T* grad_bias);

// ---------------------------------------------------------------------------
// Local response normalisation across channels (Caffe's LRN, ACROSS_CHANNELS):
//   scale[n,c,h,w] = k + alpha/local_size * sum_{j in win(c)} a[n,j,h,w]^2
//   b = a * scale^-beta
// with win(c) = [c - (local_size-1)/2, c - (local_size-1)/2 + local_size - 1]
// clipped to [0, C).
//   input, output, scale [N, C, H, W]
// Backward:
//   da_i = db_i scale_i^-beta
//          - 2 alpha beta / local_size * a_i * sum_{j: i in win(j)} db_j b_j /
//          scale_j
struct LrnParams {
  int local_size = 5;
  double alpha = 1e-4;
  double beta = 0.75;
  double k = 1.0;
};
// Workspace elements needed by LrnBackward: threads * (C + 1) * H*W.
int64_t LrnWorkspaceSize(int channels, int spatial, int threads);
template <typename T>
void LrnForward(const T* input, int batch, int channels, int spatial,
                const LrnParams& p, T* scale, T* output);
template <typename T>
void LrnBackward(const T* input, const T* output, const T* scale,
                 const T* grad_output, int batch, int channels, int spatial,
                 const LrnParams& p, T* workspace, T* grad_input);

// ---------------------------------------------------------------------------
// Max pooling.
//   input [N, C, H, W] -> output [N, C, Ho, Wo], argmax [N, C, Ho, Wo]
//   (argmax = index h*W + w of the maximum inside its input plane).
// Output size, ceil mode (Caffe):  Ho = ceil((H + 2 pad - k) / stride) + 1,
//   then Ho -= 1 if (Ho - 1) * stride >= H + pad (the last window must start
//   inside the image or its top/left padding; Caffe applies this when pad > 0,
//   and it can only trigger there when kernel >= stride; PyTorch's ceil_mode
//   applies it always, as here). Floor mode: (H + 2 pad - k) / stride + 1.
// Window of output row oh: rows [oh*stride - pad, oh*stride - pad + k)
//   clipped to [0, H) (padding never wins the max). Ties: the first maximum
//   in row-major window order.
struct PoolGeometry {
  int channels = 0, height = 0, width = 0;
  int kernel_h = 2, kernel_w = 2;
  int stride_h = 2, stride_w = 2;
  int pad_h = 0, pad_w = 0;
  bool ceil_mode = true;
  int out_height = 0, out_width = 0;
};
// Fills out_height/out_width; returns false if no window fits.
bool ComputePoolOutput(PoolGeometry* g);
template <typename T>
void MaxPoolForward(const T* input, int batch, const PoolGeometry& g, T* output,
                    int32_t* argmax);
template <typename T>
void MaxPoolBackward(const T* grad_output, const int32_t* argmax, int batch,
                     const PoolGeometry& g, T* grad_input);

// ---------------------------------------------------------------------------
// Inner product (fully connected), any input shape flattened to [N, K].
//   x [N, K] row-major, weight [M, K] row-major (PyTorch nn.Linear layout),
//   bias [M], y [N, M]:   y = x W^T + 1 b^T
// Backward: dx = dy W [N, K],  dW = dy^T x [M, K],  db = 1^T dy [M].
// Threads: one parallel region per call; forward splits the output features
// (or the batch when out_features is small), the bias is added to each
// thread's block; backward gives each thread its rows of dW and db and its
// columns of dx (see Gemm).
template <typename T>
void InnerProductForward(const T* x, const T* weight, const T* bias, int batch,
                         int in_features, int out_features, T* y,
                         bool relu = false);
template <typename T>
void InnerProductBackward(const T* x, const T* weight, const T* grad_y,
                          int batch, int in_features, int out_features,
                          T* grad_x, T* grad_weight, T* grad_bias);

// ---------------------------------------------------------------------------
// ReLU: y = max(x, 0); dx = dy * [y > 0]. Safe in place (y == x, dx == dy).
template <typename T>
void ReluForward(const T* x, int64_t size, T* y);
template <typename T>
void ReluBackward(const T* y, const T* grad_y, int64_t size, T* grad_x);

// ---------------------------------------------------------------------------
// Dropout with inverted scaling, ratio p = probability of dropping:
//   train:      mask_i = Bernoulli(1 - p) / (1 - p),  y = x * mask
//   inference:  y = x
// Backward: dx = dy * mask (train), dx = dy (inference).
template <typename T>
void DropoutForwardTrain(const T* x, int64_t size, double ratio,
                         std::mt19937_64* rng, T* mask, T* y);
template <typename T>
void DropoutBackwardTrain(const T* mask, const T* grad_y, int64_t size,
                          T* grad_x);

// ---------------------------------------------------------------------------
// Batch normalisation over the batch (and spatial) dimensions.
//   x, y, xhat [N, C, S]  (S = H*W for [N,C,H,W], S = 1 for [N,C])
//   gamma, beta, running_mean, running_var, mean, inv_std [C]
// Train: mean_c, var_c = biased mean/variance over the m = N*S values of
//   channel c; xhat = (x - mean) / sqrt(var + eps); y = gamma xhat + beta;
//   running = (1 - momentum) running + momentum batch (PyTorch convention,
//   the running variance uses the unbiased m/(m-1) var; for m = 1 the biased
//   one, where PyTorch refuses).
// Inference: xhat = (x - running_mean) / sqrt(running_var + eps).
// relu: y = max(y, 0) (a fused ReLU; xhat is unaffected).
// gamma/beta null means no affine transform (gamma = 1, beta = 0).
// Backward (train): dx = gamma inv_std / m (m dy - sum dy - xhat sum dy xhat)
// Backward (inference): dx = gamma inv_std dy.
// Both: dgamma = sum dy xhat, dbeta = sum dy.
template <typename T>
void BatchNormForwardTrain(const T* x, int batch, int channels, int spatial,
                           const T* gamma, const T* beta, double epsilon,
                           double momentum, T* running_mean, T* running_var,
                           T* mean, T* inv_std, T* xhat, T* y,
                           bool relu = false);
template <typename T>
void BatchNormForwardInference(const T* x, int batch, int channels, int spatial,
                               const T* gamma, const T* beta, double epsilon,
                               const T* running_mean, const T* running_var,
                               T* inv_std, T* xhat, T* y, bool relu = false);
template <typename T>
void BatchNormBackward(const T* grad_y, const T* xhat, const T* inv_std,
                       const T* gamma, int batch, int channels, int spatial,
                       bool training, T* grad_x, T* grad_gamma, T* grad_beta);

// ---------------------------------------------------------------------------
// Axis-angle output: y = scale * tanh(x) (scale = pi bounds the angle).
//   dx = dy * scale * (1 - tanh(x)^2) = dy * (scale - y^2 / scale)
template <typename T>
void ScaledTanhForward(const T* x, int64_t size, double scale, T* y);
template <typename T>
void ScaledTanhBackward(const T* y, const T* grad_y, int64_t size, double scale,
                        T* grad_x);

// Quaternion output: each row of x [N, D] divided by its L2 norm:
//   y = x / r, r = max(|x|, eps);  dx = (dy - y (y . dy)) / r  (for |x| > eps)
//   norm [N] keeps r for the backward.
template <typename T>
void L2NormalizeForward(const T* x, int batch, int dim, double eps, T* norm,
                        T* y);
template <typename T>
void L2NormalizeBackward(const T* y, const T* norm, const T* grad_y, int batch,
                         int dim, double eps, T* grad_x);

// ---------------------------------------------------------------------------
// Softmax cross-entropy (mean over the batch), for classification.
//   logits [N, K], labels [N] in [0, K)
//   loss = -1/N sum_n log softmax(logits_n)[label_n]
//   grad_logits = (softmax(logits) - onehot(labels)) / N   (may be null)
// Returns the loss. Computed with the max-shift for stability.
template <typename T>
double SoftmaxCrossEntropy(const T* logits, const int* labels, int batch,
                           int num_classes, T* grad_logits);

// Mean squared error 1/N sum_n |y_n - t_n|^2 over rows of [N, D]
// (the pose heads' warm-start loss); grad_y = 2 (y - t) / N (may be null).
template <typename T>
double MeanSquaredError(const T* y, const T* target, int batch, int dim,
                        T* grad_y);

}  // namespace posereg::network

#endif  // POSEREG_NETWORK_KERNELS_H_
