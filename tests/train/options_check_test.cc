// The Check() of src/train's options names the offending field by its name
// in the struct (the command line maps it to its flag, apps/flags.h), never
// a flag.
#include <gtest/gtest.h>

#include <string>

#include "src/train/finetuner.h"
#include "src/train/head_fitter.h"
#include "src/util/option_error.h"

namespace posereg::train {
namespace {

TEST(FitOptionsCheckTest, NamesTheField) {
  EXPECT_TRUE(FitOptions().Check().ok());
  FitOptions o;
  o.batch_size = 1;
  util::OptionError error = o.Check();
  EXPECT_EQ(error.field, "batch_size");
  EXPECT_EQ(error.Message(),
            "batch_size must be at least 2 (BatchNorm), got 1");
  o = FitOptions();
  o.line_search_direction = "newton";
  error = o.Check();
  EXPECT_EQ(error.field, "line_search_direction");
  EXPECT_EQ(error.Message(),
            "line_search_direction: unknown direction 'newton' (lbfgs, bfgs, "
            "ncg, steepest)");
  o = FitOptions();
  o.solver = Solver::kCeresLm;
  o.hidden.clear();
  EXPECT_EQ(o.Check().Message(),
            "hidden: solver ceres_lm needs at least one hidden layer");
  o = FitOptions();
  o.stage1 = o.stage2 = false;
  error = o.Check();
  EXPECT_EQ(error.field, "");  // no single field is at fault
  EXPECT_EQ(error.Message(), "both stages are disabled: nothing to train");
}

TEST(FinetuneOptionsCheckTest, NamesTheField) {
  FinetuneOptions o;
  o.dataset = "d";
  o.model = "m.h5";
  o.heads = "h.h5";
  o.out_dir = "out";
  EXPECT_TRUE(o.Check().ok()) << o.Check().Message();
  FinetuneOptions bad = o;
  bad.epochs = 0;
  EXPECT_EQ(bad.Check().Message(), "epochs must be >= 1, got 0");
  bad = o;
  bad.out_dir.clear();
  EXPECT_EQ(bad.Check().field, "out_dir");
  bad = o;
  bad.max_epochs_this_run = -1;
  EXPECT_EQ(bad.Check().Message(), "max_epochs_this_run must be >= 0");
  bad = o;
  bad.schedule = "cosine";
  EXPECT_EQ(bad.Check().field, "schedule");
}

}  // namespace
}  // namespace posereg::train
