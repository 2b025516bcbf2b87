#include "src/train/head_fitter.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>
#include <unistd.h>

#include <Eigen/LU>
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <set>
#include <string>
#include <vector>

#include "cost_functions/pose_bins.h"
#include "src/data/pascal3d_types.h"
#include "src/eval/distribution_metrics.h"
#include "src/features/synthetic_cache.h"
#include "src/so3/distance.h"
#include "src/so3/matrix_fisher.h"
#include "src/so3/pascal3d_camera.h"
#include "src/train/cache_predictions.h"
#include "src/util/atomic_file.h"
#include "src/util/random.h"
#include "tests/fixtures/network_difference.h"
#include "tests/fixtures/scoped_temp_dir.h"

namespace posereg::train {
namespace {

using cost_functions::RotationParam;

features::FeatureCache Cache(int per_class, uint64_t sample_seed,
                             double noise_sigma = 0.01) {
  features::SyntheticCacheOptions o;
  o.class_names = {"car", "chair"};
  o.samples_per_class = per_class;
  o.feature_dim = 64;
  o.hidden_dim = 32;
  o.noise_sigma = noise_sigma;
  o.embedding_seed = 11;
  o.sample_seed = sample_seed;
  return features::MakeSyntheticCache(o);
}

FitOptions SmallHead(Solver solver, RotationParam param) {
  FitOptions o;
  o.solver = solver;
  o.representation = param;
  o.hidden = {128, 64};
  o.stage1_epochs = 20;
  // Plain SGD with the 1/(1+epoch) schedule creeps; it gets more epochs (it
  // is also the cheapest per epoch).
  o.stage2_epochs = solver == Solver::kSgd ? 400 : 150;
  o.batch_size = 32;
  // Plain SGD needs a larger step than Adam for the same progress.
  o.learning_rate = solver == Solver::kSgd ? 1e-2 : 3e-3;
  if (solver == Solver::kSgd) o.schedule = "step:150:0.2";
  o.stage1_iterations = 100;
  o.stage2_iterations = 300;
  o.lm_rounds = 1;
  o.lm_iterations = 10;
  o.lm_lbfgs_iterations = 300;
  o.log_every = 1000;
  return o;
}

struct SolverCase {
  Solver solver;
  RotationParam param;
};

std::string SolverCaseName(const ::testing::TestParamInfo<SolverCase>& info) {
  return std::string(SolverName(info.param.solver)) + "_" +
         cost_functions::RotationParamName(info.param.param);
}

class EverySolverTest : public ::testing::TestWithParam<SolverCase> {};

// The acceptance test: on features that are a fixed random nonlinear
// embedding of the rotation plus noise, every solver reaches a held-out
// MedErr under 3 degrees, for every representation.
TEST_P(EverySolverTest, ReachesHeldOutMedErrUnderThreeDegrees) {
  const features::FeatureCache train = Cache(1000, 2);
  const features::FeatureCache val = Cache(200, 3);
  HeadSet heads;
  const auto results = FitAllHeads(
      SmallHead(GetParam().solver, GetParam().param), train, &val, &heads);
  ASSERT_EQ(results.size(), 2u);
  for (const HeadFitResult& r : results) {
    std::printf(
        "%s %s: val MedErr %.3f deg, acc %.3f, %.2f s, %lld evaluations\n",
        SolverName(GetParam().solver), r.class_name.c_str(), r.val_mederr_deg,
        r.val_acc_pi6, r.wall_seconds,
        static_cast<long long>(r.gradient_evaluations));
    EXPECT_LT(r.val_mederr_deg, 3.0) << r.class_name;
    EXPECT_GE(r.val_mederr_deg, 0.0);
  }
}

INSTANTIATE_TEST_SUITE_P(
    Solvers, EverySolverTest,
    ::testing::Values(
        SolverCase{Solver::kCeresLbfgs, RotationParam::kAxisAngle},
        SolverCase{Solver::kCeresLbfgs, RotationParam::kQuaternion},
        SolverCase{Solver::kCeresLm, RotationParam::kAxisAngle},
        SolverCase{Solver::kCeresLm, RotationParam::kQuaternion},
        SolverCase{Solver::kAdam, RotationParam::kAxisAngle},
        SolverCase{Solver::kAdam, RotationParam::kQuaternion},
        SolverCase{Solver::kSgd, RotationParam::kAxisAngle},
        SolverCase{Solver::kSgd, RotationParam::kQuaternion},
        SolverCase{Solver::kCeresLbfgs, RotationParam::kSixD},
        SolverCase{Solver::kCeresLbfgs, RotationParam::kSvd},
        SolverCase{Solver::kCeresLm, RotationParam::kSixD},
        SolverCase{Solver::kCeresLm, RotationParam::kSvd},
        SolverCase{Solver::kAdam, RotationParam::kSixD},
        SolverCase{Solver::kAdam, RotationParam::kSvd},
        SolverCase{Solver::kSgd, RotationParam::kSixD},
        SolverCase{Solver::kSgd, RotationParam::kSvd},
        SolverCase{Solver::kCeresLbfgs, RotationParam::kMatrixFisher},
        SolverCase{Solver::kAdam, RotationParam::kMatrixFisher},
        SolverCase{Solver::kSgd, RotationParam::kMatrixFisher},
        SolverCase{Solver::kCeresLbfgs, RotationParam::kBinDelta24},
        SolverCase{Solver::kAdam, RotationParam::kBinDelta24},
        SolverCase{Solver::kSgd, RotationParam::kBinDelta24}),
    SolverCaseName);

class ClassificationFitTest : public ::testing::TestWithParam<SolverCase> {};

// Classification heads cannot beat their bins: the floor is the held-out
// MedErr of the truths' own bin centres. Every solver that accepts them
// comes within 3 degrees of it on the synthetic cache.
TEST_P(ClassificationFitTest, ReachesTheBinCentresFloor) {
  const RotationParam param = GetParam().param;
  const features::FeatureCache train = Cache(1000, 2);
  const features::FeatureCache val = Cache(200, 3);
  std::vector<double> floor_errors;
  std::vector<double> scores(cost_functions::NumOutputs(param));
  for (const Eigen::Matrix3d& R : val.rotations) {
    cost_functions::RotationToOutput(param, R, scores.data());
    floor_errors.push_back(
        so3::GeodesicDistanceLog(
            cost_functions::OutputToRotation(param, scores.data()), R) *
        180 / so3::kPi);
  }
  std::nth_element(floor_errors.begin(),
                   floor_errors.begin() + floor_errors.size() / 2,
                   floor_errors.end());
  const double floor = floor_errors[floor_errors.size() / 2];
  HeadSet heads;
  const auto results =
      FitAllHeads(SmallHead(GetParam().solver, param), train, &val, &heads);
  ASSERT_EQ(results.size(), 2u);
  for (const HeadFitResult& r : results) {
    std::printf("%s %s %s: val MedErr %.3f deg (bin-centre floor %.3f)\n",
                SolverName(GetParam().solver),
                cost_functions::RotationParamName(param), r.class_name.c_str(),
                r.val_mederr_deg, floor);
    EXPECT_LT(r.val_mederr_deg, floor + 3.0) << r.class_name;
    EXPECT_GE(r.val_mederr_deg, 0.0);
  }
}

INSTANTIATE_TEST_SUITE_P(
    Solvers, ClassificationFitTest,
    ::testing::Values(SolverCase{Solver::kCeresLbfgs, RotationParam::kBins24},
                      SolverCase{Solver::kAdam, RotationParam::kBins24},
                      SolverCase{Solver::kSgd, RotationParam::kBins24},
                      SolverCase{Solver::kCeresLbfgs, RotationParam::kBins360}),
    SolverCaseName);

// Levenberg-Marquardt and the log losses need a Log residual, which a
// classification head does not have, and a matrix Fisher head does not
// train on (its loss is its likelihood): one clear error each.
TEST(ClassificationFitTest, LevenbergMarquardtAndLogLossesAreRefused) {
  for (RotationParam param :
       {RotationParam::kBins24, RotationParam::kMatrixFisher,
        RotationParam::kBinDelta24}) {
    SCOPED_TRACE(cost_functions::RotationParamName(param));
    FitOptions o = SmallHead(Solver::kCeresLm, param);
    util::OptionError error = o.Check();
    EXPECT_EQ(error.field, "solver");
    EXPECT_NE(error.problem.find("ceres_lm needs a Log residual"),
              std::string::npos)
        << error.problem;
    o.solver = Solver::kCeresLbfgs;
    std::string parse_error;
    ASSERT_TRUE(cost_functions::HeadLoss::Parse("log:cauchy:0.2",
                                                &o.stage2_loss, &parse_error));
    error = o.Check();
    EXPECT_EQ(error.field, "loss");
    o.stage2_loss = cost_functions::HeadLoss();
    EXPECT_TRUE(o.Check().ok());
  }
}

// A bin + delta fit: each category's pose bins are the k-means of its own
// training rows' rotations (seeded by the fit's seed and the class), they
// travel in the heads file with the head, predictions (rotations) decode
// against them the same after a reload, and a file without them or with a
// centre that is not a rotation is refused with the dataset's name.
TEST(BinDeltaFitTest, PoseBinsAreFittedSavedAndChecked) {
  const features::FeatureCache train = Cache(400, 2);
  const features::FeatureCache val = Cache(100, 3);
  FitOptions o = SmallHead(Solver::kCeresLbfgs, RotationParam::kBinDelta24);
  o.stage1_iterations = 20;
  o.stage2_iterations = 20;
  HeadSet heads;
  FitAllHeads(o, train, &val, &heads);
  ASSERT_EQ(heads.pose_bins.size(), 2u);
  for (size_t c = 0; c < 2; ++c) {
    const ClassData data = GatherClass(train, static_cast<int32_t>(c));
    const cost_functions::PoseBinCentres expected =
        cost_functions::FitPoseBins(data.rotations, 24, o.seed * 7919 + c);
    ASSERT_EQ(heads.pose_bins[c].size(), 24u);
    for (int k = 0; k < 24; ++k)
      EXPECT_EQ(heads.pose_bins[c][k], expected[k]) << c << " " << k;
  }
  const test_util::ScopedTempDir dir("head_fitter_bin_delta",
                                     test_util::BuildTestTmp());
  const std::string path = dir.File("heads.h5");
  SaveHeads(path, heads);
  const HeadSet loaded = LoadHeads(path);
  ASSERT_EQ(loaded.pose_bins.size(), 2u);
  for (size_t c = 0; c < 2; ++c) {
    ASSERT_NE(loaded.PoseBinsOf(c), nullptr);
    for (int k = 0; k < 24; ++k)
      EXPECT_LT((loaded.pose_bins[c][k] - heads.pose_bins[c][k]).norm(), 1e-15);
    const ClassData data = GatherClass(val, static_cast<int32_t>(c));
    const auto before = PredictRotations(
        heads.heads[c].get(), heads.representation, data.data.features,
        data.data.num_samples, 64, nullptr, heads.PoseBinsOf(c));
    const auto after = PredictRotations(
        loaded.heads[c].get(), loaded.representation, data.data.features,
        data.data.num_samples, 64, nullptr, loaded.PoseBinsOf(c));
    for (size_t i = 0; i < before.size(); ++i) {
      EXPECT_LT((before[i] - after[i]).norm(), 1e-12);
      EXPECT_LT((after[i].transpose() * after[i] - Eigen::Matrix3d::Identity())
                    .norm(),
                1e-6);
      EXPECT_NEAR(after[i].determinant(), 1.0, 1e-6);
    }
  }
  // Without the centres, and with one that is not a rotation.
  HeadSet broken;
  broken.representation = heads.representation;
  broken.class_names = heads.class_names;
  broken.feature_layer = heads.feature_layer;
  broken.feature_model = heads.feature_model;
  broken.feature_dim = heads.feature_dim;
  std::vector<network::Network*> networks = {heads.heads[0].get(),
                                             heads.heads[1].get()};
  SaveHeads(path, broken, networks);
  EXPECT_THAT([&] { LoadHeads(path); },
              ::testing::ThrowsMessage<std::runtime_error>(
                  ::testing::HasSubstr("/pose_bins/car is missing")));
  broken.pose_bins = heads.pose_bins;
  broken.pose_bins[1][5](0, 0) += 0.1;
  SaveHeads(path, broken, networks);
  EXPECT_THAT([&] { LoadHeads(path); },
              ::testing::ThrowsMessage<std::runtime_error>(
                  ::testing::HasSubstr("/pose_bins/chair: centre 5 is not a "
                                       "rotation")));
}

// A matrix Fisher head's concentration is scaled to the validation
// likelihood: the validation NLL does not rise, the kept head is at the
// optimum (a second calibration finds a scale of 1), the mode is unchanged
// (the validation MedErr measured before the scaling is the kept head's),
// and on held-out test rows the predicted distributions are roughly
// calibrated.
TEST(MatrixFisherFitTest, ConcentrationIsCalibratedOnValidation) {
  const features::FeatureCache train = Cache(400, 2);
  const features::FeatureCache val = Cache(200, 3);
  const features::FeatureCache test = Cache(300, 4);
  FitOptions o = SmallHead(Solver::kCeresLbfgs, RotationParam::kMatrixFisher);
  o.hidden = {64, 32};
  o.stage2_iterations = 150;
  HeadSet heads;
  const auto results = FitAllHeads(o, train, &val, &heads);
  ASSERT_EQ(results.size(), 2u);
  for (size_t c = 0; c < results.size(); ++c) {
    const HeadFitResult& r = results[c];
    SCOPED_TRACE(r.class_name);
    std::printf("%s: concentration x %.4f, val NLL %.4f -> %.4f\n",
                r.class_name.c_str(), r.concentration_scale, r.val_nll_before,
                r.val_nll_after);
    EXPECT_NE(r.concentration_scale, 1.0);
    EXPECT_LE(r.val_nll_after, r.val_nll_before + 1e-12);
    const ClassData val_rows = GatherClass(val, static_cast<int32_t>(c));
    const ConcentrationScale again = FitConcentrationScale(
        heads.heads[c].get(), val_rows.data.features, val_rows.rotations);
    EXPECT_NEAR(again.scale, 1.0, 1e-4);
    EXPECT_FALSE(again.at_bound);
    EXPECT_NEAR(again.nll_before, r.val_nll_after, 1e-4);
    const auto modes =
        PredictRotations(heads.heads[c].get(), RotationParam::kMatrixFisher,
                         val_rows.data.features, val_rows.data.num_samples);
    std::vector<double> errors;
    for (size_t i = 0; i < modes.size(); ++i)
      errors.push_back(
          eval::GeodesicErrorDegrees(modes[i], val_rows.rotations[i]));
    EXPECT_NEAR(eval::Median(errors), r.val_mederr_deg, 1e-3);
  }
  // On test rows, the fraction of truths inside the 80% credible region.
  const std::vector<eval::PosePrediction> predictions =
      PredictCacheWithHeads(heads, "heads", test, "test");
  const auto report = eval::EvaluatePredictedDistributions(
      predictions, CacheGroundTruth(test, "test"), 300);
  ASSERT_TRUE(report.has_value());
  std::printf("test: inside 50%% %.3f, 80%% %.3f, 95%% %.3f\n",
              report->mean_fraction_inside[0], report->mean_fraction_inside[1],
              report->mean_fraction_inside[2]);
  EXPECT_NEAR(report->mean_fraction_inside[1], 0.8, 0.1);
}

// A cache whose label noise has a known distribution: the features are the
// synthetic embedding of a clean rotation R_i with no feature noise (a
// deterministic function of R_i), and the stored label is R_i Q_i with Q_i
// drawn from the matrix Fisher distribution p(. | diag(s)) by a generator
// seeded with noise_seed. The label's density is then proportional to
//   exp(tr(diag(s) R_i^T R)) = exp(tr((R_i diag(s))^T R))
// (the Haar measure is invariant under R -> R_i R): a matrix Fisher
// distribution of parameter A_i = R_i diag(s), the family the head predicts.
// `clean`, when not null, receives the R_i.
features::FeatureCache LabelNoiseCache(int per_class, uint64_t sample_seed,
                                       const Eigen::Vector3d& s,
                                       uint64_t noise_seed,
                                       std::vector<Eigen::Matrix3d>* clean) {
  features::FeatureCache cache =
      Cache(per_class, sample_seed, /*noise_sigma=*/0);
  if (clean) *clean = cache.rotations;
  const so3::MatrixFisherSampler noise(Eigen::Matrix3d(s.asDiagonal()));
  util::Random generator(noise_seed);
  for (int64_t i = 0; i < cache.num_samples; ++i) {
    cache.rotations[i] = cache.rotations[i] * noise.Draw(&generator);
    const auto v = so3::RotationToViewpoint(cache.rotations[i]);
    cache.viewpoints[i] = {so3::RadToDeg(v.azimuth), so3::RadToDeg(v.elevation),
                           so3::RadToDeg(v.theta)};
  }
  return cache;
}

// Issue 16: on a cache whose label noise has a known distribution (above,
// s = (20, 20, 20): about 9 deg of spread per axis), a matrix Fisher head
// fitted with Ceres L-BFGS and calibrated on validation puts m of the test
// truths inside its credible regions of mass m: 0.80 +- 0.03 for the 80%
// region, in each category (each has its own head and its own calibration;
// the mean over categories alone can hide an over-confident head behind an
// under-confident one). With n = 4000 test rows per category the binomial
// standard error of a fraction is sqrt(m (1 - m) / n):
// sqrt(0.8 * 0.2 / 4000) = 0.0063 at 80%, so 0.03 is 4.7 standard errors.
// The 50% and 95% regions get the same number of standard errors,
// 0.03 * sqrt(m (1 - m) / (0.8 * 0.2)): 0.0375 at 50% (standard error
// 0.0079) and 0.0163 at 95% (0.0034). The levels themselves come from 1000
// draws per row (eval::kDefaultDistributionDraws). The fractions of the true
// distributions p(. | R_i diag(s)) on the same truths are printed beside
// them (the sampling noise of these draws alone).
TEST(MatrixFisherFitTest, CalibratedOnLabelNoiseOfKnownDistribution) {
  const Eigen::Vector3d s(20, 20, 20);
  const features::FeatureCache train = LabelNoiseCache(1500, 2, s, 21, nullptr);
  const features::FeatureCache val = LabelNoiseCache(500, 3, s, 22, nullptr);
  std::vector<Eigen::Matrix3d> clean;
  const features::FeatureCache test = LabelNoiseCache(4000, 4, s, 23, &clean);
  FitOptions o = SmallHead(Solver::kCeresLbfgs, RotationParam::kMatrixFisher);
  o.hidden = {64, 32};
  o.stage2_iterations = 150;
  HeadSet heads;
  const auto results = FitAllHeads(o, train, &val, &heads);
  ASSERT_EQ(results.size(), 2u);
  const std::vector<eval::PosePrediction> predictions =
      PredictCacheWithHeads(heads, "heads", test, "test");
  const std::vector<eval::PoseGroundTruth> truth =
      CacheGroundTruth(test, "test");
  const auto report = eval::EvaluatePredictedDistributions(predictions, truth);
  ASSERT_TRUE(report.has_value());
  // The distributions the labels were drawn from, on the same truths.
  std::vector<eval::DistributionSample> oracle;
  for (size_t i = 0; i < truth.size(); ++i) {
    oracle.push_back(
        {truth[i].class_id, clean[i] * s.asDiagonal(), truth[i].rotation});
  }
  const eval::DistributionReport truth_report =
      eval::EvaluateDistributions(oracle);
  for (size_t c = 0; c < results.size(); ++c) {
    const HeadFitResult& r = results[c];
    SCOPED_TRACE(r.class_name);
    const int id = data::Pascal3dClassId(r.class_name);
    ASSERT_TRUE(report->categories[id] && truth_report.categories[id]);
    const eval::CategoryDistribution& fitted = *report->categories[id];
    const eval::CategoryDistribution& exact = *truth_report.categories[id];
    ASSERT_EQ(fitted.count, 4000);
    // The predicted concentration (mean singular values of A) and the
    // modes' error against the clean rotations.
    Eigen::Vector3d mean_s = Eigen::Vector3d::Zero();
    std::vector<double> mode_errors;
    for (size_t i = 0; i < predictions.size(); ++i) {
      if (test.class_ids[i] != static_cast<int32_t>(c)) continue;
      ASSERT_TRUE(predictions[i].fisher_parameter.has_value());
      const so3::ProperSvd svd =
          so3::ComputeProperSvd(*predictions[i].fisher_parameter);
      mean_s += svd.s / fitted.count;
      mode_errors.push_back(
          eval::GeodesicErrorDegrees(so3::MatrixFisherMode(svd), clean[i]));
    }
    std::printf(
        "%s: concentration x %.4f (val NLL %.4f -> %.4f); test: mean s "
        "(%.2f, %.2f, %.2f), mode MedErr %.3f deg against the clean "
        "rotations; inside 50%% %.4f, 80%% %.4f, 95%% %.4f (true "
        "distributions %.4f, %.4f, %.4f)\n",
        r.class_name.c_str(), r.concentration_scale, r.val_nll_before,
        r.val_nll_after, mean_s(0), mean_s(1), mean_s(2),
        eval::Median(mode_errors), fitted.fraction_inside[0],
        fitted.fraction_inside[1], fitted.fraction_inside[2],
        exact.fraction_inside[0], exact.fraction_inside[1],
        exact.fraction_inside[2]);
    for (size_t m = 0; m < eval::kCredibleMasses.size(); ++m) {
      const double mass = eval::kCredibleMasses[m];
      const double tolerance = 0.03 * std::sqrt(mass * (1 - mass) / 0.16);
      EXPECT_NEAR(fitted.fraction_inside[m], mass, tolerance)
          << "the " << mass << " credible region";
    }
  }
}

// All parameters and BatchNorm buffers of two heads, bit for bit.
void ExpectSameHead(network::Network& a, network::Network& b,
                    const std::string& what) {
  const test_util::NetworkDifference d = test_util::CompareNetworks(a, b);
  ASSERT_TRUE(d.same_shape) << what;
  EXPECT_EQ(d.parameters, 0) << what << ": parameters differ";
  EXPECT_EQ(d.buffer_values, 0) << what << ": buffer " << d.first_buffer;
}

class ResumeTest : public ::testing::TestWithParam<SolverCase> {};

// The test: resuming from a checkpoint gives the same final heads as
// an uninterrupted run with the same seed. The interrupted run stops inside
// the first class (after 3 in-class checkpoints: a few epochs, or L-BFGS
// segments / LM solves); the rerun resumes there and goes on to the second.
TEST_P(ResumeTest, ResumedFitEqualsUninterruptedFit) {
  const features::FeatureCache train = Cache(150, 2);
  FitOptions o = SmallHead(GetParam().solver, GetParam().param);
  o.hidden = {32, 16};
  o.stage1_epochs = 3;
  o.stage2_epochs = 4;
  o.stage1_iterations = 20;
  o.stage2_iterations = 40;
  o.lm_lbfgs_iterations = 20;
  o.lm_rounds = 2;
  o.lbfgs_segment_iterations = 10;
  const std::string name =
      std::string(SolverName(GetParam().solver)) +
      (GetParam().param == RotationParam::kAxisAngle ? "_aa" : "_q");

  const test_util::ScopedTempDir dir("head_fitter_" + name,
                                     test_util::BuildTestTmp());
  FitOptions straight = o;
  straight.checkpoint_dir = dir.File("straight");
  HeadSet expected;
  FitAllHeads(straight, train, nullptr, &expected);

  FitOptions interrupted = o;
  interrupted.checkpoint_dir = dir.File("resumed");
  interrupted.interrupt_after_checkpoints = 3;
  HeadSet partial;
  EXPECT_THROW(FitAllHeads(interrupted, train, nullptr, &partial),
               FitInterrupted);
  const std::string progress =
      interrupted.checkpoint_dir + "/head_car.progress.h5";
  ASSERT_TRUE(util::FileExists(progress))
      << "no in-class checkpoint was written";
  EXPECT_FALSE(util::FileExists(interrupted.checkpoint_dir + "/head_car.h5"));

  FitOptions resumed = interrupted;
  resumed.interrupt_after_checkpoints = 0;
  HeadSet actual;
  FitAllHeads(resumed, train, nullptr, &actual);
  EXPECT_FALSE(util::FileExists(progress))
      << "the finished head supersedes the progress file";
  ASSERT_EQ(actual.heads.size(), expected.heads.size());
  for (size_t c = 0; c < expected.heads.size(); ++c) {
    ASSERT_TRUE(expected.heads[c] && actual.heads[c]);
    ExpectSameHead(*expected.heads[c], *actual.heads[c],
                   name + " " + expected.class_names[c]);
  }
}

// A checkpoint from other settings (here another learning rate) is not
// resumed: the run starts afresh and matches a fresh run.
// A class whose rows are consecutive in the cache is used in place (no
// copy of its features); interleaved classes are gathered into a copy. Both
// give the class's rows in cache order.
TEST(GatherClassTest, ConsecutiveRowsInPlaceOthersCopied) {
  features::SyntheticCacheOptions o;
  o.class_names = {"car", "chair"};
  o.samples_per_class = 5;
  o.feature_dim = 3;
  const features::FeatureCache grouped = features::MakeSyntheticCache(o);
  features::FeatureCache interleaved = grouped;  // rows 0,5,1,6,...
  for (int64_t i = 0; i < grouped.num_samples; ++i) {
    const int64_t from = (i % 2) * 5 + i / 2;
    std::copy_n(grouped.feature_row(from), 3,
                interleaved.features.data() + i * 3);
    interleaved.class_ids[i] = grouped.class_ids[from];
    interleaved.rotations[i] = grouped.rotations[from];
  }
  for (int32_t c = 0; c < 2; ++c) {
    const ClassData in_place = GatherClass(grouped, c);
    EXPECT_TRUE(in_place.features.empty());
    EXPECT_EQ(in_place.data.features, grouped.feature_row(c * 5));
    const ClassData copied = GatherClass(interleaved, c);
    ASSERT_EQ(copied.features.size(), 15u);
    EXPECT_EQ(copied.data.features, copied.features.data());
    ASSERT_EQ(in_place.data.num_samples, 5);
    ASSERT_EQ(copied.data.num_samples, 5);
    for (int k = 0; k < 15; ++k) {
      EXPECT_EQ(in_place.data.features[k], copied.data.features[k]);
    }
    for (int k = 0; k < 5; ++k) {
      EXPECT_EQ(in_place.rotations[k], copied.rotations[k]);
    }
  }
}

// The held-out split keeps every object's rows on one side: a cache with
// several rows per source object (as pose jittering and flips make), split
// for every class, holds each source on exactly one side, holds out about
// the requested fraction of the objects, and depends on the seed.
TEST(HoldoutSplitTest, NeverSeparatesTheRowsOfOneSourceObject) {
  features::SyntheticCacheOptions o;
  o.class_names = {"car", "chair"};
  o.samples_per_class = 252;
  o.feature_dim = 4;
  features::FeatureCache cache = features::MakeSyntheticCache(o);
  // Six rows per object (42 objects per class, numbered across classes),
  // rows of one object not all adjacent: every third row of a block of 18
  // belongs together.
  for (int64_t i = 0; i < cache.num_samples; ++i) {
    const int64_t block = i / 18, within = i % 18;
    cache.source_index[i] = static_cast<int32_t>(block * 3 + within % 3);
  }
  for (int32_t c = 0; c < 2; ++c) {
    const HoldoutSplit split = SplitBySource(cache, c, 0.2, 1);
    std::set<int32_t> train_sources, held_sources;
    for (int64_t row : split.train_rows) {
      EXPECT_EQ(cache.class_ids[row], c);
      train_sources.insert(cache.source_index[row]);
    }
    for (int64_t row : split.holdout_rows) {
      EXPECT_EQ(cache.class_ids[row], c);
      held_sources.insert(cache.source_index[row]);
    }
    for (int32_t s : held_sources) EXPECT_EQ(train_sources.count(s), 0u) << s;
    EXPECT_EQ(split.train_rows.size() + split.holdout_rows.size(), 252u);
    EXPECT_EQ(held_sources.size(), 8u);  // round(0.2 x 42 objects)
    EXPECT_EQ(split.holdout_rows.size(), 48u);
    EXPECT_TRUE(
        std::is_sorted(split.train_rows.begin(), split.train_rows.end()));
    EXPECT_NE(SplitBySource(cache, c, 0.2, 2).holdout_rows, split.holdout_rows);
  }
  // One object cannot be split; two always keep one for training.
  features::FeatureCache one = cache;
  std::fill(one.source_index.begin(), one.source_index.end(), 5);
  EXPECT_TRUE(SplitBySource(one, 0, 0.5, 1).holdout_rows.empty());
  EXPECT_EQ(SplitBySource(one, 0, 0.5, 1).train_rows.size(), 252u);
}

// Best-iterate selection: the kept head is the one of the logged row with
// the best validation MedErr (its parameters, scored the same way), and the
// log's final "selected:" row names it. The validation features come from
// another embedding, so their error wanders as training goes on and the
// best iterate is an early one, not the last; without selection the last
// one is kept.
TEST(SelectionTest, KeepsTheParametersOfTheLoggedBestIteration) {
  const features::FeatureCache train = Cache(40, 2);
  features::SyntheticCacheOptions other;
  other.class_names = {"car", "chair"};
  other.samples_per_class = 100;
  other.feature_dim = 64;
  other.hidden_dim = 32;
  other.embedding_seed = 12;
  other.sample_seed = 3;
  const features::FeatureCache val = features::MakeSyntheticCache(other);
  for (Solver solver : {Solver::kCeresLbfgs, Solver::kAdam}) {
    FitOptions o = SmallHead(solver, RotationParam::kAxisAngle);
    o.hidden = {64};
    o.stage1_iterations = 20;
    o.stage2_iterations = 150;
    o.stage1_epochs = 5;
    o.stage2_epochs = 60;
    o.batch_size = 8;
    o.learning_rate = 1e-2;  // Adam: big steps, a wandering validation error
    o.schedule = "constant";
    o.log_every = 1;
    o.patience = 0;  // the whole path, to compare with the last iterate
    const ClassData data = GatherClass(train, 0);
    const ClassData held = GatherClass(val, 0);
    std::vector<IterationRecord> rows;
    auto head = MakeHead(o, 64, 5);
    const HeadFitResult kept =
        FitHead(o, "car", data, &held, head.get(),
                [&](const IterationRecord& r) { rows.push_back(r); });
    ASSERT_GE(rows.size(), 3u);
    const IterationRecord selected = rows.back();
    rows.pop_back();
    const IterationRecord last = rows.back();
    const auto best = std::min_element(
        rows.begin(), rows.end(), [](const auto& a, const auto& b) {
          return a.val_mederr_deg < b.val_mederr_deg;
        });
    EXPECT_EQ(kept.selection, "best validation MedErr");
    EXPECT_EQ(kept.selected_iteration, best->iteration) << SolverName(solver);
    EXPECT_EQ(kept.selected_stage, best->stage);
    EXPECT_EQ(selected.stage, "selected:" + best->stage);
    EXPECT_EQ(selected.iteration, best->iteration);
    EXPECT_DOUBLE_EQ(kept.val_mederr_deg, best->val_mederr_deg);
    EXPECT_DOUBLE_EQ(selected.val_mederr_deg, best->val_mederr_deg);
    EXPECT_LT(best->val_mederr_deg, last.val_mederr_deg - 0.1)
        << SolverName(solver) << ": the best is not earlier than the last";
    EXPECT_LT(best->iteration, last.iteration);

    FitOptions no_selection = o;
    no_selection.select_best = false;
    auto plain = MakeHead(no_selection, 64, 5);
    std::vector<IterationRecord> plain_rows;
    const HeadFitResult final_head =
        FitHead(no_selection, "car", data, &held, plain.get(),
                [&](const IterationRecord& r) { plain_rows.push_back(r); });
    EXPECT_EQ(final_head.selection, "last iterate");
    EXPECT_EQ(plain_rows.back().stage, "selected:last");
    EXPECT_DOUBLE_EQ(final_head.val_mederr_deg, last.val_mederr_deg)
        << SolverName(solver);
  }
}

// Early stopping: with a patience, a stage ends after that many validations
// without a new best, so the fit takes fewer gradient evaluations and still
// keeps the best iterate it saw.
TEST(SelectionTest, PatienceStopsAStageEarly) {
  const features::FeatureCache train = Cache(40, 2);
  const features::FeatureCache val = Cache(100, 3);
  FitOptions o = SmallHead(Solver::kCeresLbfgs, RotationParam::kAxisAngle);
  o.hidden = {64};
  o.stage1_iterations = 20;
  o.stage2_iterations = 300;
  o.log_every = 1;
  const ClassData data = GatherClass(train, 0);
  const ClassData held = GatherClass(val, 0);
  o.patience = 0;
  auto full = MakeHead(o, 64, 5);
  const HeadFitResult all = FitHead(o, "car", data, &held, full.get(), {});
  o.patience = 5;
  auto early = MakeHead(o, 64, 5);
  std::vector<IterationRecord> rows;
  const HeadFitResult stopped =
      FitHead(o, "car", data, &held, early.get(),
              [&](const IterationRecord& r) { rows.push_back(r); });
  EXPECT_EQ(stopped.stop_reason, "early stop (patience)");
  EXPECT_LT(stopped.gradient_evaluations, all.gradient_evaluations);
  // The last five validations of stage 2 are no better than the best.
  rows.pop_back();  // the selected row
  ASSERT_GE(rows.size(), 6u);
  double best = 1e9;
  for (size_t i = 0; i + 5 < rows.size(); ++i)
    best = std::min(best, rows[i].val_mederr_deg);
  for (size_t i = rows.size() - 5; i < rows.size(); ++i)
    EXPECT_GE(rows[i].val_mederr_deg, best);
  EXPECT_LE(stopped.val_mederr_deg, best);
}

// Weight decay is one objective term for every solver: a strong one gives
// much smaller weight matrices than none, for Ceres L-BFGS, LM and Adam
// alike. (Strong, because Adam's per-coordinate step normalisation blunts a
// weak L2 term; at 0.05 Adam's norms moved within their run-to-run noise.)
TEST(RegularisationTest, WeightDecayShrinksTheWeightsOfEverySolver) {
  const features::FeatureCache train = Cache(100, 2);
  for (Solver solver : {Solver::kCeresLbfgs, Solver::kCeresLm, Solver::kAdam}) {
    FitOptions o = SmallHead(solver, RotationParam::kAxisAngle);
    o.hidden = {32};
    o.stage1_iterations = 30;
    o.stage2_iterations = 60;
    o.stage1_epochs = 5;
    o.stage2_epochs = 10;
    o.lm_lbfgs_iterations = 30;
    // Adam moves a weight by at most about the learning rate per step:
    // enough steps for the decay to act.
    o.stage2_epochs = 30;
    o.learning_rate = 1e-2;
    o.schedule = "constant";
    o.holdout_fraction = 0;
    auto weight_norm = [&](double lambda) {
      FitOptions with = o;
      with.weight_decay = lambda;
      auto head = MakeHead(with, 64, 3);
      FitHead(with, "car", GatherClass(train, 0), nullptr, head.get(), {});
      double squares = 0;
      for (const auto* p : head->parameters()) {
        if (!cost_functions::IsPenalised(*p)) continue;
        for (int64_t k = 0; k < p->value.size(); ++k)
          squares += double(p->value.data()[k]) * p->value.data()[k];
      }
      return std::sqrt(squares);
    };
    const double free = weight_norm(0.0), decayed = weight_norm(1.0);
    EXPECT_LT(decayed, 0.5 * free) << SolverName(solver);
  }
}

// --shuffle=false (the PyTorch parity check): the rows go in cache order,
// so from the same initial head the fit no longer depends on the seed
// (which otherwise draws every epoch's order); with the shuffle it does.
TEST(ShuffleTest, CacheOrderMakesTheFitIndependentOfTheSeed) {
  const features::FeatureCache train = Cache(100, 2);
  FitOptions o = SmallHead(Solver::kAdam, RotationParam::kAxisAngle);
  o.hidden = {32};
  o.stage1_epochs = 2;
  o.stage2_epochs = 2;
  o.batch_size = 32;  // 100 rows: 3 full batches and one of 4
  o.holdout_fraction = 0;
  auto fit = [&](bool shuffle, uint64_t seed) {
    FitOptions with = o;
    with.shuffle = shuffle;
    with.seed = seed;
    auto head = MakeHead(with, 64, 3);  // the same initial head every time
    FitHead(with, "car", GatherClass(train, 0), nullptr, head.get(), {});
    const auto& p = head->flat_parameters();
    return std::vector<float>(p.data(), p.data() + p.size());
  };
  EXPECT_EQ(fit(false, 1), fit(false, 2));
  EXPECT_NE(fit(true, 1), fit(true, 2));
  EXPECT_NE(fit(false, 1), fit(true, 1));
}

// A weight-decay grid keeps, per category, the candidate whose own fit has
// the best validation MedErr: the same head a single-value fit with that
// value gives.
TEST(RegularisationTest, WeightDecayGridKeepsTheBestValidatedCandidate) {
  const features::FeatureCache train = Cache(60, 2);
  const features::FeatureCache val = Cache(100, 3);
  FitOptions o = SmallHead(Solver::kCeresLbfgs, RotationParam::kAxisAngle);
  o.hidden = {32};
  o.stage1_iterations = 20;
  o.stage2_iterations = 40;
  o.log_every = 5;
  const std::vector<double> grid = {0.0, 1.0, 30.0};
  std::vector<std::vector<HeadFitResult>> single;
  std::vector<HeadSet> single_heads(grid.size());
  for (size_t k = 0; k < grid.size(); ++k) {
    FitOptions one = o;
    one.weight_decay = grid[k];
    single.push_back(FitAllHeads(one, train, &val, &single_heads[k]));
  }
  FitOptions gridded = o;
  gridded.weight_decay_candidates = grid;
  HeadSet heads;
  const auto results = FitAllHeads(gridded, train, &val, &heads);
  ASSERT_EQ(results.size(), 2u);
  std::set<double> chosen;
  for (size_t c = 0; c < results.size(); ++c) {
    size_t best = 0;
    for (size_t k = 1; k < grid.size(); ++k) {
      if (single[k][c].val_mederr_deg < single[best][c].val_mederr_deg)
        best = k;
    }
    EXPECT_EQ(results[c].weight_decay, grid[best]) << results[c].class_name;
    EXPECT_DOUBLE_EQ(results[c].val_mederr_deg, single[best][c].val_mederr_deg);
    ExpectSameHead(*heads.heads[c], *single_heads[best].heads[c],
                   results[c].class_name);
    chosen.insert(results[c].weight_decay);
  }
  // The candidates differ enough to matter: at least one is worse.
  double spread = 0;
  for (size_t c = 0; c < results.size(); ++c) {
    for (size_t k = 0; k < grid.size(); ++k) {
      spread = std::max(
          spread, single[k][c].val_mederr_deg - results[c].val_mederr_deg);
    }
  }
  EXPECT_GT(spread, 0.1);
}

TEST(ResumeSettingsTest, ProgressFromOtherSettingsIsIgnored) {
  const features::FeatureCache train = Cache(100, 2);
  FitOptions o = SmallHead(Solver::kAdam, RotationParam::kAxisAngle);
  o.hidden = {16};
  o.stage1_epochs = 2;
  o.stage2_epochs = 2;
  const test_util::ScopedTempDir dir("head_fitter_other_settings",
                                     test_util::BuildTestTmp());
  o.checkpoint_dir = dir.File("ckpt");
  o.interrupt_after_checkpoints = 1;
  HeadSet ignored;
  EXPECT_THROW(FitAllHeads(o, train, nullptr, &ignored), FitInterrupted);
  FitOptions other = o;
  other.interrupt_after_checkpoints = 0;
  other.learning_rate = 1e-3;
  HeadSet resumed;
  FitAllHeads(other, train, nullptr, &resumed);
  FitOptions fresh = other;
  fresh.checkpoint_dir = dir.File("ckpt_fresh");
  HeadSet expected;
  FitAllHeads(fresh, train, nullptr, &expected);
  for (size_t c = 0; c < expected.heads.size(); ++c) {
    ExpectSameHead(*expected.heads[c], *resumed.heads[c],
                   expected.class_names[c]);
  }
}

INSTANTIATE_TEST_SUITE_P(
    Solvers, ResumeTest,
    ::testing::Values(SolverCase{Solver::kCeresLbfgs,
                                 RotationParam::kAxisAngle},
                      SolverCase{Solver::kCeresLm, RotationParam::kQuaternion},
                      SolverCase{Solver::kAdam, RotationParam::kAxisAngle},
                      SolverCase{Solver::kSgd, RotationParam::kQuaternion},
                      SolverCase{Solver::kAdam, RotationParam::kSvd}),
    SolverCaseName);

}  // namespace
}  // namespace posereg::train
