// The scaled-down demo end to end (render, cache, fit, fine-tune, eval) with
// the shipped default network: its error must be well below chance (random
// rotations have a median geodesic error near 126 degrees), and the Ceres
// heads must beat the constant per-category mean-rotation predictor on every
// category of the test set, and fine-tuning must not make them worse on it
// (fine-tuning keeps its best validation epoch; on this set, with the
// viewpoint-pretrained network of session 7, that is epoch 0, the heads it
// started from: 16.92 deg both. With the network before, an epoch that won
// on validation lost on test, 30.85 against 29.71 deg).
#include <gtest/gtest.h>

#include <algorithm>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <map>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "src/data/dataset.h"
#include "src/so3/distance.h"
#include "src/util/atomic_file.h"
#include "tests/cli_test_util.h"
#include "tests/fixtures/scoped_temp_dir.h"

namespace posereg::apps {
namespace {

TEST(DemoCliTest, TinyDemoBeatsChanceAndTheMeanRotationBaseline) {
  const std::string model =
      std::string(POSEREG_SOURCE_DIR) + "/data/models/vggm_small.h5";
  ASSERT_TRUE(util::FileExists(model))
      << "the default network " << model
      << " is missing (posereg pretrain, data/models/README.md)";
  const test_util::ScopedTempDir dir("demo", test_util::BuildTestTmp());
  const std::string out = dir.File("demo_tiny");
  std::string output;
  ASSERT_EQ(
      test_util::RunPosereg("demo --tiny --quiet --out=" + out, &output, 1200),
      0)
      << output;
  EXPECT_NE(output.find("posereg demo finished"), std::string::npos) << output;
  std::ifstream file(out + "/results/results.json");
  ASSERT_TRUE(file.good()) << out << "/results/results.json";
  const nlohmann::json json = nlohmann::json::parse(file);
  std::map<std::string, double> mederr;
  std::map<std::string, std::map<std::string, double>> category_mederr;
  for (const auto& run : json["runs"]) {
    const std::string name = run["name"].get<std::string>();
    mederr[name] = run["mean_med_err_deg"].get<double>();
    for (const auto& [category, metrics] : run["per_category"].items()) {
      if (metrics.is_null()) continue;  // not in the tiny set
      category_mederr[name][category] = metrics["med_err_deg"].get<double>();
    }
    std::printf("%-26s mean MedErr %.2f deg\n", name.c_str(), mederr[name]);
  }
  ASSERT_EQ(mederr.count("category mean rotation"), 1u);
  ASSERT_EQ(mederr.count("fc6 + ceres_lbfgs heads"), 1u);
  ASSERT_EQ(mederr.count("fine-tuned"), 1u);
  const double baseline = mederr["category mean rotation"];
  for (const char* run : {"fc6 + ceres_lbfgs heads", "fine-tuned"}) {
    EXPECT_LT(mederr[run], 60.0) << run << ": not well below chance (126 deg)";
    EXPECT_LT(mederr[run], baseline)
        << run << ": not better than the mean-rotation baseline";
  }
  const auto& constant = category_mederr["category mean rotation"];
  const auto& ceres = category_mederr["fc6 + ceres_lbfgs heads"];
  ASSERT_EQ(constant.size(), 3u);
  ASSERT_EQ(ceres.size(), 3u);
  for (const auto& [category, constant_mederr] : constant) {
    ASSERT_EQ(ceres.count(category), 1u) << category;
    EXPECT_LT(ceres.at(category), constant_mederr)
        << category << ": the Ceres heads lose to the constant rotation";
  }
  std::printf("fine-tuned %.2f deg against the heads it starts from %.2f\n",
              mederr["fine-tuned"], mederr["fc6 + ceres_lbfgs heads"]);
  EXPECT_LE(mederr["fine-tuned"], mederr["fc6 + ceres_lbfgs heads"])
      << "fine-tuning made the heads worse on the test set";
  EXPECT_TRUE(util::FileExists(out + "/results/medErr.png"));
  EXPECT_TRUE(util::FileExists(out + "/finetuned/model.h5"));

  // `posereg predict` on rendered test images with known poses (the first
  // kPerClass test objects of each class) with the demo's fine-tuned model:
  // the median of its geodesic errors must be within the demo's typical
  // error (1.5x its fine-tuned mean MedErr, and under 60 degrees).
  data::Dataset dataset;
  std::string error;
  ASSERT_TRUE(data::LoadDataset(out + "/data", {}, &dataset, &error)) << error;
  std::vector<data::ObjectSample> objects;
  ASSERT_TRUE(
      data::ListSamples(dataset, data::VkTestFilter(), &objects, &error))
      << error;
  constexpr int kPerClass = 8;
  std::map<int, int> taken;
  std::vector<double> errors;
  for (const data::ObjectSample& object : objects) {
    if (taken[object.class_id]++ >= kPerClass) continue;
    char box[128];
    std::snprintf(box, sizeof(box), "%.1f,%.1f,%.1f,%.1f", object.bbox[0],
                  object.bbox[1], object.bbox[2], object.bbox[3]);
    ASSERT_EQ(test_util::RunPosereg(
                  "predict --json --model=" + out + "/finetuned/model.h5" +
                      " --heads=" + out + "/finetuned/heads_refit.h5 --image=" +
                      object.image_path + " --box=" + box +
                      " --class=" + data::Pascal3dClasses()[object.class_id],
                  &output),
              0)
        << output;
    const nlohmann::json j =
        nlohmann::json::parse(output.substr(output.find('{')));
    Eigen::Matrix3d predicted;
    for (int r = 0; r < 3; ++r) {
      for (int c = 0; c < 3; ++c) predicted(r, c) = j["rotation"][r][c];
    }
    errors.push_back(so3::GeodesicDistance(predicted, object.rotation) * 180 /
                     M_PI);
  }
  ASSERT_EQ(errors.size(), 3u * kPerClass);
  std::nth_element(errors.begin(), errors.begin() + errors.size() / 2,
                   errors.end());
  const double median = errors[errors.size() / 2];
  std::printf("predict on %zu test images: median error %.2f deg\n",
              errors.size(), median);
  EXPECT_LT(median, 60.0);
  EXPECT_LT(median, 1.5 * mederr["fine-tuned"]);
}

}  // namespace
}  // namespace posereg::apps
