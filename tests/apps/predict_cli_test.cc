// `posereg predict` end to end through the binary: `posereg render` a tiny
// dataset, `posereg cache` it with a random vggm_small, `posereg fit` heads,
// then predict on the images and boxes of the rendered objects:
// - the printed rotation equals PredictRotations on the cached feature of
//   the same object (to 1e-4), in JSON and in text;
// - --tta=flip prints the geodesic midpoint of the heads' predictions on the
//   cached sample and on its cached mirror sample (mapped back);
// - the printed azimuth, elevation, theta map back to the printed matrix;
// - --cache applies the cache's crop settings (and flags do the same);
// - --draw puts the axes where the printed rotation says, and the CAD
//   wireframe inside the box;
// - bad input: one line naming the problem, exit status 1;
// - --detections: every row's pose equals single-object predict on the same
//   image and box (with and without --tta=flip), in the file's order, a box
//   partly outside cropped as single predict crops it; its bad input.
#include <gmock/gmock.h>
#include <gtest/gtest.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <map>
#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <sstream>
#include <string>

#include "network/model_file.h"
#include "network/network.h"
#include "src/data/dataset.h"
#include "src/eval/detections_csv.h"
#include "src/features/feature_cache.h"
#include "src/so3/distance.h"
#include "src/so3/pascal3d_camera.h"
#include "src/so3/rotation.h"
#include "src/train/flip_tta.h"
#include "src/train/head_fitter.h"
#include "src/util/atomic_file.h"
#include "src/util/csv.h"
#include "tests/cli_test_util.h"
#include "tests/fixtures/cache_keys.h"
#include "tests/fixtures/random_model.h"
#include "tests/fixtures/scoped_temp_dir.h"

namespace posereg::apps {
namespace {

namespace fs = std::filesystem;
using ::testing::HasSubstr;

int RunCommand(const std::string& args, std::string* output) {
  return test_util::RunPosereg(args, output);
}

Eigen::Matrix3d MatrixFromJson(const nlohmann::json& j) {
  Eigen::Matrix3d m;
  for (int r = 0; r < 3; ++r) {
    for (int c = 0; c < 3; ++c) m(r, c) = j.at(r).at(c).get<double>();
  }
  return m;
}

using test_util::CacheRowKey;
using test_util::MaxAbsDifference;
using test_util::ObjectKey;

std::string BoxFlag(const std::array<double, 4>& b) {
  std::ostringstream s;
  s.precision(17);
  s << "--box=" << b[0] << "," << b[1] << "," << b[2] << "," << b[3];
  return s.str();
}

class PredictCliTest : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    if (!fs::exists(POSEREG_BIN)) return;
    root_dir_ = new test_util::ScopedTempDir("posereg_predict_cli");
    root_ = &root_dir_->path();
    std::string out;
    ASSERT_EQ(
        RunCommand("render --out=" + Dir("ds") +
                       " --classes=car,chair --images_per_class=2 --size=120 "
                       "--split=train --seed=5 --cad_per_class=2 "
                       "--image_format=png --quiet",
                   &out),
        0)
        << out;
    std::string error;
    ASSERT_TRUE(test_util::SaveRandomModel(Dir("model.h5"), 7, &error))
        << error;
    ASSERT_TRUE(test_util::SaveRandomModel(Dir("other_model.h5"), 8, &error))
        << error;
    const std::string cache =
        "cache --dataset=" + Dir("ds") +
        " --split=imagenet_train --model=" + Dir("model.h5") +
        " --quiet --threads=2 ";
    ASSERT_EQ(
        RunCommand(cache + "--augment=flip --out=" + Dir("flip.h5"), &out), 0)
        << out;
    ASSERT_EQ(
        RunCommand(
            cache +
                "--context_padding=0.15 --resize=keep_aspect_context --out=" +
                Dir("context.h5"),
            &out),
        0)
        << out;
    // Heads trained by posereg fit (random output layer so that objects get
    // clearly different rotations).
    ASSERT_EQ(RunCommand("fit --cache=" + Dir("flip.h5") +
                             " --hidden=16 --solver=adam --stage1_epochs=2 "
                             "--stage2_epochs=2 "
                             "--batch_size=4 --init_from_mean=false --out=" +
                             Dir("heads.h5"),
                         &out),
              0)
        << out;
  }
  static void TearDownTestSuite() {
    delete root_dir_;  // removes the directory
    root_dir_ = nullptr;
    root_ = nullptr;
  }
  void SetUp() override {
    if (!fs::exists(POSEREG_BIN)) GTEST_SKIP() << "no binary " << POSEREG_BIN;
  }

