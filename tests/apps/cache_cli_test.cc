// `posereg cache` and `posereg cache-merge` through the binary, on a dataset
// rendered by `posereg render` and a random-weight vggm_small: a cache
// readable by ReadFeatureCache (and h5py when present), kill -9 and Ctrl-C
// then resume with bit-identical /features, shards joined by cache-merge,
// and one-line errors that leave no cache behind.
#include <gmock/gmock.h>
#include <gtest/gtest.h>
#include <hdf5.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <sstream>
#include <string>
#include <thread>

#include "network/model_file.h"
#include "network/network.h"
#include "src/features/feature_cache.h"
#include "src/util/atomic_file.h"
#include "src/util/hdf5_file.h"
#include "tests/cli_test_util.h"
#include "tests/fixtures/random_model.h"
#include "tests/fixtures/scoped_temp_dir.h"

namespace posereg::apps {
namespace {

namespace fs = std::filesystem;
using ::testing::HasSubstr;

// The test polls the row count of a partial cache while `posereg cache`
// writes it; HDF5's file locks would refuse that. Set before any HDF5 call
// of this process (and inherited by the commands it runs).
const int kNoFileLocking = ::setenv("HDF5_USE_FILE_LOCKING", "FALSE", 1);

struct Result {
  int exit_code = -1;
  std::string out, err;
};

std::string ReadText(const std::string& path) {
  std::ifstream in(path);
  std::stringstream s;
  s << in.rdbuf();
  return s.str();
}

// Runs a shell command; stdout and stderr kept apart.
Result RunShell(const std::string& shell_command, const std::string& dir) {
  const std::string err_path = dir + "/stderr.txt";
  Result r;
  r.exit_code = posereg::test_util::RunShell(
      shell_command + " 2>'" + err_path + "'", &r.out);
  r.err = ReadText(err_path);
  return r;
}

// Runs `posereg <args>` with a timeout.
Result RunPosereg(const std::string& args, const std::string& dir) {
  return RunShell("timeout 300 '" + std::string(POSEREG_BIN) + "' " + args,
                  dir);
}

// The last line of stdout as JSON (the command's report).
nlohmann::json ReportOf(const Result& r) {
  std::string last;
  std::stringstream in(r.out);
  for (std::string line; std::getline(in, line);) {
    if (!line.empty()) last = line;
  }
  return nlohmann::json::parse(last, nullptr, false);
}

std::vector<unsigned char> RawBytes(const std::string& path,
                                    const std::string& name) {
  util::HdfFile file(path, util::HdfFile::Mode::kRead);
  hid_t d = H5Dopen2(file.id(), name.c_str(), H5P_DEFAULT);
  hid_t type = H5Dget_type(d);
  hid_t space = H5Dget_space(d);
  std::vector<unsigned char> bytes(
      static_cast<size_t>(H5Sget_simple_extent_npoints(space)) *
      H5Tget_size(type));
  if (!bytes.empty())
    H5Dread(d, type, H5S_ALL, H5S_ALL, H5P_DEFAULT, bytes.data());
  H5Sclose(space);
  H5Tclose(type);
  H5Dclose(d);
  return bytes;
}

// Rows committed in a partial cache being written, or -1 while unreadable.
int64_t CommittedRows(const std::string& partial) {
  if (!util::FileExists(partial)) return -1;
  try {
    util::HdfFile file(partial, util::HdfFile::Mode::kRead);
    return file.GetIntAttribute("/", "num_samples");
  } catch (const std::exception&) {
    return -1;
  }
}

class CacheCliTest : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    ASSERT_EQ(kNoFileLocking, 0);
    root_dir_ = new test_util::ScopedTempDir("posereg_cache_cli");
    root_ = &root_dir_->path();
    const Result r = RunPosereg(
        "render --out=" + *root_ +
            "/ds --classes=car,chair --images_per_class=6 --size=128 "
            "--image_format=png --split=train --seed=4 --quiet",
        *root_);
    ASSERT_EQ(r.exit_code, 0) << r.err;
    std::string error;
    ASSERT_TRUE(test_util::SaveRandomModel(*root_ + "/model.h5", 9, &error))
        << error;
  }
  static void TearDownTestSuite() {
    delete root_dir_;  // removes the directory
    root_dir_ = nullptr;
    root_ = nullptr;
  }
  void SetUp() override {
    if (!fs::exists(POSEREG_BIN)) GTEST_SKIP() << "no binary " << POSEREG_BIN;
    dir_ = *root_ + "/" +
           ::testing::UnitTest::GetInstance()->current_test_info()->name();
    fs::remove_all(dir_);
    fs::create_directories(dir_);
  }
  // The flags every run shares; 12 objects.
  static std::string Common() {
    return "--dataset=" + *root_ +
           "/ds --split=imagenet_train --model=" + *root_ +
           "/model.h5 --layer=fc6 --quiet";
  }
  // 18 samples per object: 216 rows, 14 batches of 16.
  static std::string Jitter() {
    return " --augment=pose_jitter --jitter=tilt=-1:1:1,azimuth=-1:1:1,flip=1 "
           "--batch_size=16";
  }

