// posereg predict: the rotation of one object (image, box, class) through a
// feature network and the pose heads of `posereg fit`; prints the rotation
// matrix and azimuth, elevation, theta, and optionally draws the pose. The
// logic lives in src/train/predictor.h and src/render/pose_overlay.h
// (docs/predict.md).
//
// With --detections=DETS.csv every box of a detector's file goes through
// the same train::Predictor::Predict (one object at a time: its buffers
// hold the direct and the mirrored crop, so a batch is those two), and the
// poses are written as one posed-detections CSV (src/eval/detections_csv.h)
// for `posereg eval --detections`.
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <iostream>
#include <map>
#include <nlohmann/json.hpp>
#include <numeric>
#include <opencv2/imgcodecs.hpp>
#include <optional>
#include <string>
#include <vector>

#include "apps/command.h"
#include "apps/shared_flags.h"
#include "src/data/pascal3d_reader.h"
#include "src/data/pascal3d_types.h"
#include "src/eval/detections_csv.h"
#include "src/features/cache_builder.h"
#include "src/features/feature_cache.h"
#include "src/render/pose_overlay.h"
#include "src/train/predictor.h"
#include "src/util/atomic_file.h"
#include "src/util/hdf5_file.h"
#include "src/util/progress.h"

namespace posereg::apps {
namespace {

struct PredictCommandOptions {
  std::string model;
  std::string heads;
  std::string cache;
  std::string dataset;
  std::string image;
  std::vector<double> box;  // x1,y1,x2,y2
  std::string class_name;
  bool flip_tta = false;  // --tta=flip
  std::string draw;
  bool json = false;
  std::string cad;
  int cad_index = 1;
  // Unset unless given: then --cache's, else posereg cache's defaults.
  std::optional<double> context_padding;
  std::optional<augment::ResizeMode> resize;
  std::optional<augment::BorderMode> border;
  // --detections mode: a detector's boxes file in, a posed-detections file
  // out.
  std::string detections;
  std::string image_dir;
  std::string out;