  static std::string Dir(const std::string& name) {
    return *root_ + "/" + name;
  }

  static std::map<std::string, data::ObjectSample> Objects() {
    data::Dataset d;
    std::string error;
    EXPECT_TRUE(
        data::LoadDataset(Dir("ds"), data::DatasetOptions(), &d, &error))
        << error;
    data::SampleFilter filter;
    filter.splits = {"imagenet_train"};
    std::vector<data::ObjectSample> list;
    EXPECT_TRUE(data::ListSamples(d, filter, &list, &error)) << error;
    // Image ids repeat across classes (car/train_000000, chair/train_000000).
    std::map<std::string, data::ObjectSample> by_id;
    for (const auto& o : list) by_id[ObjectKey(o.class_id, o.sample_id)] = o;
    return by_id;
  }

  static std::string PredictArgs(const data::ObjectSample& object,
                                 const std::string& heads = "") {
    return "predict --model=" + Dir("model.h5") +
           " --heads=" + (heads.empty() ? Dir("heads.h5") : heads) +
           " --image=" + object.image_path + " " + BoxFlag(object.bbox) +
           " --class=" + data::Pascal3dClasses()[object.class_id];
  }

  static nlohmann::json PredictJson(const std::string& args) {
    std::string out;
    EXPECT_EQ(RunCommand(args + " --json", &out), 0) << out;
    const nlohmann::json j = nlohmann::json::parse(out, nullptr, false);
    EXPECT_FALSE(j.is_discarded()) << out;
    return j;
  }

  // Heads' rotation on a cached row, through the library.
  static Eigen::Matrix3d Cached(train::HeadSet& heads,
                                const features::FeatureCache& cache,
                                int64_t row) {
    const std::string& cls = cache.metadata.class_names[cache.class_ids[row]];
    for (size_t c = 0; c < heads.class_names.size(); ++c) {
      if (heads.class_names[c] == cls && heads.heads[c]) {
        return train::PredictRotations(heads.heads[c].get(),
                                       heads.representation,
                                       cache.feature_row(row), 1)[0];
      }
    }
    ADD_FAILURE() << "no head for " << cls;
    return Eigen::Matrix3d::Identity();
  }

  static std::map<std::string, int64_t> Rows(
      const features::FeatureCache& cache) {
    std::map<std::string, int64_t> rows;
    for (int64_t i = 0; i < cache.num_samples; ++i)
      rows[CacheRowKey(cache, i)] = i;
    return rows;
  }

  static test_util::ScopedTempDir* root_dir_;
  static const std::string* root_;  // root_dir_'s path
};
test_util::ScopedTempDir* PredictCliTest::root_dir_ = nullptr;
const std::string* PredictCliTest::root_ = nullptr;

TEST_F(PredictCliTest, PrintedRotationEqualsHeadOnCachedFeature) {
  train::HeadSet heads = train::LoadHeads(Dir("heads.h5"));
  const features::FeatureCache cache =
      features::ReadFeatureCache(Dir("flip.h5"));
  const auto rows = Rows(cache);
  std::vector<Eigen::Matrix3d> printed;
  for (const auto& [id, object] : Objects()) {
    ASSERT_TRUE(rows.count(id)) << id;
    const nlohmann::json j = PredictJson(PredictArgs(object));
    const Eigen::Matrix3d R = MatrixFromJson(j["rotation"]);
    EXPECT_LT(MaxAbsDifference(R, Cached(heads, cache, rows.at(id))), 1e-4)
        << id;
    EXPECT_EQ(j["tta"], "none");
    // azimuth, elevation, theta (degrees) map back to the printed matrix.
    const Eigen::Matrix3d rebuilt =
        so3::ViewpointToRotation(so3::DegToRad(j["azimuth"].get<double>()),
                                 so3::DegToRad(j["elevation"].get<double>()),
                                 so3::DegToRad(j["theta"].get<double>()));
    EXPECT_LT(MaxAbsDifference(rebuilt, R), 1e-9) << id;
    printed.push_back(R);
  }
  ASSERT_EQ(printed.size(), 4u);
  // The heads give the objects clearly different rotations, so equality
  // above is not an accident of a constant predictor.
  double spread = 0;
  for (size_t a = 0; a < printed.size(); ++a) {
    for (size_t b = a + 1; b < printed.size(); ++b) {
      spread = std::max(
          spread, so3::RadToDeg(so3::GeodesicDistance(printed[a], printed[b])));
    }
  }
  EXPECT_GT(spread, 2.0);
}