  // Starts `posereg cache <args>`, sends `signal` once the partial file has
  // at least `rows` committed rows, and returns the wait status.
  int RunAndSignal(const std::string& args, const std::string& out, int signal,
                   int64_t rows, int64_t* rows_when_signalled) {
    const pid_t pid = fork();
    if (pid == 0) {
      const std::string command = "exec '" + std::string(POSEREG_BIN) + "' " +
                                  args + " >'" + dir_ + "/child.out' 2>'" +
                                  dir_ + "/child.err'";
      execl("/bin/sh", "sh", "-c", command.c_str(),
            static_cast<char*>(nullptr));
      _exit(127);
    }
    *rows_when_signalled = -1;
    const auto deadline =
        std::chrono::steady_clock::now() + std::chrono::seconds(240);
    int status = 0;
    while (std::chrono::steady_clock::now() < deadline) {
      if (waitpid(pid, &status, WNOHANG) == pid)
        return status;  // ended by itself
      const int64_t n = CommittedRows(out + ".partial");
      if (n >= rows) {
        ::kill(pid, signal);
        *rows_when_signalled = n;
        break;
      }
      std::this_thread::sleep_for(std::chrono::milliseconds(2));
    }
    if (*rows_when_signalled < 0) ::kill(pid, SIGKILL);
    waitpid(pid, &status, 0);
    return status;
  }

  static test_util::ScopedTempDir* root_dir_;
  static const std::string* root_;  // root_dir_'s path
  std::string dir_;
};
test_util::ScopedTempDir* CacheCliTest::root_dir_ = nullptr;
const std::string* CacheCliTest::root_ = nullptr;

