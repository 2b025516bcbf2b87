// The classification task of `posereg pretrain`: the label of a render, the
// size of the classifier, and the loss and accuracies on its logits.
//
// Single-softmax targets (instance, category, instance_view) give every
// render one of PretrainNumClasses() labels, ordered so that
// label / PretrainClassesPerCategory() is the category.
//
// The viewpoint target is factorised, as Su et al.'s "Render for CNN" (ICCV
// 2015) trains on renders: a category softmax, then per category its own
// azimuth, elevation and in-plane (theta) softmaxes,
//   logits = [category (12) | for c = 0..11: azimuth (A) elevation (E) theta
//   (T)] loss   = CE(category) + CE(azimuth_c) + CE(elevation_c) + CE(theta_c),
// with c the true category (the other categories' angle logits get no
// gradient). The label packs ((c A + a) E + e) T + t. Azimuth bins are
// eval::AzimuthBin's (A = view_bins, bin 0 centred on azimuth 0); elevation
// bins split [-30, 90) degrees and theta bins [-30, 30) evenly (the ranges
// the viewpoint samplers draw, src/render/viewpoint_sampler.cc), angles
// outside them going to the end bins.
#ifndef POSEREG_SRC_TRAIN_PRETRAIN_TARGET_H_
#define POSEREG_SRC_TRAIN_PRETRAIN_TARGET_H_

#include <cstdint>
#include <string>

#include "src/render/viewpoint_sampler.h"

namespace posereg::train {

struct PretrainOptions;

enum class PretrainTarget {
  kInstance,  // class_id * cad_per_class + instance
  kCategory,  // class_id
  // (class_id * cad_per_class + instance) * view_bins + azimuth bin: a
  // classifier that must also tell the viewpoint; an instance classifier
  // alone learns features invariant to the pose the heads must regress.
  kInstanceView,
  // Category, then azimuth, elevation and theta bins of that category
  // (factorised, see above).
  kViewpoint,
};
bool ParsePretrainTarget(const std::string& name, PretrainTarget* target);
const char* PretrainTargetName(PretrainTarget target);

// Outputs of the classifier (the last inner product's num_output).
int PretrainNumClasses(const PretrainOptions& options);
// Single-softmax targets: consecutive labels per category; the viewpoint
// target: the angle logits per category (A + E + T).
int PretrainClassesPerCategory(const PretrainOptions& options);
// Accuracy of a uniform guess: 1 / classes, for the viewpoint target 1 / A
// (its accuracy is the azimuth bin's).
double PretrainChanceAccuracy(const PretrainOptions& options);
// The loss of uniform logits: ln(classes), for the viewpoint target the sum
// of its four softmaxes' ln(size).
double PretrainUniformLoss(const PretrainOptions& options);
// What the accuracy counts, for logs and charts.
std::string PretrainAccuracyName(const PretrainOptions& options);
// One line describing the output layout, for the model file's provenance.
std::string PretrainOutputLayout(const PretrainOptions& options);

// Bins of the viewpoint target (see above).
int PretrainElevationBin(double elevation_degrees, int bins);
int PretrainThetaBin(double theta_degrees, int bins);

// The label of a render of CAD `instance` (0-based) of `class_id` whose
// image shows the object at `shown` (the mirrored pose when the crop is
// flipped).
int PretrainLabel(const PretrainOptions& options, int class_id, int instance,
                  const render::PoseDegrees& shown);

struct PretrainBatchScore {
  double loss = 0;  // mean over the batch
  // Single-softmax targets: argmax == label; viewpoint: the azimuth bin's
  // argmax within the true category's logits == the label's bin.
  int64_t correct = 0;
  // Single-softmax targets: argmax / per category == the label's category;
  // viewpoint: the category softmax's argmax.
  int64_t category_correct = 0;
};

// Scores logits [batch, PretrainNumClasses] against labels; `grad_logits`
// (may be null) receives d loss / d logits, of the batch mean.
PretrainBatchScore ScorePretrainBatch(const PretrainOptions& options,
                                      const float* logits, const int* labels,
                                      int batch, float* grad_logits);

}  // namespace posereg::train

#endif  // POSEREG_SRC_TRAIN_PRETRAIN_TARGET_H_