TEST_F(PredictCliTest, TextOutputShowsTheSameRotationAndAngles) {
  const auto objects = Objects();
  const data::ObjectSample& object = objects.begin()->second;
  const nlohmann::json j = PredictJson(PredictArgs(object));
  std::string out;
  ASSERT_EQ(RunCommand(PredictArgs(object), &out), 0) << out;
  EXPECT_THAT(out, HasSubstr("rotation (world-to-camera"));
  std::istringstream in(out);
  std::string line;
  Eigen::Matrix3d R;
  int row = -1;
  double az = NAN, el = NAN, th = NAN;
  while (std::getline(in, line)) {
    if (row >= 0 && row < 3) {
      std::istringstream v(line);
      v >> R(row, 0) >> R(row, 1) >> R(row, 2);
      ASSERT_FALSE(v.fail()) << line;
      ++row;
      continue;
    }
    if (line.rfind("rotation", 0) == 0) row = 0;
    std::sscanf(line.c_str(), "azimuth: %lf", &az);
    std::sscanf(line.c_str(), "elevation: %lf", &el);
    std::sscanf(line.c_str(), "theta: %lf", &th);
  }
  ASSERT_EQ(row, 3) << out;
  EXPECT_LT(MaxAbsDifference(R, MatrixFromJson(j["rotation"])), 1e-8);
  EXPECT_NEAR(az, j["azimuth"].get<double>(), 1e-6);
  EXPECT_NEAR(el, j["elevation"].get<double>(), 1e-6);
  EXPECT_NEAR(th, j["theta"].get<double>(), 1e-6);
  // The printed (rounded) angles still map back to the printed matrix.
  EXPECT_LT(MaxAbsDifference(
                so3::ViewpointToRotation(so3::DegToRad(az), so3::DegToRad(el),
                                         so3::DegToRad(th)),
                R),
            1e-6);
}

TEST_F(PredictCliTest, FlipTtaPrintsMidpointOfDirectAndMappedBackMirror) {
  train::HeadSet heads = train::LoadHeads(Dir("heads.h5"));
  const features::FeatureCache cache =
      features::ReadFeatureCache(Dir("flip.h5"));
  const auto rows = Rows(cache);
  for (const auto& [id, object] : Objects()) {
    ASSERT_TRUE(rows.count(id + train::kMirrorSuffix)) << id;
    const nlohmann::json j = PredictJson(PredictArgs(object) + " --tta=flip");
    EXPECT_EQ(j["tta"], "flip");
    const Eigen::Matrix3d R = MatrixFromJson(j["rotation"]);
    const Eigen::Matrix3d direct = Cached(heads, cache, rows.at(id));
    const Eigen::Matrix3d back = so3::FlipRotation(
        Cached(heads, cache, rows.at(id + train::kMirrorSuffix)));
    const Eigen::Matrix3d midpoint =
        direct *
        so3::Exp(Eigen::Vector3d(
            0.5 * so3::Log(Eigen::Matrix3d(direct.transpose() * back))));
    EXPECT_LT(MaxAbsDifference(R, midpoint), 1e-4) << id;
    const double half = 0.5 * so3::GeodesicDistance(direct, back);
    EXPECT_GT(so3::RadToDeg(half), 0.25)
        << id << ": direct and mirror should disagree";
    EXPECT_NEAR(so3::GeodesicDistance(R, direct), half, 1e-4) << id;
    EXPECT_NEAR(so3::GeodesicDistance(R, back), half, 1e-4) << id;
    const Eigen::Matrix3d rebuilt =
        so3::ViewpointToRotation(so3::DegToRad(j["azimuth"].get<double>()),
                                 so3::DegToRad(j["elevation"].get<double>()),
                                 so3::DegToRad(j["theta"].get<double>()));
    EXPECT_LT(MaxAbsDifference(rebuilt, R), 1e-9) << id;
  }
}

