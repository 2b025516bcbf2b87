// `posereg eval --detections` against an independent computation,
// tools/detection_metrics_reference.py (numpy, written from the conventions
// doc, not from the C++), on a random dataset and detection set drawn with
// a fixed seed: every AP, AVP_N, ARP_pi/6 and detected-box MedErr per
// category and their means agree to 1e-9. The draw has what the rules are
// about: difficult objects, objects without a viewpoint, one image in
// several class directories, boxes around IoU 0.5, duplicates, score ties,
// detections stored out of score order, a class without ground truth, and
// image names in three forms. Skipped, saying why, without numpy.
//
// Also `posereg synth-dets`: its boxes file on the same dataset, read back,
// deterministic for a seed.
#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <fstream>
#include <map>
#include <nlohmann/json.hpp>
#include <numeric>
#include <sstream>
#include <string>
#include <vector>

#include "src/data/pascal3d_types.h"
#include "src/eval/detections_csv.h"
#include "src/util/atomic_file.h"
#include "src/util/csv.h"
#include "src/util/random.h"
#include "tests/apps/detection_test_dataset.h"
#include "tests/cli_test_util.h"
#include "tests/fixtures/scoped_temp_dir.h"

namespace posereg {
namespace {

using ::testing::HasSubstr;

constexpr int kWidth = 320, kHeight = 240;
const char* const kClasses[] = {"car", "chair", "bus"};

struct GroundTruthObject {
  std::string image_id;
  std::string cls;
  std::array<double, 4> box;
  bool difficult = false;
  bool has_viewpoint = true;
  double azimuth = 0, elevation = 0, theta = 0;
};

std::string Number(double v) { return util::StrFormat("%.17g", v); }

class DetectionReferenceTest : public ::testing::Test {
 protected:
  // Writes the dataset and returns its objects.
  std::vector<GroundTruthObject> WriteRandomDataset(uint64_t seed) {
    util::Random random(seed);
    std::vector<GroundTruthObject> objects;
    std::vector<std::string> ids;
    for (int i = 0; i < 40; ++i) {
      const std::string id = util::StrFormat("r%03d", i);
      ids.push_back(id);
      for (const char* cls : kClasses) {
        if (!random.Bernoulli(0.6)) continue;
        std::vector<data::Object> record;
        const int n = random.Int(1, 3);
        for (int k = 0; k < n; ++k) {
          GroundTruthObject o;
          o.image_id = id;
          o.cls = cls;
          const double w = random.Uniform(20, 150), h = random.Uniform(20, 120);
          const double x1 = random.Uniform(1, kWidth - w),
                       y1 = random.Uniform(1, kHeight - h);
          o.box = {x1, y1, x1 + w - 1, y1 + h - 1};
          o.difficult = random.Bernoulli(0.15);
          o.has_viewpoint = !random.Bernoulli(0.08);
          o.azimuth = random.Uniform(0, 360);
          o.elevation = random.Uniform(-20, 50);
          o.theta = random.Uniform(-15, 15);
          record.push_back(test_util::DetectionObject(
              cls, o.box, o.azimuth, o.elevation, o.theta, o.difficult,
              o.has_viewpoint));
          objects.push_back(o);
        }
        test_util::WriteDetectionRecord(dataset_, cls, id, record, kWidth,
                                        kHeight);
        if (annotated_.empty() || annotated_.back() != id) {
          annotated_.push_back(id);
        }
      }
    }
    test_util::WriteDetectionSplit(dataset_, "val", ids);
    return objects;
  }