TEST_F(CacheCliTest, WritesAFinishedCacheReadableByTheReaderAndH5py) {
  const std::string out = dir_ + "/flip.h5";
  Result r =
      RunPosereg("cache " + Common() + " --augment=flip --out=" + out, dir_);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const nlohmann::json report = ReportOf(r);
  ASSERT_FALSE(report.is_discarded()) << r.out;
  EXPECT_EQ(report["outcome"], "complete");
  EXPECT_EQ(report["rows"], 24);
  EXPECT_EQ(report["feature_dim"], 1024);
  EXPECT_THAT(r.err,
              HasSubstr("cache: wrote " + out + ": 24 rows x 1024 features"));
  const features::FeatureCache cache = features::ReadFeatureCache(out);
  EXPECT_EQ(cache.num_samples, 24);
  EXPECT_EQ(cache.metadata.class_names.size(), 12u);
  EXPECT_FALSE(util::FileExists(out + ".partial"));

  // The same command again: already complete, nothing rewritten.
  r = RunPosereg("cache " + Common() + " --augment=flip --out=" + out, dir_);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_EQ(ReportOf(r)["outcome"], "already_complete");

  // The layout as h5py sees it (the README's promise), when h5py exists.
  if (std::system("/usr/bin/python3 -c 'import h5py' 2>/dev/null") != 0) {
    GTEST_SKIP() << "no h5py: layout checked through the C++ reader only";
  }
  const std::string script = dir_ + "/check.py";
  std::ofstream(script)
      << "import sys, h5py, numpy as np\n"
         "f = h5py.File(sys.argv[1], 'r')\n"
         "n = f['features'].shape[0]\n"
         "assert f['features'].shape == (24, 1024), f['features'].shape\n"
         "assert f['features'].dtype == np.float32\n"
         "assert f['rotations'].shape == (n, 3, 3)\n"
         "assert f['rotations'].dtype == np.float64\n"
         "assert f['viewpoints'].shape == (n, 3)\n"
         "assert f['class_ids'].dtype == np.int32\n"
         "assert f['source_index'].dtype == np.int32\n"
         "assert len(f['class_names']) == 12\n"
         "assert len(f['sample_ids']) == n\n"
         "a = dict(f.attrs)\n"
         "fmt = a['format']\n"
         "fmt = fmt.decode() if isinstance(fmt, bytes) else fmt\n"
         "assert fmt == 'posereg.features', fmt\n"
         "assert int(a['version']) == 1 and int(a['complete']) == 1\n"
         "assert int(a['input_size']) == 96\n"
         "for k in ('model', 'layer', 'augmentation'): assert k in a, k\n"
         "R = f['rotations'][:]\n"
         "assert np.abs(R @ R.transpose(0, 2, 1) - np.eye(3)).max() < 1e-9\n"
         "print('ok', n)\n";
  const Result py = RunShell("/usr/bin/python3 " + script + " " + out, dir_);
  EXPECT_EQ(py.exit_code, 0) << py.out << py.err;
  EXPECT_THAT(py.out, HasSubstr("ok 24"));
}

// A model that records its training crop (/preprocessing context_padding)
// is cropped with it unless --context_padding is given.
TEST_F(CacheCliTest, ModelsRecordedContextPaddingIsTheDefault) {
  std::string error;
  network::ModelMetadata metadata;
  auto net = network::LoadModel(*root_ + "/model.h5", &error, &metadata);
  ASSERT_TRUE(net) << error;
  metadata.preprocessing.context_padding = 0.2;
  const std::string model = dir_ + "/padded_model.h5";
  ASSERT_TRUE(network::SaveModel(model, *net, metadata, &error)) << error;
  const std::string common = "--dataset=" + *root_ +
                             "/ds --split=imagenet_train --model=" + model +
                             " --layer=fc6 --quiet";
  auto padding_of = [](const std::string& cache) {
    const nlohmann::json j =
        nlohmann::json::parse(features::ReadCacheMetadata(cache).augmentation);
    return j.at("context_padding").get<double>();
  };
  Result r = RunPosereg("cache " + common + " --out=" + dir_ + "/a.h5", dir_);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_DOUBLE_EQ(padding_of(dir_ + "/a.h5"), 0.2);
  r = RunPosereg(
      "cache " + common + " --context_padding=0 --out=" + dir_ + "/b.h5", dir_);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_DOUBLE_EQ(padding_of(dir_ + "/b.h5"), 0.0);
  // The shared model records none: 0, as before.
  r = RunPosereg("cache " + Common() + " --out=" + dir_ + "/c.h5", dir_);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_DOUBLE_EQ(padding_of(dir_ + "/c.h5"), 0.0);
}