TEST_F(PredictCliTest, CacheFlagAppliesTheTrainingCropSettings) {
  train::HeadSet heads = train::LoadHeads(Dir("heads.h5"));
  const features::FeatureCache cache =
      features::ReadFeatureCache(Dir("context.h5"));
  const auto rows = Rows(cache);
  for (const auto& [id, object] : Objects()) {
    const Eigen::Matrix3d expected = Cached(heads, cache, rows.at(id));
    const nlohmann::json from_cache =
        PredictJson(PredictArgs(object) + " --cache=" + Dir("context.h5"));
    EXPECT_LT(
        MaxAbsDifference(MatrixFromJson(from_cache["rotation"]), expected),
        1e-4)
        << id;
    EXPECT_EQ(from_cache["crop"]["resize"], "keep_aspect_context");
    const nlohmann::json from_flags =
        PredictJson(PredictArgs(object) +
                    " --context_padding=0.15 --resize=keep_aspect_context");
    EXPECT_LT(
        MaxAbsDifference(MatrixFromJson(from_flags["rotation"]), expected),
        1e-4)
        << id;
    // posereg cache's defaults (no context, warp) give other features.
    const nlohmann::json defaults = PredictJson(PredictArgs(object));
    EXPECT_GT(MaxAbsDifference(MatrixFromJson(defaults["rotation"]), expected),
              1e-3)
        << id;
  }
}

TEST_F(PredictCliTest, DrawShowsAxesAtThePredictedPoseAndTheWireframeInTheBox) {
  const auto objects = Objects();
  // Axis colours of src/render/pose_overlay.cc (BGR).
  const cv::Vec3b kColours[3] = {{40, 40, 255}, {40, 210, 40}, {255, 110, 30}};
  int checked_axes = 0;
  for (const auto& [id, object] : objects) {
    std::string name = id;
    std::replace(name.begin(), name.end(), '/', '_');
    const std::string plain = Dir(name + "_axes.png"),
                      wire = Dir(name + "_wire.png"),
                      wire2 = Dir(name + "_wire2.png");
    const nlohmann::json j =
        PredictJson(PredictArgs(object) + " --draw=" + plain);
    EXPECT_EQ(j["draw"], plain);
    const cv::Mat a = cv::imread(plain, cv::IMREAD_COLOR);
    ASSERT_FALSE(a.empty()) << plain;
    // 120 px images are enlarged 4x so that the labels are legible.
    const int factor = 4;
    ASSERT_EQ(a.cols, 120 * factor);
    ASSERT_EQ(a.rows, 120 * factor);
    const Eigen::Matrix3d R = MatrixFromJson(j["rotation"]);
    // Axes from the box centre (0-based canvas coordinates), 0.4 of the
    // shorter box side long; the front-most axis (largest camera z) is drawn
    // last, so its colour must be found 60% along its projected direction.
    const auto& b = object.bbox;
    const double x0 = factor * (b[0] - 1.0) - 0.5, x1 = factor * b[2] - 0.5;
    const double y0 = factor * (b[1] - 1.0) - 0.5, y1 = factor * b[3] - 0.5;
    const Eigen::Vector2d centre(0.5 * (x0 + x1), 0.5 * (y0 + y1));
    const double length = 0.4 * std::min(x1 - x0, y1 - y0);
    int front = 0;
    for (int k = 1; k < 3; ++k) {
      if (R(2, k) > R(2, front)) front = k;
    }
    const Eigen::Vector2d direction(R(0, front), -R(1, front));
    if (direction.norm() > 0.5) {
      const Eigen::Vector2d p = centre + 0.6 * length * direction;
      bool found = false;
      for (int dy = -1; dy <= 1; ++dy) {
        for (int dx = -1; dx <= 1; ++dx) {
          const int x = static_cast<int>(std::lround(p.x())) + dx;
          const int y = static_cast<int>(std::lround(p.y())) + dy;
          if (x >= 0 && y >= 0 && x < a.cols && y < a.rows &&
              a.at<cv::Vec3b>(y, x) == kColours[front]) {
            found = true;
          }
        }
      }
      EXPECT_TRUE(found) << id << ": axis " << front << " not drawn at "
                         << p.transpose();
      ++checked_axes;
    }
    // The text panel (top left) darkens the image.
    const cv::Mat input = cv::imread(object.image_path, cv::IMREAD_COLOR);
    cv::Mat enlarged;
    cv::resize(input, enlarged, a.size(), 0, 0, cv::INTER_CUBIC);
    const cv::Rect corner(0, 0, 8, 8);
    EXPECT_LT(
        cv::mean(a(corner))[0] + cv::mean(a(corner))[1] +
            cv::mean(a(corner))[2],
        0.5 * (cv::mean(enlarged(corner))[0] + cv::mean(enlarged(corner))[1] +
               cv::mean(enlarged(corner))[2]) +
            3);

    // With the class's CAD model: extra (wireframe) pixels, all within the
    // box; --dataset=DIR picks the same file.
    const std::string cls = data::Pascal3dClasses()[object.class_id];
    PredictJson(PredictArgs(object) + " --draw=" + wire +
                " --cad=" + Dir("ds/CAD/" + cls + ".mat"));
    PredictJson(PredictArgs(object) + " --draw=" + wire2 +
                " --dataset=" + Dir("ds"));
    const cv::Mat w = cv::imread(wire, cv::IMREAD_COLOR),
                  w2 = cv::imread(wire2, cv::IMREAD_COLOR);
    ASSERT_EQ(w.size(), a.size());
    ASSERT_EQ(w2.size(), a.size());
    EXPECT_EQ(cv::countNonZero(cv::Mat(cv::abs(w - w2)).reshape(1)), 0);
    cv::Mat diff;
    cv::absdiff(w, a, diff);
    cv::Mat changed;
    cv::cvtColor(diff, changed, cv::COLOR_BGR2GRAY);
    changed = changed > 8;
    EXPECT_GT(cv::countNonZero(changed), 200) << id;
    cv::Mat outside = changed.clone();
    outside(cv::Rect(
                cv::Point(static_cast<int>(x0) - 2, static_cast<int>(y0) - 2),
                cv::Point(static_cast<int>(x1) + 4, static_cast<int>(y1) + 4)) &
            cv::Rect(0, 0, a.cols, a.rows))
        .setTo(0);
    EXPECT_EQ(cv::countNonZero(outside), 0)
        << id << ": wireframe pixels outside the box";
  }
  EXPECT_GE(checked_axes, 2);
}

