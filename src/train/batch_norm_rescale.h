// An exact reparametrisation of a network's BatchNorm layers in inference
// mode, applied to the fitted heads before `posereg finetune` trains them.
//
// In inference mode a BatchNorm layer after an inner product computes, per
// channel c,
//   y_c = gamma_c (w_c . x + b_c - mu_c) / sqrt(var_c + eps) + beta_c,
// with the population statistics (mu_c, var_c) held fixed. Its gradient with
// respect to the row w_c is gamma_c x / sqrt(var_c + eps) dL/dy_c, so a step
// of SGD changes y_c by lr gamma_c^2 |x|^2 / (var_c + eps) dL/dy_c: a head
// fitted with strong weight decay (small w, so small var) moves by orders of
// magnitude more per step than one with var near 1, and fine-tuning at any
// learning rate that suits the features throws the heads far off.
//
// Rescaling the row, the bias and the statistics of channel c by s_c and
// gamma_c by g_c leaves y_c unchanged for every input:
//   w_c <- s w_c, b_c <- s b_c, mu_c <- s mu_c, var_c <- s^2 var_c,
//   gamma_c <- gamma_c sqrt(s^2 var_c + eps) / (s sqrt(var_c + eps)).
// With s_c = 1 / sqrt(var_c) the channel's input has unit variance, the
// scale at which a learning rate means the same for every head.
#ifndef POSEREG_SRC_TRAIN_BATCH_NORM_RESCALE_H_
#define POSEREG_SRC_TRAIN_BATCH_NORM_RESCALE_H_

#include "network/network.h"

namespace posereg::train {

// Rescales, as above, every channel with var_c > 0 of every BatchNorm layer
// (with a scale parameter) that directly follows an inner product layer.
// Returns the number of channels rescaled. The network's outputs in
// inference mode are unchanged up to float rounding.
int RescaleBatchNormInputsToUnitVariance(network::Network* net);

}  // namespace posereg::train

#endif  // POSEREG_SRC_TRAIN_BATCH_NORM_RESCALE_H_