TEST_F(CacheCliTest, KillNineThenRerunResumesToBitIdenticalFeatures) {
  const std::string reference = dir_ + "/reference.h5";
  Result r =
      RunPosereg("cache " + Common() + Jitter() + " --out=" + reference, dir_);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  ASSERT_EQ(ReportOf(r)["rows"], 216);

  const std::string out = dir_ + "/killed.h5";
  int64_t rows_at_kill = -1;
  const int status =
      RunAndSignal("cache " + Common() + Jitter() + " --out=" + out, out,
                   SIGKILL, 64, &rows_at_kill);
  ASSERT_GE(rows_at_kill, 64) << "the run ended before it could be killed: "
                              << ReadText(dir_ + "/child.err");
  ASSERT_TRUE(WIFSIGNALED(status) && WTERMSIG(status) == SIGKILL);
  EXPECT_FALSE(util::FileExists(out));
  ASSERT_TRUE(util::FileExists(out + ".partial"));

  r = RunPosereg("cache " + Common() + Jitter() + " --out=" + out, dir_);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const nlohmann::json report = ReportOf(r);
  EXPECT_EQ(report["outcome"], "complete");
  const int64_t resumed = report["resumed_rows"];
  EXPECT_GE(resumed, 64) << r.err;  // at least what was committed at the kill
  EXPECT_LT(resumed, 216);
  EXPECT_EQ(resumed % 16, 0);  // whole batches only
  EXPECT_EQ(report["rows"], 216);
  EXPECT_TRUE(RawBytes(reference, "/features") == RawBytes(out, "/features"));
  for (const char* name :
       {"/rotations", "/viewpoints", "/class_ids", "/source_index"}) {
    EXPECT_TRUE(RawBytes(reference, name) == RawBytes(out, name)) << name;
  }
  EXPECT_EQ(features::ReadFeatureCache(reference).sample_ids,
            features::ReadFeatureCache(out).sample_ids);
}

TEST_F(CacheCliTest, CtrlCKeepsAResumablePartialFile) {
  const std::string out = dir_ + "/interrupted.h5";
  int64_t rows_at_signal = -1;
  const int status =
      RunAndSignal("cache " + Common() + Jitter() + " --out=" + out, out,
                   SIGINT, 32, &rows_at_signal);
  ASSERT_GE(rows_at_signal, 32) << ReadText(dir_ + "/child.err");
  ASSERT_TRUE(WIFEXITED(status))
      << "SIGINT must be handled, not kill the process";
  EXPECT_EQ(WEXITSTATUS(status), 130);
  EXPECT_THAT(ReadText(dir_ + "/child.err"), HasSubstr("interrupted"));
  EXPECT_FALSE(util::FileExists(out));
  const int64_t kept = CommittedRows(out + ".partial");
  EXPECT_GE(kept, rows_at_signal);
  EXPECT_EQ(kept % 16, 0);

  const Result r =
      RunPosereg("cache " + Common() + Jitter() + " --out=" + out, dir_);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_EQ(ReportOf(r)["resumed_rows"], kept);
  EXPECT_EQ(features::ReadFeatureCache(out).num_samples, 216);
}

// posereg cache re-executes itself with OMP_WAIT_POLICY=passive unless the
// environment sets a policy (src/util/openmp_wait_policy.h); the arguments
// survive the exec, and the policy does not change the features.
TEST_F(CacheCliTest, RunsWithPassiveOpenMpWaitUnlessTheUserSetsOne) {
  const std::string binary = "timeout 300 '" + std::string(POSEREG_BIN) + "' ";
  const std::string passive = dir_ + "/passive.h5";
  Result r = RunShell("env -u OMP_WAIT_POLICY " + binary + "cache " + Common() +
                          " --augment=flip --out=" + passive,
                      dir_);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_EQ(ReportOf(r)["omp_wait_policy"], "passive");
  EXPECT_EQ(ReportOf(r)["rows"], 24);

  const std::string active = dir_ + "/active.h5";
  r = RunShell("env OMP_WAIT_POLICY=active " + binary + "cache " + Common() +
                   " --augment=flip --out=" + active,
               dir_);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_EQ(ReportOf(r)["omp_wait_policy"], "active");
  EXPECT_EQ(RawBytes(passive, "/features"), RawBytes(active, "/features"));
}

TEST_F(CacheCliTest, MaxBatchesStopsWithStatusThree) {
  const std::string out = dir_ + "/stopped.h5";
  Result r = RunPosereg(
      "cache " + Common() + Jitter() + " --max_batches=2 --out=" + out, dir_);
  EXPECT_EQ(r.exit_code, 3) << r.err;
  EXPECT_EQ(ReportOf(r)["outcome"], "stopped");
  EXPECT_EQ(ReportOf(r)["rows"], 32);
  EXPECT_FALSE(util::FileExists(out));
  EXPECT_TRUE(util::FileExists(out + ".partial"));
}