TEST_F(PredictCliTest, BadInputGivesOneClearError) {
  const data::ObjectSample object = Objects().begin()->second;
  // Heads for 32-dimensional features (another network's).
  {
    train::FitOptions o;
    o.hidden = {8};
    train::HeadSet heads;
    heads.representation = o.representation;
    heads.class_names = {"car"};
    heads.feature_layer = "fc6";
    heads.feature_dim = 32;
    heads.heads.push_back(train::MakeHead(o, 32, 1));
    train::SaveHeads(Dir("heads32.h5"), heads);
  }
  std::ofstream(Dir("not_an_image.png")) << "text";
  const std::string model = " --model=" + Dir("model.h5");
  const std::string heads = " --heads=" + Dir("heads.h5");
  const std::string image = " --image=" + object.image_path;
  const std::string box = " " + BoxFlag(object.bbox);
  const std::string cls =
      std::string(" --class=") + data::Pascal3dClasses()[object.class_id];
  struct Case {
    std::string args;
    std::string message;
  };
  const std::vector<Case> cases = {
      {" --model=" + Dir("nope.h5") + heads + image + box + cls,
       "nope.h5: model file not found"},
      {model + " --heads=" + Dir("nope.h5") + image + box + cls,
       "nope.h5: heads file not found"},
      {model + heads + " --image=" + Dir("nope.png") + box + cls,
       "nope.png: image file not found"},
      {model + heads + " --image=" + Dir("not_an_image.png") + box + cls,
       "not an image"},
      {model + heads + image + " --box=500,500,600,600" + cls,
       "lies entirely outside the 120 x 120"},
      {model + heads + image + " --box=60,10,20,50" + cls,
       "degenerate: x2 < x1"},
      {model + heads + image + " --box=1,2,3" + cls, "must be four numbers"},
      {model + heads + image + " --box=1,2,x,4" + cls, "'x' is not a number"},
      {model + heads + image + box + " --class=truck", "unknown class 'truck'"},
      {model + heads + image + box + " --class=bus", "no head for class 'bus'"},
      {model + " --heads=" + Dir("heads32.h5") + image + box + " --class=car",
       "has feature_dim 32"},
      {model + heads + image + box + cls + " --tta=twice",
       "--tta: unknown value 'twice'"},
      {" --model=" + Dir("other_model.h5") + heads + image + box + cls +
           " --cache=" + Dir("flip.h5"),
       "the cache was made with another model file"},
      {model + heads + image + box + cls + " --draw=" + Dir("x.png") +
           " --cad=" + Dir("no.mat"),
       "no.mat: CAD file not found"},
      {heads + image + box + cls, "--model is required"},
  };
  for (const Case& c : cases) {
    std::string out;
    EXPECT_EQ(RunCommand("predict" + c.args, &out), 1) << c.args << "\n" << out;
    EXPECT_THAT(out, HasSubstr(c.message)) << c.args;
    EXPECT_EQ(std::count(out.begin(), out.end(), '\n'), 1)
        << "one line expected:\n"
        << out;
    EXPECT_EQ(out.rfind("posereg: predict: ", 0), 0u) << out;
  }
  EXPECT_FALSE(fs::exists(Dir("x.png")));
}

