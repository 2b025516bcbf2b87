// `posereg pretrain` on the command line: bad flags are one clear error and
// write nothing; a tiny run stops at --max_steps and resumes to the end (the
// library's tests are in tests/train/pretrainer_test.cc).
#include <gtest/gtest.h>
#include <unistd.h>

#include <filesystem>
#include <string>

#include "src/util/atomic_file.h"
#include "tests/cli_test_util.h"
#include "tests/fixtures/scoped_temp_dir.h"
#include "tests/train/pretrain_test_architecture.h"

namespace posereg::train {
namespace {

int RunCommand(const std::string& args, std::string* output) {
  return test_util::RunPosereg(args, output, /*timeout_seconds=*/120);
}

class PretrainCliTest : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = temp_dir_.path();
    test_util::WriteTinyPretrainArchitecture(dir_, &arch_);
  }

  const test_util::ScopedTempDir temp_dir_{"pretrain_cli"};
  std::string dir_;
  std::string arch_;
};

TEST_F(PretrainCliTest, CliRejectsBadFlags) {
  struct Case {
    std::string args;
    int exit_code;
    std::string expected;
  };
  const std::string out = " --out=" + dir_ + "/cli.h5";
  const Case cases[] = {
      {"pretrain", 1, "pretrain: --out is required"},
      {"pretrain --epochs=0" + out, 1,
       "pretrain: --epochs must be >= 1, got 0"},
      {"pretrain --target=pose" + out, 1,
       "pretrain: --target: unknown value 'pose' (instance, instance_view, "
       "category, viewpoint)"},
      {"pretrain --batch_size=64 --images_per_epoch=100" + out, 1,
       "--images_per_epoch must be a positive multiple of batch_size (64)"},
      {"pretrain --optimizer=lbfgs" + out, 1,
       "--optimizer must be sgd or adam, got 'lbfgs'"},
      {"pretrain --arch=" + dir_ + "/none.json" + out, 1,
       "--arch: file '" + dir_ + "/none.json' not found"},
      {"pretrain --learning_rate=abc" + out, 1, "learning_rate"},
      // The library names the field occlusion_probability; the CLI its flag.
      {"pretrain --occlusion=2" + out, 1,
       "pretrain: --occlusion must be in [0, 1], got 2"},
      {"pretrain --solver=adam" + out, 2, "unknown flag --solver"},
  };
  for (const Case& c : cases) {
    std::string output;
    EXPECT_EQ(RunCommand(c.args, &output), c.exit_code) << c.args << "\n"
                                                        << output;
    EXPECT_NE(output.find(c.expected), std::string::npos) << c.args << "\n"
                                                          << output;
    EXPECT_FALSE(util::FileExists(dir_ + "/cli.h5"));
  }
}

TEST_F(PretrainCliTest, CliTrainsAndResumes) {
  const std::string args =
      "pretrain --arch=" + arch_ + " --out=" + dir_ +
      "/cli_run.h5 --target=category --cad_per_class=2 --render_size=48 "
      "--supersample=1 --batch_size=16 --images_per_epoch=64 --epochs=2 "
      "--val_images=24 --optimizer=adam --learning_rate=0.002 "
      "--warmup_steps=2";
  std::string output;
  ASSERT_EQ(RunCommand(args + " --max_steps=5", &output), 0) << output;
  EXPECT_NE(output.find("stopped at step 5/8"), std::string::npos) << output;
  EXPECT_NE(output.find("held-out loss"), std::string::npos) << output;
  EXPECT_FALSE(util::FileExists(dir_ + "/cli_run.h5"));
  ASSERT_EQ(RunCommand(args, &output), 0) << output;
  EXPECT_NE(output.find("resuming from"), std::string::npos) << output;
  EXPECT_NE(output.find("| 2 |"), std::string::npos) << output;
  EXPECT_NE(output.find("eta"), std::string::npos) << output;
  EXPECT_TRUE(util::FileExists(dir_ + "/cli_run.h5"));
}

}  // namespace
}  // namespace posereg::train