TEST_F(CacheCliTest, ShardsJoinedByCacheMergeEqualTheWholeRun) {
  const std::string whole = dir_ + "/whole.h5";
  Result r =
      RunPosereg("cache " + Common() + " --augment=flip --out=" + whole, dir_);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  std::string shards;
  for (int s = 0; s < 2; ++s) {
    const std::string shard = dir_ + "/shard" + std::to_string(s) + ".h5";
    r = RunPosereg("cache " + Common() +
                       " --augment=flip --num_shards=2 --shard_index=" +
                       std::to_string(s) + " --out=" + shard,
                   dir_);
    ASSERT_EQ(r.exit_code, 0) << r.err;
    EXPECT_EQ(ReportOf(r)["objects"], 6);
    shards = " " + shard + shards;  // reversed order on purpose
  }
  r = RunPosereg("cache-merge --out=" + dir_ + "/merged.h5" + shards, dir_);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_THAT(r.out, HasSubstr("\"rows\": 24"));
  const features::FeatureCache a = features::ReadFeatureCache(whole);
  const features::FeatureCache b =
      features::ReadFeatureCache(dir_ + "/merged.h5");
  EXPECT_EQ(a.sample_ids, b.sample_ids);
  EXPECT_EQ(a.source_index, b.source_index);
  ASSERT_EQ(a.features.size(), b.features.size());
  for (size_t i = 0; i < a.features.size(); ++i) {
    ASSERT_NEAR(a.features[i], b.features[i], 1e-4) << i;
  }

  // A missing shard, a file that does not exist, or an existing --out.
  r = RunPosereg(
      "cache-merge --out=" + dir_ + "/one.h5 --shards=" + dir_ + "/shard1.h5",
      dir_);
  EXPECT_EQ(r.exit_code, 1);
  EXPECT_THAT(r.err, HasSubstr("missing shard_index 0"));
  EXPECT_FALSE(util::FileExists(dir_ + "/one.h5"));
  r = RunPosereg("cache-merge --out=" + dir_ + "/x.h5 " + dir_ + "/nope.h5",
                 dir_);
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_THAT(r.err, HasSubstr("'" + dir_ + "/nope.h5'"));
  r = RunPosereg("cache-merge --out=" + dir_ + "/merged.h5" + shards, dir_);
  EXPECT_EQ(r.exit_code, 1);
  EXPECT_THAT(r.err, HasSubstr("merged.h5: exists"));
}

TEST_F(CacheCliTest, BadInputIsOneClearLineAndLeavesNoCache) {
  const std::string out = dir_ + "/bad.h5";
  struct Case {
    std::string args;
    std::string message;
  };
  // (The library test covers every error; these check that the command
  // prints them as one line and writes nothing.)
  const std::vector<Case> cases = {
      {Common() + " --layer=fc9",
       "--layer=fc9 is not a layer of network 'vggm_small' (layers: conv1"},
      {Common() + " --crop_size=128",
       "--crop_size=128 does not match the input of " + *root_ +
           "/model.h5 (96x96)"},
      {Common() + " --augment=rotate",
       "--augment: unknown value 'rotate' (none, flip, pose_jitter)"},
      {Common() + " --augment=pose_jitter --jitter=tilt=3:1:1",
       "jitter 'tilt' range 3:1:1 has min > max"},
      {Common() + " --split=pascal_val", "pascal_val"},
      {"--split=imagenet_train --model=" + *root_ + "/model.h5",
       "--dataset is required"},
  };

  for (const Case& c : cases) {
    SCOPED_TRACE(c.args);
    const Result r = RunPosereg("cache " + c.args + " --out=" + out, dir_);
    EXPECT_EQ(r.exit_code, 1);
    EXPECT_THAT(r.err, HasSubstr(c.message));
    EXPECT_EQ(std::count(r.err.begin(), r.err.end(), '\n'), 1) << r.err;
    EXPECT_FALSE(util::FileExists(out));
    EXPECT_FALSE(util::FileExists(out + ".partial"));
  }
  // stats still takes --dataset (now a shared flag).
  const Result stats = RunPosereg("stats --dataset=" + *root_ + "/ds", dir_);
  EXPECT_EQ(stats.exit_code, 0) << stats.err;
}

}  // namespace
}  // namespace posereg::apps