  // A posed-detections CSV drawn around the objects; returns its path.
  std::string WriteRandomDetections(const std::vector<GroundTruthObject>& gt,
                                    uint64_t seed) {
    util::Random random(seed);
    struct Row {
      std::string image_id, cls;
      std::array<double, 4> box;
      double score, azimuth, elevation, theta;
    };
    std::vector<Row> rows;
    auto jitter = [&](const std::array<double, 4>& b, double s) {
      const double w = b[2] - b[0] + 1, h = b[3] - b[1] + 1;
      std::array<double, 4> j = {
          b[0] + random.Normal(0, s * w), b[1] + random.Normal(0, s * h),
          b[2] + random.Normal(0, s * w), b[3] + random.Normal(0, s * h)};
      if (j[2] < j[0]) std::swap(j[0], j[2]);
      if (j[3] < j[1]) std::swap(j[1], j[3]);
      return j;
    };
    // Scores with two decimals: ties happen.
    auto score = [&] { return std::round(random.Uniform() * 100) / 100; };
    for (const GroundTruthObject& o : gt) {
      const int copies = random.Bernoulli(0.15)   ? 0
                         : random.Bernoulli(0.25) ? 2
                                                  : 1;
      for (int c = 0; c < copies; ++c) {
        Row r{o.image_id,
              o.cls,
              jitter(o.box, 0.12),
              score(),
              std::fmod(o.azimuth + random.Normal(0, 25) + 360, 360),
              o.elevation + random.Normal(0, 8),
              o.theta + random.Normal(0, 8)};
        // Now and then the same box with another class.
        if (random.Bernoulli(0.05)) r.cls = "chair";
        rows.push_back(r);
      }
    }
    const char* const kAll[] = {"car", "chair", "bus", "sofa"};
    for (const std::string& id : annotated_) {
      for (int f = random.Int(0, 2); f > 0; --f) {
        const double w = random.Uniform(10, 100), h = random.Uniform(10, 80);
        const double x1 = random.Uniform(1, kWidth - w),
                     y1 = random.Uniform(1, kHeight - h);
        rows.push_back({id,
                        kAll[random.Int(4)],
                        {x1, y1, x1 + w - 1, y1 + h - 1},
                        score(),
                        random.Uniform(0, 360),
                        random.Uniform(-30, 60),
                        random.Uniform(-20, 20)});
      }
    }
    // File order unrelated to score order.
    for (size_t i = rows.size(); i > 1; --i) {
      std::swap(rows[i - 1], rows[random.Int(static_cast<int>(i))]);
    }
    std::ostringstream csv;
    csv << "image,class,score,x1,y1,x2,y2,azimuth,elevation,theta\n";
    for (const Row& r : rows) {
      const int form = random.Int(3);
      const std::string image =
          form == 0   ? "Images/" + r.cls + "_pascal/" + r.image_id + ".jpg"
          : form == 1 ? r.image_id + ".jpg"
                      : r.image_id;
      csv << image << "," << r.cls << "," << Number(r.score);
      for (double v : r.box) csv << "," << Number(v);
      csv << "," << Number(r.azimuth) << "," << Number(r.elevation) << ","
          << Number(r.theta) << "\n";
    }
    const std::string path = dir_.path() + "/dets.csv";
    std::ofstream(path) << csv.str();
    return path;
  }

  std::string WriteGroundTruthCsv(const std::vector<GroundTruthObject>& gt) {
    std::ostringstream csv;
    csv << "image_id,class,x1,y1,x2,y2,difficult,has_viewpoint,azimuth,"
           "elevation,theta\n";
    for (const GroundTruthObject& o : gt) {
      csv << o.image_id << "," << o.cls;
      for (double v : o.box) csv << "," << Number(v);
      csv << "," << o.difficult << "," << o.has_viewpoint << ","
          << Number(o.azimuth) << "," << Number(o.elevation) << ","
          << Number(o.theta) << "\n";
    }
    const std::string path = dir_.path() + "/gt.csv";
    std::ofstream(path) << csv.str();
    return path;
  }