// The rows of a posed-detections file with their r11..r33.
struct PosedRow {
  std::vector<std::string> fields;  // as written
  Eigen::Matrix3d rotation;
};
std::vector<PosedRow> ReadPosedRows(const std::string& path) {
  std::ifstream in(path);
  std::string line, error;
  std::vector<PosedRow> rows;
  std::getline(in, line);
  EXPECT_EQ(line,
            "image,class,score,x1,y1,x2,y2,azimuth,elevation,theta,r11,r12,"
            "r13,r21,r22,r23,r31,r32,r33");
  while (std::getline(in, line)) {
    PosedRow row;
    EXPECT_TRUE(util::SplitCsvRecord(line, &row.fields, &error)) << error;
    EXPECT_EQ(row.fields.size(), 19u) << line;
    if (row.fields.size() != 19u) continue;
    for (int k = 0; k < 9; ++k) {
      row.rotation(k / 3, k % 3) = std::stod(row.fields[10 + k]);
    }
    rows.push_back(row);
  }
  return rows;
}

TEST_F(PredictCliTest, DetectionsEqualSingleObjectPredict) {
  const auto objects = Objects();
  ASSERT_EQ(objects.size(), 4u);
  // One row per object, a box of the first object reaching out of the
  // image (x1 < 1), a second, smaller box of the second object; rows of one
  // image apart in the file (the output keeps the file's order).
  struct Box {
    const data::ObjectSample* object;
    std::array<double, 4> box;
    double score;
  };
  std::vector<Box> boxes;
  double score = 0.9;
  for (const auto& [id, object] : objects) {
    boxes.push_back({&object, object.bbox, score});
    score -= 0.1;
  }
  const auto& first = *boxes[0].object;
  const auto& second = *boxes[1].object;
  boxes.push_back(
      {&first, {-7.5, first.bbox[1], first.bbox[2] - 3, first.bbox[3]}, 0.25});
  boxes.push_back({&second,
                   {second.bbox[0] + 4, second.bbox[1] + 2.5,
                    second.bbox[2] - 4, second.bbox[3] - 1},
                   0.125});
  std::swap(boxes[1], boxes[4]);
  const std::string root = Dir("ds") + "/";
  std::ostringstream csv;
  csv.precision(17);
  csv << "image,class,score,x1,y1,x2,y2\n";
  for (const Box& b : boxes) {
    ASSERT_EQ(b.object->image_path.rfind(root, 0), 0u);
    csv << b.object->image_path.substr(root.size()) << ","
        << data::Pascal3dClasses()[b.object->class_id] << "," << b.score;
    for (double v : b.box) csv << "," << v;
    csv << "\n";
  }
  const std::string dets = Dir("dets.csv");
  std::ofstream(dets) << csv.str();

  for (const std::string tta : {"", " --tta=flip"}) {
    const std::string out = Dir("posed.csv");
    std::string output;
    ASSERT_EQ(
        RunCommand("predict --model=" + Dir("model.h5") +
                       " --heads=" + Dir("heads.h5") + " --detections=" + dets +
                       " --image_dir=" + Dir("ds") + " --out=" + out + tta,
                   &output),
        0)
        << output;
    EXPECT_THAT(output, HasSubstr("predict: 6 detections in 4 images"));
    EXPECT_THAT(output, HasSubstr("1 boxes reach outside their image"));
    const std::vector<PosedRow> rows = ReadPosedRows(out);
    ASSERT_EQ(rows.size(), boxes.size());
    double spread = 0;
    for (size_t i = 0; i < rows.size(); ++i) {
      const Box& b = boxes[i];
      EXPECT_EQ(rows[i].fields[0], b.object->image_path.substr(root.size()));
      EXPECT_EQ(std::stod(rows[i].fields[2]), b.score);
      EXPECT_EQ(std::stod(rows[i].fields[3]), b.box[0]);
      data::ObjectSample object = *b.object;
      object.bbox = b.box;
      const nlohmann::json single = PredictJson(PredictArgs(object) + tta);
      const Eigen::Matrix3d R = MatrixFromJson(single["rotation"]);
      EXPECT_LT(MaxAbsDifference(rows[i].rotation, R), 1e-9) << i << tta;
      EXPECT_NEAR(std::stod(rows[i].fields[7]), single["azimuth"].get<double>(),
                  1e-8);
      EXPECT_NEAR(std::stod(rows[i].fields[8]),
                  single["elevation"].get<double>(), 1e-8);
      EXPECT_NEAR(std::stod(rows[i].fields[9]), single["theta"].get<double>(),
                  1e-8);
      spread = std::max(spread, so3::RadToDeg(so3::GeodesicDistance(
                                    rows[i].rotation, rows[0].rotation)));
    }
    // Different boxes get clearly different poses: the rows are not one
    // pose copied.
    EXPECT_GT(spread, 2.0) << tta;
    // eval --detections reads the file.
    std::vector<eval::DetectionRow> read;
    std::string error;
    EXPECT_TRUE(eval::ReadDetectionsCsv(out, eval::DetectionCsvKind::kPosed,
                                        &read, &error))
        << error;
  }
}

