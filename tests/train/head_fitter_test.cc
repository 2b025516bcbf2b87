#include "src/train/head_fitter.h"

#include <gtest/gtest.h>
#include <unistd.h>

#include <algorithm>
#include <cstdio>
#include <cstdlib>
#include <string>

#include "src/features/synthetic_cache.h"
#include "src/util/atomic_file.h"

namespace posereg::train {
namespace {

using cost_functions::RotationParam;

features::FeatureCache Cache(int per_class, uint64_t sample_seed) {
  features::SyntheticCacheOptions o;
  o.class_names = {"car", "chair"};
  o.samples_per_class = per_class;
  o.feature_dim = 64;
  o.hidden_dim = 32;
  o.noise_sigma = 0.01;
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

class EverySolverTest : public ::testing::TestWithParam<SolverCase> {};

// The acceptance test: on features that are a fixed random nonlinear
// embedding of the rotation plus noise, every solver reaches a held-out
// MedErr under 3 degrees, for both representations.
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
        SolverCase{Solver::kSgd, RotationParam::kQuaternion}),
    [](const auto& info) {
      return std::string(SolverName(info.param.solver)) +
             (info.param.param == RotationParam::kAxisAngle ? "_axis_angle"
                                                            : "_quaternion");
    });

// All parameters and BatchNorm buffers of two heads, bit for bit.
void ExpectSameHead(network::Network& a, network::Network& b,
                    const std::string& what) {
  ASSERT_EQ(a.num_parameters(), b.num_parameters()) << what;
  int64_t differing = 0;
  for (int64_t k = 0; k < a.num_parameters(); ++k) {
    differing += a.flat_parameters().data()[k] != b.flat_parameters().data()[k];
  }
  EXPECT_EQ(differing, 0) << what << ": parameters differ";
  ASSERT_EQ(a.buffers().size(), b.buffers().size());
  for (size_t i = 0; i < a.buffers().size(); ++i) {
    const auto& x = a.buffers()[i]->value;
    const auto& y = b.buffers()[i]->value;
    ASSERT_EQ(x.size(), y.size());
    for (int64_t k = 0; k < x.size(); ++k) {
      ASSERT_EQ(x.data()[k], y.data()[k])
          << what << ": buffer " << a.buffers()[i]->name;
    }
  }
}

std::string FreshDir(const std::string& name) {
  const std::string dir =
      std::string(POSEREG_BINARY_DIR) + "/test_tmp/head_fitter_" + name;
  std::system(("rm -rf '" + dir + "'").c_str());
  return dir;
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

  FitOptions straight = o;
  straight.checkpoint_dir = FreshDir(name + "_straight");
  HeadSet expected;
  FitAllHeads(straight, train, nullptr, &expected);

  FitOptions interrupted = o;
  interrupted.checkpoint_dir = FreshDir(name + "_resumed");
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

TEST(ResumeSettingsTest, ProgressFromOtherSettingsIsIgnored) {
  const features::FeatureCache train = Cache(100, 2);
  FitOptions o = SmallHead(Solver::kAdam, RotationParam::kAxisAngle);
  o.hidden = {16};
  o.stage1_epochs = 2;
  o.stage2_epochs = 2;
  o.checkpoint_dir = FreshDir("other_settings");
  o.interrupt_after_checkpoints = 1;
  HeadSet ignored;
  EXPECT_THROW(FitAllHeads(o, train, nullptr, &ignored), FitInterrupted);
  FitOptions other = o;
  other.interrupt_after_checkpoints = 0;
  other.learning_rate = 1e-3;
  HeadSet resumed;
  FitAllHeads(other, train, nullptr, &resumed);
  FitOptions fresh = other;
  fresh.checkpoint_dir = FreshDir("other_settings_fresh");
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
                      SolverCase{Solver::kSgd, RotationParam::kQuaternion}),
    [](const auto& info) {
      return std::string(SolverName(info.param.solver)) +
             (info.param.param == RotationParam::kAxisAngle ? "_axis_angle"
                                                            : "_quaternion");
    });

}  // namespace
}  // namespace posereg::train