  const test_util::ScopedTempDir dir_{"posereg_detection_reference"};
  const std::string dataset_ = dir_.path() + "/ds";
  // Image ids with at least one record (the others are in the split list
  // only, which the reader ignores).
  std::vector<std::string> annotated_;
};

TEST_F(DetectionReferenceTest, EvalAgreesWithTheNumpyReference) {
  if (std::system("/usr/bin/python3 -c 'import numpy' 2>/dev/null") != 0) {
    GTEST_SKIP() << "/usr/bin/python3 with numpy not found: the independent "
                    "reference (tools/detection_metrics_reference.py) cannot "
                    "run";
  }
  const std::vector<GroundTruthObject> gt = WriteRandomDataset(20240611);
  const std::string dets = WriteRandomDetections(gt, 77);
  const std::string gt_csv = WriteGroundTruthCsv(gt);
  const std::string out = dir_.path() + "/out";
  std::string output;
  ASSERT_EQ(test_util::RunPosereg("eval --detections=" + dets +
                                      " --dataset=" + dataset_ +
                                      " --split=pascal_val --out=" + out,
                                  &output),
            0)
      << output;
  ASSERT_EQ(test_util::RunShell(
                "/usr/bin/python3 " + std::string(POSEREG_SOURCE_DIR) +
                    "/tools/detection_metrics_reference.py --ground_truth=" +
                    gt_csv + " --detections=" + dets,
                &output),
            0)
      << output;
  const nlohmann::json ref = nlohmann::json::parse(output, nullptr, false);
  ASSERT_FALSE(ref.is_discarded()) << output;
  std::string text;
  ASSERT_TRUE(util::ReadFile(out + "/results.json", &text));
  const nlohmann::json run = nlohmann::json::parse(text)["runs"][0];

  const char* const kMetrics[] = {"ap",    "avp4",    "avp8",       "avp16",
                                  "avp24", "arp_pi6", "med_err_deg"};
  int categories = 0, no_detection = 0, difficult = 0, without_view = 0;
  for (const char* cls : data::Pascal3dClasses()) {
    const nlohmann::json& r = ref["per_category"][cls];
    const nlohmann::json& c = run["per_category"][cls];
    ASSERT_EQ(r.is_null(), c.is_null()) << cls;
    if (r.is_null()) continue;
    ++categories;
    for (const char* m : kMetrics) {
      ASSERT_EQ(r[m].is_null(), c[m].is_null()) << cls << " " << m;
      if (r[m].is_null()) continue;
      EXPECT_NEAR(c[m].get<double>(), r[m].get<double>(), 1e-9)
          << cls << " " << m;
    }
    for (const char* k :
         {"num_ground_truth", "num_detections", "num_true_positives",
          "num_errors", "num_no_detection"}) {
      EXPECT_EQ(c[k].get<int>(), r[k].get<int>()) << cls << " " << k;
    }
    no_detection += c["num_no_detection"].get<int>();
    difficult += c["num_difficult"].get<int>();
    without_view += c["num_without_viewpoint"].get<int>();
    // Not a degenerate draw: the metrics are neither 0 nor 1.
    EXPECT_GT(c["ap"].get<double>(), 0.2) << cls;
    EXPECT_LT(c["ap"].get<double>(), 0.95) << cls;
    EXPECT_GT(c["arp_pi6"].get<double>(), 0.02) << cls;
    EXPECT_LT(c["arp_pi6"].get<double>(), c["ap"].get<double>()) << cls;
  }
  EXPECT_EQ(categories, 3);
  EXPECT_GT(no_detection, 0);
  EXPECT_GT(difficult, 0);
  EXPECT_GT(without_view, 0);
  EXPECT_GT(run["num_unevaluated_detections"].get<int>(), 0);  // sofas
  for (const char* m : kMetrics) {
    EXPECT_NEAR(run["mean_" + std::string(m)].get<double>(),
                ref["mean"][m].get<double>(), 1e-9)
        << m;
  }
}

TEST_F(DetectionReferenceTest, SynthDetsWritesABoxesFileForTheSplit) {
  const std::vector<GroundTruthObject> gt = WriteRandomDataset(5);
  const std::string a = dir_.path() + "/a.csv", b = dir_.path() + "/b.csv",
                    c = dir_.path() + "/c.csv";
  const std::string common =
      "synth-dets --dataset=" + dataset_ + " --split=pascal_val --seed=";
  std::string output;
  ASSERT_EQ(test_util::RunPosereg(common + "3 --out=" + a, &output), 0)
      << output;
  EXPECT_THAT(output, HasSubstr("synth-dets: "));
  EXPECT_THAT(output,
              HasSubstr("objects in " + std::to_string(annotated_.size()) +
                        " images of split pascal_val"));
  ASSERT_EQ(test_util::RunPosereg(common + "3 --out=" + b, &output), 0)
      << output;
  ASSERT_EQ(test_util::RunPosereg(common + "4 --out=" + c, &output), 0)
      << output;
  std::string ta, tb, tc;
  ASSERT_TRUE(util::ReadFile(a, &ta));
  ASSERT_TRUE(util::ReadFile(b, &tb));
  ASSERT_TRUE(util::ReadFile(c, &tc));
  EXPECT_EQ(ta, tb);
  EXPECT_NE(ta, tc);
  std::vector<eval::DetectionRow> rows;
  std::string error;
  ASSERT_TRUE(
      eval::ReadDetectionsCsv(a, eval::DetectionCsvKind::kBoxes, &rows, &error))
      << error;
  // Every image column names the record's image file under the dataset
  // (what predict --image_dir=DIR opens), inside the 320 x 240 image.
  for (const eval::DetectionRow& row : rows) {
    EXPECT_THAT(row.image,
                testing::MatchesRegex("Images/(car|chair|bus)_pascal/r[0-9]+"
                                      "\\.jpg"));
    EXPECT_GE(row.detection.box.x1, 1);
    EXPECT_LE(row.detection.box.x2, kWidth);
  }
  // Without noise: one exact box per object.
  ASSERT_EQ(test_util::RunPosereg(common +
                                      "3 --miss_rate=0 --box_jitter=0 "
                                      "--duplicate_rate=0 "
                                      "--false_positives_per_image=0 --out=" +
                                      a,
                                  &output),
            0)
      << output;
  ASSERT_TRUE(
      eval::ReadDetectionsCsv(a, eval::DetectionCsvKind::kBoxes, &rows, &error))
      << error;
  ASSERT_EQ(rows.size(), gt.size());
  int exact = 0;
  for (const eval::DetectionRow& row : rows) {
    for (const GroundTruthObject& o : gt) {
      if (o.image_id == row.detection.image_id &&
          o.box[0] == row.detection.box.x1 &&
          o.box[3] == row.detection.box.y2) {
        ++exact;
        break;
      }
    }
  }
  EXPECT_EQ(exact, static_cast<int>(gt.size()));
  // Bad options: one line naming the flag.
  EXPECT_EQ(
      test_util::RunPosereg(common + "3 --miss_rate=2 --out=" + a, &output), 1);
  EXPECT_THAT(output, HasSubstr("--miss_rate must be in [0, 1], got 2"));
  EXPECT_EQ(test_util::RunPosereg(
                "synth-dets --dataset=" + dataset_ + " --split=nope --out=" + a,
                &output),
            1);
  EXPECT_THAT(output, HasSubstr("unknown split 'nope'"));
}

}  // namespace
}  // namespace posereg