  void AddFlags(FlagTable* flags);
  // Empty when the flags are well formed, else one line naming the flag;
  // the files they name are checked by RunPredict.
  std::string Check() const;
  nlohmann::json ToJson() const { return FlagsToJson(*this); }
};

void PredictCommandOptions::AddFlags(FlagTable* flags) {
  AddSharedFlag(flags, "model", &model);
  AddSharedFlag(flags, "heads", &heads);
  AddSharedFlag(flags, "cache", &cache);
  AddSharedFlag(flags, "dataset", &dataset);
  flags->Add("image", &image, "Image file (any format OpenCV reads)");
  flags->Add("box", &box,
             "Object box x1,y1,x2,y2: PASCAL one-based inclusive pixels");
  flags->Add("class", &class_name,
             "Object class (a PASCAL3D+ class with a head)");
  AddTtaFlag(flags, &flip_tta,
             "none, or flip: fuse with the mirror image's prediction");
  flags->Add("draw", &draw,
             "Write the image with the predicted pose here (PNG, JPG)");
  flags->Add("json", &json, "Print one JSON object instead of text");
  flags->Add("cad", &cad,
             "CAD/<cls>.mat whose model --draw shows as a wireframe (or give "
             "--dataset=DIR for DIR/CAD/<cls>.mat)");
  flags->Add("cad_index", &cad_index,
             "One-based CAD model of the file to draw");
  flags->Add("context_padding", &context_padding,
             "Crop: fraction of the box added on each side (must be the "
             "training cache's; default: --cache's, else the model's recorded "
             "training crop, else 0, as in posereg cache)",
             "0");
  AddEnumFlag(flags, "resize", &resize, augment::ParseResizeMode,
              augment::ResizeModeName,
              "warp, keep_aspect_pad, keep_aspect_context", "warp",
              "Crop: warp | keep_aspect_pad | keep_aspect_context (default: "
              "--cache's, else warp)");
  AddEnumFlag(flags, "border", &border, augment::ParseBorderMode,
              augment::BorderModeName, "replicate, constant", "replicate",
              "Crop: replicate | constant (default: --cache's, else "
              "replicate)");
  flags->Add("detections", &detections,
             "A detector's boxes, CSV with header image,class,score,x1,y1,x2,"
             "y2 (PASCAL one-based inclusive pixels): predict every box and "
             "write the poses to --out (instead of --image, --box, --class)");
  flags->Add("image_dir", &image_dir,
             "--detections: directory the image column is relative to "
             "(default: the current directory)");
  flags->Add("out", &out,
             "--detections: the posed-detections CSV to write (image,class,"
             "score,x1,y1,x2,y2,azimuth,elevation,theta,r11..r33)");
}

// --box as the crop's box; Check() has made sure it has four numbers.
augment::Box BoxOf(const std::vector<double>& box) {
  return {box[0], box[1], box[2], box[3]};
}

std::string Angle(double degrees) {
  char buffer[32];
  std::snprintf(buffer, sizeof(buffer), "%.2f", degrees);
  return buffer;
}

nlohmann::json MatrixJson(const Eigen::Matrix3d& m) {
  nlohmann::json rows = nlohmann::json::array();
  for (int r = 0; r < 3; ++r) rows.push_back({m(r, 0), m(r, 1), m(r, 2)});
  return rows;
}

// The crop settings: posereg cache's defaults, then --cache's
// /augmentation, then the flags given on the command line. Also checks the
// cache against the model and heads when --cache is given.
bool ResolveCropOptions(const PredictCommandOptions& cmd,
                        augment::CropOptions* crop, std::string* error) {
  if (!cmd.cache.empty()) {
    if (!util::FileExists(cmd.cache)) {
      *error = cmd.cache + ": cache file not found";
      return false;
    }
    features::CacheMetadata metadata;
    try {
      metadata = features::ReadCacheMetadata(cmd.cache);
    } catch (const std::exception& e) {
      *error = cmd.cache + ": " + e.what();
      return false;
    }
    if (!train::CropOptionsFromAugmentationJson(metadata.augmentation, crop,
                                                error)) {
      *error = cmd.cache + ": " + *error;
      return false;
    }
  } else {
    // An unreadable model is reported by LoadPredictor.
    RecordedContextPadding(cmd.model, &crop->context_padding);
  }
  if (cmd.context_padding) crop->context_padding = *cmd.context_padding;
  if (cmd.resize) crop->resize = *cmd.resize;
  if (cmd.border) crop->border = *cmd.border;
  return true;
}

// With --cache: the cache's layer must be the heads' and its model the same
// file contents as --model (its model_fingerprint), else the crops and
// features would not be those the heads were trained on.
bool CheckCacheAgainst(const PredictCommandOptions& cmd,
                       const train::Predictor& predictor, std::string* error) {
  if (cmd.cache.empty()) return true;
  try {
    const features::CacheMetadata metadata =
        features::ReadCacheMetadata(cmd.cache);
    if (metadata.layer != predictor.heads().feature_layer) {
      *error = cmd.cache + ": layer '" + metadata.layer + "' differs from " +
               cmd.heads + "'s feature_layer '" +
               predictor.heads().feature_layer + "'";
      return false;
    }
    if (metadata.input_size > 0 &&
        metadata.input_size != predictor.input_size()) {
      *error = cmd.cache + ": input_size " +
               std::to_string(metadata.input_size) + " differs from " +
               cmd.model + "'s input " + std::to_string(predictor.input_size());
      return false;
    }
    util::HdfFile file(cmd.cache, util::HdfFile::Mode::kRead);
    if (file.HasAttribute("/", "model_fingerprint")) {
      const std::string stored =
          file.GetStringAttribute("/", "model_fingerprint");
      const std::string actual = features::FileFingerprint(cmd.model, error);
      if (actual.empty()) return false;
      if (stored != actual) {
        *error = cmd.cache + ": model_fingerprint " + stored +
                 " differs from " + cmd.model + "'s " + actual +
                 " (the cache was made with another model file)";
        return false;
      }
    }
  } catch (const std::exception& e) {
    *error = cmd.cache + ": " + e.what();
    return false;
  }
  return true;
}

std::string PredictCommandOptions::Check() const {
  if (model.empty()) return "--model is required";
  if (heads.empty()) return "--heads is required";
  if (!detections.empty()) {
    if (!image.empty() || !box.empty() || !class_name.empty()) {
      return "--detections gives the images, boxes and classes: it does not "
             "take --image, --box or --class";
    }
    if (!draw.empty() || json || !cad.empty()) {
      return "--draw, --cad and --json are for one object, not for "
             "--detections";
    }
    if (out.empty()) {
      return "--detections needs --out (the posed-detections CSV to write)";
    }
    return "";
  }
  if (!out.empty() || !image_dir.empty()) {
    return "--out and --image_dir belong to --detections";
  }
  if (image.empty()) return "--image is required";
  if (box.empty()) return "--box=x1,y1,x2,y2 is required";
  if (class_name.empty()) return "--class is required";
  if (box.size() != 4)
    return "--box=" + ShowNumberList(box) + " must be four numbers x1,y1,x2,y2";
  const std::string problem = augment::CheckBox(BoxOf(box));
  if (!problem.empty()) return "--box: " + problem;
  if (data::Pascal3dClassId(class_name) < 0)
    return "--class: unknown class '" + class_name + "'";
  return "";
}

// "<file>:<line>: field '<name>': <problem>" for a row of --detections.
std::string RowError(const eval::DetectionRow& row, const std::string& field,
                     const std::string& problem) {
  return "predict: " + row.source.file + ":" + std::to_string(row.source.line) +
         ": field '" + field + "': " + problem;
}

// The predictor of --model and --heads with the crop settings of --cache or
// the crop flags, checked against --cache; nullptr with *error.
std::unique_ptr<train::Predictor> MakePredictor(
    const PredictCommandOptions& cmd, std::string* error) {
  train::PredictorOptions options;
  options.model = cmd.model;
  options.heads = cmd.heads;
  options.threads = Common().threads;
  if (!ResolveCropOptions(cmd, &options.crop, error)) return nullptr;
  std::unique_ptr<train::Predictor> predictor =
      train::Predictor::Create(options, error);
  if (!predictor || !CheckCacheAgainst(cmd, *predictor, error)) return nullptr;
  return predictor;
}

// `posereg predict --detections=DETS.csv --out=PRED.csv`: every box through
// Predictor::Predict, the single-object path. All that can be checked
// without the network (the file, the images' existence) is checked before
// it is loaded, the heads of every class before the first prediction; an
// image is read once for all its boxes. PRED.csv is written atomically at
// the end, so an error or an interruption leaves no output.
int RunPredictDetections(const PredictCommandOptions& cmd) {
  std::string error;
  std::vector<eval::DetectionRow> rows;
  if (!eval::ReadDetectionsCsv(cmd.detections, eval::DetectionCsvKind::kBoxes,
                               &rows, &error)) {
    return Fail("predict: " + error);
  }
  auto path_of = [&](const std::string& image) {
    return cmd.image_dir.empty() || image.front() == '/'
               ? image
               : cmd.image_dir + "/" + image;
  };
  for (const eval::DetectionRow& row : rows) {
    if (!util::FileExists(path_of(row.image))) {
      return Fail(RowError(row, "image",
                           path_of(row.image) + ": image file not found"));
    }
  }

  std::unique_ptr<train::Predictor> predictor = MakePredictor(cmd, &error);
  if (!predictor) return Fail("predict: " + error);
  for (const eval::DetectionRow& row : rows) {
    const char* cls = data::Pascal3dClasses()[row.detection.class_id];
    if (predictor->HeadIndex(cls, &error) < 0) {
      return Fail(RowError(row, "class", cmd.heads + ": " + error));
    }
  }

  // Rows grouped by image (stable: file order within an image).
  std::vector<size_t> order(rows.size());
  std::iota(order.begin(), order.end(), 0);
  std::stable_sort(order.begin(), order.end(), [&](size_t a, size_t b) {
    return rows[a].image < rows[b].image;
  });
  std::vector<so3::Mat3<double>> rotations(rows.size());
  util::Progress::SetEnabled(!Common().quiet);
  util::Progress progress("predict", static_cast<int64_t>(rows.size()));
  int num_images = 0, partly_outside = 0;
  cv::Mat image;
  for (size_t k = 0; k < order.size(); ++k) {
    eval::DetectionRow& row = rows[order[k]];
    if (k == 0 || row.image != rows[order[k - 1]].image) {
      ++num_images;
      try {
        image = cv::imread(path_of(row.image), cv::IMREAD_COLOR);
      } catch (const cv::Exception&) {
        image = cv::Mat();
      }
      if (image.empty()) {
        return Fail(
            RowError(row, "image",
                     path_of(row.image) + ": not an image OpenCV can read"));
      }
    }
    const eval::Box& b = row.detection.box;
    const augment::Box box = {b.x1, b.y1, b.x2, b.y2};
    const std::string overlap =
        augment::CheckBoxOverlapsImage(box, image.cols, image.rows);
    if (!overlap.empty()) {
      return Fail(RowError(row, "x1",
                           overlap + " (" + path_of(row.image) + " is " +
                               std::to_string(image.cols) + "x" +
                               std::to_string(image.rows) + ")"));
    }
    // A box partly outside is cropped with the border mode, as in the
    // cache (and single-object predict).
    if (b.x1 < 1 || b.y1 < 1 || b.x2 > image.cols || b.y2 > image.rows) {
      ++partly_outside;
    }
    train::Prediction p;
    const char* cls = data::Pascal3dClasses()[row.detection.class_id];
    if (!predictor->Predict(image, box, cls, cmd.flip_tta, &p, &error)) {
      return Fail(RowError(row, "image", error));
    }
    row.detection.azimuth_deg = p.azimuth_deg;
    row.detection.elevation_deg = p.elevation_deg;
    row.detection.theta_deg = p.theta_deg;
    rotations[order[k]] = p.rotation;
    progress.Add();
  }
  progress.Finish();
  if (!util::WriteFileAtomically(
          cmd.out, eval::PosedDetectionsCsv(rows, rotations), &error)) {
    return Fail("predict: " + error);
  }
  const augment::CropOptions& crop = predictor->crop_options();
  std::printf(
      "predict: %zu detections in %d images, tta: %s; crop: "
      "context_padding=%g resize=%s border=%s size=%d, features: %s\n",
      rows.size(), num_images, cmd.flip_tta ? "flip" : "none",
      crop.context_padding, augment::ResizeModeName(crop.resize),
      augment::BorderModeName(crop.border), crop.output_size,
      predictor->heads().feature_layer.c_str());
  if (partly_outside > 0) {
    std::printf(
        "predict: %d boxes reach outside their image: cropped with the "
        "border mode (%s), as posereg cache crops\n",
        partly_outside, augment::BorderModeName(crop.border));
  }
  std::printf("wrote %s\n", cmd.out.c_str());
  return 0;
}

int RunPredict(int argc, char** argv) {
  PredictCommandOptions cmd;
  if (const int status =
          ParseAndCheckCommandOptions("predict", argc, argv, &cmd))
    return status;
  if (!cmd.detections.empty()) return RunPredictDetections(cmd);
  const bool flip_tta = cmd.flip_tta;
  std::string error;
  const augment::Box box = BoxOf(cmd.box);
  const std::string& cls = cmd.class_name;

  // Inputs that are only files: checked before the network is loaded.
  if (!util::FileExists(cmd.image)) {
    return Fail("predict: " + cmd.image + ": image file not found");
  }
  cv::Mat image;
  try {
    image = cv::imread(cmd.image, cv::IMREAD_COLOR);
  } catch (const cv::Exception&) {
    image = cv::Mat();
  }
  if (image.empty()) {
    return Fail("predict: " + cmd.image + ": not an image OpenCV can read");
  }
  const std::string overlap =
      augment::CheckBoxOverlapsImage(box, image.cols, image.rows);
  if (!overlap.empty()) {
    return Fail("predict: --box: " + overlap + " (" + cmd.image + " is " +
                std::to_string(image.cols) + "x" + std::to_string(image.rows) +
                ")");
  }
  data::CadModel cad;
  bool have_cad = false;
  if (!cmd.draw.empty() && (!cmd.cad.empty() || !cmd.dataset.empty())) {
    const std::string path =
        !cmd.cad.empty() ? cmd.cad : cmd.dataset + "/CAD/" + cls + ".mat";
    if (!util::FileExists(path))
      return Fail("predict: " + path + ": CAD file not found");
    std::vector<data::CadModel> models;
    if (!data::ReadCadMat(path, cls, &models, &error))
      return Fail("predict: " + error);
    if (cmd.cad_index < 1 || cmd.cad_index > static_cast<int>(models.size())) {
      return Fail("predict: --cad_index=" + std::to_string(cmd.cad_index) +
                  " outside 1.." + std::to_string(models.size()) + " (" + path +
                  ")");
    }
    cad = models[cmd.cad_index - 1];
    have_cad = true;
  }

  std::unique_ptr<train::Predictor> predictor = MakePredictor(cmd, &error);
  if (!predictor) return Fail("predict: " + error);
  if (predictor->HeadIndex(cls, &error) < 0) {
    return Fail("predict: --class: " + cmd.heads + ": " + error);
  }
  train::Prediction p;
  if (!predictor->Predict(image, box, cls, flip_tta, &p, &error)) {
    return Fail("predict: " + error);
  }

  if (!cmd.draw.empty()) {
    render::PoseOverlay overlay;
    overlay.rotation = p.rotation;
    overlay.box = box;
    overlay.cad = have_cad ? &cad : nullptr;
    overlay.text = {cls + (flip_tta ? " (flip TTA)" : ""),
                    "azimuth " + Angle(p.azimuth_deg),
                    "elevation " + Angle(p.elevation_deg),
                    "theta " + Angle(p.theta_deg)};
    const cv::Mat drawn = render::DrawPoseOverlay(image, overlay);
    std::vector<unsigned char> bytes;
    const size_t dot = cmd.draw.find_last_of('.');
    const std::string ext =
        dot == std::string::npos ? ".png" : cmd.draw.substr(dot);
    bool encoded = false;
    try {
      encoded = cv::imencode(ext, drawn, bytes);
    } catch (const cv::Exception&) {
      encoded = false;
    }
    if (!encoded) {
      return Fail("predict: --draw=" + cmd.draw +
                  ": cannot encode an image as '" + ext +
                  "' (use .png or .jpg)");
    }
    if (!util::WriteFileAtomically(
            cmd.draw, std::string(bytes.begin(), bytes.end()), &error)) {
      return Fail("predict: " + error);
    }
  }

  const augment::CropOptions& crop = predictor->crop_options();
  if (cmd.json) {
    nlohmann::json j;
    j["class"] = cls;
    j["image"] = cmd.image;
    j["box"] = {box[0], box[1], box[2], box[3]};
    j["tta"] = flip_tta ? "flip" : "none";
    j["rotation"] = MatrixJson(p.rotation);
    j["azimuth"] = p.azimuth_deg;
    j["elevation"] = p.elevation_deg;
    j["theta"] = p.theta_deg;
    j["direct_rotation"] = MatrixJson(p.direct);
    if (flip_tta) j["mirrored_rotation"] = MatrixJson(p.mirrored);
    if (p.fisher_parameter) {
      j["distribution"] = {
          {"kind", "matrix_fisher"},
          {"parameter", MatrixJson(*p.fisher_parameter)},
          {"concentration",
           {p.concentration(0), p.concentration(1), p.concentration(2)}},
          {"spread_deg", p.spread_deg}};
    }
    j["feature_layer"] = predictor->heads().feature_layer;
    j["crop"] = {{"context_padding", crop.context_padding},
                 {"resize", augment::ResizeModeName(crop.resize)},
                 {"border", augment::BorderModeName(crop.border)},
                 {"crop_size", crop.output_size}};
    if (!cmd.draw.empty()) j["draw"] = cmd.draw;
    std::cout << j.dump() << std::endl;
    return 0;
  }
  std::printf("class: %s   box: %g,%g,%g,%g   tta: %s\n", cls.c_str(), box[0],
              box[1], box[2], box[3], flip_tta ? "flip" : "none");
  std::printf(
      "crop: context_padding=%g resize=%s border=%s size=%d, features: %s\n",
      crop.context_padding, augment::ResizeModeName(crop.resize),
      augment::BorderModeName(crop.border), crop.output_size,
      predictor->heads().feature_layer.c_str());
  std::printf(
      "rotation (world-to-camera, R = Rz(theta) Rx(elevation - 90) "
      "Rz(-azimuth)):\n");
  for (int r = 0; r < 3; ++r) {
    std::printf("  % .9f % .9f % .9f\n", p.rotation(r, 0), p.rotation(r, 1),
                p.rotation(r, 2));
  }
  std::printf("azimuth:   %.6f deg\n", p.azimuth_deg);
  std::printf("elevation: %.6f deg\n", p.elevation_deg);
  std::printf("theta:     %.6f deg\n", p.theta_deg);
  if (p.fisher_parameter) {
    std::printf(
        "distribution: matrix Fisher, concentration %.3f %.3f %.3f, median "
        "spread about the mode %.3f deg\n",
        p.concentration(0), p.concentration(1), p.concentration(2),
        p.spread_deg);
  }
  if (!cmd.draw.empty()) {
    std::printf("drawn: %s\n", cmd.draw.c_str());
  }
  return 0;
}

}  // namespace

POSEREG_COMMAND(
    80, "predict",
    "Rotation of one object from an image, its box and its class",
    "Usage: posereg predict --model=MODEL.h5 --heads=HEADS.h5 --image=IMG "
    "--box=x1,y1,x2,y2 --class=car [--tta=flip] [--cache=TRAIN_CACHE.h5] "
    "[--draw=out.png [--cad=DIR/CAD/car.mat | --dataset=DIR]] [--json]\n"
    "posereg predict --model=MODEL.h5 --heads=HEADS.h5 --detections=DETS.csv "
    "[--image_dir=DIR] [--cache=TRAIN_CACHE.h5] [--tta=flip] --out=PRED.csv"
    "\n\n"
    "Crops the box (PASCAL one-based inclusive pixels) exactly as posereg "
    "cache "
    "does, runs the model to the heads' feature layer and the class's head, "
    "and "
    "prints the rotation matrix and azimuth, elevation, theta in degrees "
    "(PASCAL3D+ conventions). The crop settings must be those of the cache the "
    "heads were trained on: give that cache as --cache (its /augmentation is "
    "read, and its layer and model checked), or the same --context_padding, "
    "--resize, --border as the cache command. --tta=flip fuses the prediction "
    "with the mirror image's. --draw writes the image with the object's axes "
    "(x red, y green, z blue), the CAD wireframe when a CAD file is given, and "
    "the class and angles (docs/predict.md). --detections predicts every box "
    "of a detector's CSV (image,class,score,x1,y1,x2,y2; image relative to "
    "--image_dir) the same way and writes the poses to --out, the input of "
    "posereg eval --detections.",
    RunPredict);

}  // namespace posereg::apps
