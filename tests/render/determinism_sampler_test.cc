// Same bytes for the same seed whatever the thread count; viewpoint
// samplers and pose lists.
#include <gtest/gtest.h>
#include <unistd.h>

#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <map>
#include <sstream>

#include "src/render/dataset_generator.h"
#include "src/render/viewpoint_sampler.h"
#include "src/util/atomic_file.h"
#include "tests/fixtures/scoped_temp_dir.h"
#include "tests/fixtures/shared_pascal3d.h"

namespace posereg::render {
namespace {

namespace fs = std::filesystem;

std::map<std::string, std::string> AllFiles(const std::string& root) {
  std::map<std::string, std::string> files;
  for (const auto& e : fs::recursive_directory_iterator(root)) {
    if (!e.is_regular_file()) continue;
    std::string contents;
    EXPECT_TRUE(util::ReadFile(e.path().string(), &contents));
    files[fs::relative(e.path(), root).string()] = contents;
  }
  return files;
}

// The real VOC 2012 val poses; the tests that read them skip when they are
// absent.
std::string SharedPoseListPath() {
  return test_fixtures::SharedPascal3dFile("voc12val_easy_poses.csv");
}

RenderDatasetOptions Small(const std::string& out, int threads, uint64_t seed) {
  RenderDatasetOptions o;
  o.out_dir = out;
  o.classes = {0, 5, 6, 11};
  o.images_per_class = 3;
  o.cad_per_class = 8;
  o.seed = seed;
  o.threads = threads;
  o.show_progress = false;
  o.synth.width = o.synth.height = 96;
  o.synth.truncation_probability = 0.3;
  o.synth.occlusion_probability = 0.3;
  return o;
}

TEST(RenderDeterminism, SameBytesForAnyThreadCount) {
  const test_util::ScopedTempDir temp_dir("posereg_det");
  const std::string& base = temp_dir.path();
  RenderDatasetStats stats;
  std::string error;
  ASSERT_TRUE(RenderDataset(Small(base + "/a", 1, 5), &stats, &error)) << error;
  ASSERT_TRUE(RenderDataset(Small(base + "/b", 2, 5), &stats, &error)) << error;
  ASSERT_TRUE(RenderDataset(Small(base + "/c", 2, 6), &stats, &error)) << error;
  const auto a = AllFiles(base + "/a"), b = AllFiles(base + "/b"),
             c = AllFiles(base + "/c");
  ASSERT_GT(a.size(), 40u);
  ASSERT_EQ(a.size(), b.size());
  for (const auto& [name, bytes] : a) {
    ASSERT_TRUE(b.count(name)) << name;
    EXPECT_TRUE(bytes == b.at(name))
        << name << " differs between 1 and 2 threads";
  }
  // Another seed changes the images (CAD stays: it has its own seed).
  int differing = 0;
  for (const auto& [name, bytes] : a) {
    if (name.rfind("Images/", 0) == 0)
      differing += c.count(name) && c.at(name) != bytes;
    if (name.rfind("CAD/", 0) == 0) {
      EXPECT_EQ(c.at(name), bytes) << name;
    }
  }
  EXPECT_EQ(differing, 12);
}

// A set (<source>_<split>) is resumed, and extended, only with the settings
// its present images were rendered with (render_info.json keeps them):
// otherwise a rerun would keep the old images beside new ones.
TEST(RenderResume, ASetIsResumedOnlyWithItsOwnSettings) {
  const test_util::ScopedTempDir temp_dir("posereg_resume_settings");
  const std::string out = temp_dir.path() + "/ds";
  RenderDatasetOptions train = Small(out, 2, 5);
  train.images_per_class = 2;
  RenderDatasetStats stats;
  std::string error;
  ASSERT_TRUE(RenderDataset(train, &stats, &error)) << error;
  EXPECT_EQ(stats.rendered, 8);
  // More images with the same settings extend the set (counts are not
  // settings: image i depends on its index, not on how many there are).
  train.images_per_class = 3;
  ASSERT_TRUE(RenderDataset(train, &stats, &error)) << error;
  EXPECT_EQ(stats.skipped, 8);
  EXPECT_EQ(stats.rendered, 4);
  // Another set in the same directory has settings of its own.
  RenderDatasetOptions val = train;
  val.split = "val";
  val.seed = 9;
  ASSERT_TRUE(RenderDataset(val, &stats, &error)) << error;

  RenderDatasetOptions other = train;
  other.seed = 6;
  EXPECT_FALSE(RenderDataset(other, &stats, &error));
  EXPECT_NE(error.find("set imagenet_train was rendered with other settings "
                       "(seed = 5 there, 6 now)"),
            std::string::npos)
      << error;
  other = train;
  other.synth.noise_sigma = 0.05;
  EXPECT_FALSE(RenderDataset(other, &stats, &error));
  EXPECT_NE(error.find("noise_sigma"), std::string::npos) << error;
  other = train;
  other.backgrounds_dir = "auto";
  EXPECT_FALSE(RenderDataset(other, &stats, &error));
  EXPECT_NE(error.find("backgrounds"), std::string::npos) << error;

  // overwrite re-renders the set with the new settings, which are then its
  // own; the val set's entry is kept.
  other = train;
  other.seed = 6;
  other.overwrite = true;
  ASSERT_TRUE(RenderDataset(other, &stats, &error)) << error;
  EXPECT_EQ(stats.rendered, 12);
  other.overwrite = false;
  ASSERT_TRUE(RenderDataset(other, &stats, &error)) << error;
  EXPECT_EQ(stats.skipped, 12);
  EXPECT_FALSE(RenderDataset(train, &stats, &error));
  val.images_per_class = 4;
  ASSERT_TRUE(RenderDataset(val, &stats, &error)) << error;
  EXPECT_EQ(stats.skipped, 12);
  val.seed = 10;
  EXPECT_FALSE(RenderDataset(val, &stats, &error));
}

TEST(ViewpointSampler, RealPriorsArePascalLike) {
  util::Random rng(3);
  const int n = 4000;
  for (int c = 0; c < 12; ++c) {
    int low_elevation = 0, small_theta = 0, frontal = 0;
    for (int k = 0; k < n; ++k) {
      const PoseDegrees p = SamplePose(SamplerKind::kReal, c, &rng);
      ASSERT_GE(p.azimuth, 0);
      ASSERT_LT(p.azimuth, 360);
      ASSERT_GE(p.elevation, -90);
      ASSERT_LE(p.elevation, 90);
      low_elevation += p.elevation >= -10 && p.elevation <= 35;
      small_theta += std::abs(p.theta) <= 10;
      frontal += p.azimuth < 30 || p.azimuth > 330;
    }
    EXPECT_GT(low_elevation, 0.6 * n) << c;
    if (c != 0) {
      EXPECT_GT(small_theta, 0.95 * n) << c;
    }
    if (c == 11) {
      EXPECT_GT(frontal, 0.55 * n);  // tvmonitors are seen from the front
    }
    if (c == 3) {
      EXPECT_NEAR(frontal, n / 6.0, 0.03 * n);  // bottles: uniform azimuth
    }
  }
}

TEST(ViewpointSampler, UniformCoversWideRanges) {
  util::Random rng(4);
  int quadrant[4] = {0, 0, 0, 0};
  double min_el = 90, max_el = -90, max_theta = 0;
  for (int k = 0; k < 4000; ++k) {
    const PoseDegrees p = SamplePose(SamplerKind::kUniform, 5, &rng);
    ++quadrant[static_cast<int>(p.azimuth / 90)];
    min_el = std::min(min_el, p.elevation);
    max_el = std::max(max_el, p.elevation);
    max_theta = std::max(max_theta, std::abs(p.theta));
  }
  for (int q : quadrant) EXPECT_NEAR(q, 1000, 120);
  EXPECT_LT(min_el, -15);
  EXPECT_GT(max_el, 65);
  EXPECT_GT(max_theta, 25);
}

TEST(ViewpointSampler, PoseListFromSharedData) {
  const std::string path = SharedPoseListPath();
  if (!fs::exists(path))
    GTEST_SKIP() << "no " << path << " (set POSEREG_SHARED_DIR)";
  std::vector<PoseListEntry> entries;
  std::string error;
  ASSERT_TRUE(ReadPoseList(path, &entries, &error)) << error;
  ASSERT_EQ(entries.size(), 2108u);
  std::map<int, int> per_class;
  for (const auto& e : entries) {
    ++per_class[e.class_id];
    EXPECT_GE(e.pose.elevation, -90);
    EXPECT_LE(e.pose.elevation, 90);
    EXPECT_GT(e.pose.theta, -180);
    EXPECT_LE(e.pose.theta, 180);
  }
  const int expected[12] = {275, 118, 232, 248, 154, 308,
                            244, 21,  134, 39,  113, 222};
  for (int c = 0; c < 12; ++c) EXPECT_EQ(per_class[c], expected[c]) << c;
  // First row: aeroplane,2008_000021,1,15,359,3 -> elevation -1.
  EXPECT_EQ(entries[0].source_id, "2008_000021_1");
  EXPECT_EQ(entries[0].pose.azimuth, 15);
  EXPECT_EQ(entries[0].pose.elevation, -1);
  EXPECT_EQ(entries[0].pose.theta, 3);
  // Planning renders one job per row for the chosen classes.
  RenderDatasetOptions o;
  o.out_dir = "/nonexistent";
  o.pose_list = path;
  o.classes = {7, 9};
  o.split = "val";
  std::vector<RenderJob> jobs;
  ASSERT_TRUE(PlanRenderJobs(o, &jobs, &error)) << error;
  EXPECT_EQ(jobs.size(), 60u);
}

TEST(ViewpointSampler, SymmetricObjectsGetTheAnnotatorsCanonicalAzimuth) {
  for (double azimuth : {0.0, 37.5, 90.0, 180.0, 269.9, 359.0}) {
    const PoseDegrees rendered{azimuth, 12, -3};
    const PoseDegrees bottle = AnnotatedPose(3, rendered);
    EXPECT_EQ(bottle.azimuth, 0);
    EXPECT_EQ(bottle.elevation, 12);
    EXPECT_EQ(bottle.theta, -3);
    const PoseDegrees car = AnnotatedPose(5, rendered);
    EXPECT_EQ(car.azimuth, azimuth);
    // A table turned by half a turn looks the same: the label is the one of
    // the two azimuths in [-90, 90) (written in [0, 360)).
    const PoseDegrees table = AnnotatedPose(7, rendered);
    const double expected = azimuth >= 90 && azimuth < 270
                                ? std::fmod(azimuth + 180, 360)
                                : azimuth;
    EXPECT_NEAR(table.azimuth, expected, 1e-12) << azimuth;
    EXPECT_TRUE(table.azimuth < 90 || table.azimuth >= 270) << azimuth;
    EXPECT_EQ(table.elevation, 12);
  }
  // Sampled training poses get the label; the rendered pose still turns.
  RenderDatasetOptions o;
  o.out_dir = "/nonexistent";
  o.classes = {3, 7};
  o.images_per_class = 50;
  std::vector<RenderJob> jobs;
  std::string error;
  ASSERT_TRUE(PlanRenderJobs(o, &jobs, &error)) << error;
  int turned_bottles = 0, folded_tables = 0;
  for (const RenderJob& job : jobs) {
    if (job.class_id == 3) {
      EXPECT_EQ(job.label_pose.azimuth, 0);
      turned_bottles += job.pose.azimuth > 1;
    } else {
      EXPECT_TRUE(job.label_pose.azimuth < 90 || job.label_pose.azimuth >= 270);
      folded_tables += job.label_pose.azimuth != job.pose.azimuth;
    }
  }
  EXPECT_GT(turned_bottles, 40);
  EXPECT_GT(folded_tables, 5);
}

TEST(ViewpointSampler, CanonicalAzimuthRuleMatchesTheRealAnnotations) {
  // The rule AnnotatedPose applies is what PASCAL3D+'s annotators did: on
  // the real VOC 2012 val poses it leaves (almost) every bottle and table
  // azimuth where it is, within the spread of the annotations.
  const std::string path = SharedPoseListPath();
  if (!fs::exists(path))
    GTEST_SKIP() << "no " << path << " (set POSEREG_SHARED_DIR)";
  std::vector<PoseListEntry> entries;
  std::string error;
  ASSERT_TRUE(ReadPoseList(path, &entries, &error)) << error;
  int bottles = 0, bottles_near = 0, tables = 0, tables_kept = 0;
  for (const auto& e : entries) {
    const PoseDegrees label = AnnotatedPose(e.class_id, e.pose);
    const double difference =
        std::abs(std::remainder(label.azimuth - e.pose.azimuth, 360.0));
    if (e.class_id == 3) {
      ++bottles;
      bottles_near += difference < 30;
    } else if (e.class_id == 7) {
      ++tables;
      tables_kept += difference < 1e-9;
    }
  }
  EXPECT_EQ(bottles, 248);
  EXPECT_EQ(bottles_near, 247);  // one bottle at azimuth 256
  EXPECT_EQ(tables, 21);
  EXPECT_EQ(tables_kept, 19);  // two at 90 and 91 degrees
}

TEST(ViewpointSampler, BadPoseListNamesFileLineAndField) {
  const test_util::ScopedTempDir temp_dir("posereg_bad_poses");
  const std::string path = temp_dir.File("poses.csv");
  {
    std::ofstream out(path);
    out << "class,azimuth_deg,elevation_deg,theta_deg\ncar,10,5,0\ncar,abc,5,"
           "0\n";
  }
  std::vector<PoseListEntry> entries;
  std::string error;
  EXPECT_FALSE(ReadPoseList(path, &entries, &error));
  EXPECT_NE(error.find(path + ":3"), std::string::npos) << error;
  EXPECT_NE(error.find("azimuth_deg"), std::string::npos) << error;
  {
    std::ofstream out(path);
    out << "class,azimuth_deg,elevation_deg,theta_deg\nspaceship,10,5,0\n";
  }
  EXPECT_FALSE(ReadPoseList(path, &entries, &error));
  EXPECT_NE(error.find("spaceship"), std::string::npos) << error;
}

}  // namespace
}  // namespace posereg::render