TEST_F(PredictCliTest, DetectionsBadInputGivesOneClearError) {
  const data::ObjectSample object = Objects().begin()->second;
  const std::string root = Dir("ds") + "/";
  const std::string image = object.image_path.substr(root.size());
  const std::string cls = data::Pascal3dClasses()[object.class_id];
  const std::string header = "image,class,score,x1,y1,x2,y2\n";
  const std::string good = image + "," + cls + ",1,10,10,50,50\n";
  auto write = [&](const std::string& name, const std::string& text) {
    std::ofstream(Dir(name)) << text;
    return Dir(name);
  };
  const std::string common = "predict --model=" + Dir("model.h5") +
                             " --heads=" + Dir("heads.h5") +
                             " --image_dir=" + Dir("ds") +
                             " --out=" + Dir("never.csv") + " --detections=";
  struct Case {
    std::string args;
    std::string message;
  };
  const std::vector<Case> cases = {
      {common +
           write("missing.csv", header + good + "nope.png,car,1,1,1,5,5\n"),
       "missing.csv:3: field 'image': " + root +
           "nope.png: image file not found"},
      {common + write("bus.csv", header + image + ",bus,1,1,1,5,5\n"),
       "bus.csv:2: field 'class': " + Dir("heads.h5") +
           ": the heads file has no head for class 'bus'"},
      {common + write("outside.csv",
                      header + good + image + "," + cls + ",1,500,1,600,50\n"),
       "outside.csv:3: field 'x1': "},
      {common + write("truck.csv", header + image + ",truck,1,1,1,5,5\n"),
       "truck.csv:2: field 'class': unknown class 'truck'"},
      {common + write("good.csv", header + good) +
           " --image=" + object.image_path,
       "does not take --image, --box or --class"},
      {common + Dir("good.csv") + " --json", "not for --detections"},
      {"predict --model=" + Dir("model.h5") + " --heads=" + Dir("heads.h5") +
           " --detections=" + Dir("good.csv"),
       "--detections needs --out"},
      {"predict --model=" + Dir("model.h5") + " --heads=" + Dir("heads.h5") +
           " --out=" + Dir("never.csv") + " --image=" + object.image_path +
           " " + BoxFlag(object.bbox) + " --class=" + cls,
       "--out and --image_dir belong to --detections"},
  };
  for (const Case& c : cases) {
    std::string out;
    EXPECT_EQ(RunCommand(c.args, &out), 1) << c.args << "\n" << out;
    EXPECT_THAT(out, HasSubstr(c.message)) << c.args;
    EXPECT_EQ(std::count(out.begin(), out.end(), '\n'), 1)
        << "one line expected:\n"
        << out;
    EXPECT_EQ(out.rfind("posereg: predict: ", 0), 0u) << out;
  }
  EXPECT_FALSE(fs::exists(Dir("never.csv")));
}

}  // namespace
}  // namespace posereg::apps
