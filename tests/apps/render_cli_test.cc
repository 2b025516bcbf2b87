// `posereg render` end to end through the binary: a tiny dataset, a fresh
// contact sheet, and one-line errors for bad flags.
#include <gtest/gtest.h>
#include <unistd.h>

#include <algorithm>
#include <cctype>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <regex>
#include <string>
#include <utility>

#include "tests/cli_test_util.h"
#include "tests/fixtures/scoped_temp_dir.h"

namespace {

namespace fs = std::filesystem;

struct Result {
  int exit_code;
  std::string output;  // stdout + stderr
};

Result RunRender(const std::string& args) {
  Result r{-1, ""};
  r.exit_code = posereg::test_util::RunPosereg("render " + args, &r.output);
  return r;
}

class RenderCli : public ::testing::Test {
 protected:
  void SetUp() override {
    if (!fs::exists(POSEREG_BIN)) GTEST_SKIP() << "no binary " << POSEREG_BIN;
    dir_ = temp_dir_.path();
  }
  const posereg::test_util::ScopedTempDir temp_dir_{"posereg_cli"};
  std::string dir_;
};

TEST_F(RenderCli, WritesDatasetAndContactSheet) {
  const Result r =
      RunRender("--out=" + dir_ +
                "/ds --classes=car,chair --images_per_class=2 "
                "--size=64 --split=val --seed=3 --quiet --contact_sheet=" +
                dir_ + "/sheet.png");
  ASSERT_EQ(r.exit_code, 0) << r.output;
  EXPECT_NE(r.output.find("\"rendered\": 4"), std::string::npos) << r.output;
  for (const char* cls : {"car", "chair"}) {
    const std::string c = cls;
    EXPECT_TRUE(fs::exists(dir_ + "/ds/Annotations/" + c +
                           "_imagenet/val_imagenet_" + c + "_000001.mat"));
    EXPECT_TRUE(fs::exists(dir_ + "/ds/Images/" + c +
                           "_imagenet/val_imagenet_" + c + "_000001.jpg"));
    EXPECT_TRUE(fs::exists(dir_ + "/ds/Image_sets/" + c + "_imagenet_val.txt"));
    EXPECT_TRUE(fs::exists(dir_ + "/ds/CAD/" + c + ".mat"));
    EXPECT_TRUE(fs::exists(dir_ + "/ds/CAD/" + c + "/10.off"));
  }
  EXPECT_TRUE(fs::exists(dir_ + "/sheet.png"));
  // No temporary files are left behind.
  for (const auto& e : fs::recursive_directory_iterator(dir_))
    EXPECT_EQ(e.path().string().find(".tmp."), std::string::npos) << e.path();
}

// The id format that `render --help` states (in the usage text and at
// --split), with its placeholders filled in, as a regular expression:
// <split>, <source> and <cls> become the values of the run and NNNNNN six
// digits; other characters stand for themselves.
std::string IdPatternToRegex(std::string pattern, const std::string& split,
                             const std::string& source,
                             const std::string& cls) {
  const std::pair<std::string, std::string> fills[] = {
      {"<split>", split}, {"<source>", source}, {"<cls>", cls}};
  for (const auto& [name, value] : fills) {
    for (size_t at; (at = pattern.find(name)) != std::string::npos;) {
      pattern.replace(at, name.size(), value);
    }
  }
  std::string regex;
  for (size_t i = 0; i < pattern.size(); ++i) {
    if (pattern.compare(i, 6, "NNNNNN") == 0) {
      regex += "[0-9]{6}";
      i += 5;
    } else if (std::isalnum(static_cast<unsigned char>(pattern[i])) ||
               pattern[i] == '_') {
      regex += pattern[i];
    } else {
      regex += std::string("\\") + pattern[i];
    }
  }
  return regex;
}

// The text that follows `marker` in `text` up to the first character of
// `stop`, or "" (with a test failure) when `marker` is absent.
std::string TextAfter(const std::string& text, const std::string& marker,
                      const std::string& stop) {
  const size_t at = text.find(marker);
  if (at == std::string::npos) {
    ADD_FAILURE() << "'" << marker << "' not in:\n" << text;
    return "";
  }
  const size_t begin = at + marker.size();
  return text.substr(begin, text.find_first_of(stop, begin) - begin);
}

TEST_F(RenderCli, HelpStatesTheIdsOfTheFilesItWrites) {
  const Result help = RunRender("--help");
  ASSERT_EQ(help.exit_code, 0) << help.output;
  // "Writes Annotations/<cls>_<source>/<id>.mat" in the usage text and
  // "ids are <id>" at --split.
  const std::string usage_id =
      TextAfter(help.output, "Writes Annotations/<cls>_<source>/", ".");
  const std::string split_id = TextAfter(help.output, "ids are ", " ");
  ASSERT_FALSE(usage_id.empty());
  EXPECT_EQ(usage_id, split_id);

  const Result r = RunRender("--out=" + dir_ +
                             "/ds --classes=car --images_per_class=2 "
                             "--size=32 --split=val --quiet");
  ASSERT_EQ(r.exit_code, 0) << r.output;
  const std::regex id(IdPatternToRegex(usage_id, "val", "imagenet", "car"));
  int annotations = 0;
  for (const auto& e :
       fs::directory_iterator(dir_ + "/ds/Annotations/car_imagenet")) {
    ++annotations;
    EXPECT_EQ(e.path().extension(), ".mat") << e.path();
    EXPECT_TRUE(std::regex_match(e.path().stem().string(), id))
        << e.path().filename() << " is not " << usage_id;
  }
  EXPECT_EQ(annotations, 2);
}

TEST_F(RenderCli, FreshContactSheetWithoutDataset) {
  const Result r = RunRender("--contact_sheet=" + dir_ +
                             "/sheet.png --classes=bus "
                             "--sheet_per_class=2 --size=64 --quiet");
  ASSERT_EQ(r.exit_code, 0) << r.output;
  EXPECT_TRUE(fs::exists(dir_ + "/sheet.png"));
}

TEST_F(RenderCli, BadInputIsOneClearLine) {
  Result r = RunRender("--out=" + dir_ + " --sampler=bogus");
  EXPECT_NE(r.exit_code, 0);
  EXPECT_NE(r.output.find("--sampler"), std::string::npos) << r.output;
  EXPECT_NE(r.output.find("bogus"), std::string::npos) << r.output;
  r = RunRender("--out=" + dir_ + " --classes=car,spaceship");
  EXPECT_NE(r.exit_code, 0);
  EXPECT_NE(r.output.find("spaceship"), std::string::npos) << r.output;
  r = RunRender("--out=" + dir_ + " --pose_list=" + dir_ + "/missing.csv");
  EXPECT_NE(r.exit_code, 0);
  EXPECT_NE(r.output.find("missing.csv"), std::string::npos) << r.output;
  EXPECT_FALSE(fs::exists(dir_ + "/Annotations"));
}

// --backgrounds=DIR: the background behind every object is a crop of one of
// the photos. The photos here are two flat colours, pure magenta and pure
// cyan; each draw changes a photo's brightness, contrast, saturation and
// colour cast, so an image's background (mask 0, eroded by 4 px against
// JPEG ringing and anti-aliasing) is judged a photo's when it is flat
// (every channel's standard deviation under 8 grey levels: sensor noise and
// JPEG) and its colour leans towards magenta or cyan (the cosine between
// its deviation from grey and that colour's above 0.9). Procedural clutter
// (gradients, shapes) is never flat.
int ImagesWithAPhotoBackground(const std::string& dataset, int images) {
  // BGR deviations from grey: magenta (255, 0, 255), cyan (255, 255, 0).
  const cv::Vec3d magenta(1, -2, 1), cyan(1, 1, -2);
  int photos = 0;
  for (int k = 0; k < images; ++k) {  // ids are val_imagenet_car_000000, ...
    char name[40];
    std::snprintf(name, sizeof(name), "val_imagenet_car_%06d", k);
    const cv::Mat image =
        cv::imread(dataset + "/Images/car_imagenet/" + name + ".jpg");
    const cv::Mat mask = cv::imread(
        dataset + "/Masks/car_imagenet/" + name + ".png", cv::IMREAD_GRAYSCALE);
    EXPECT_FALSE(image.empty() || mask.empty()) << name;
    if (image.empty() || mask.empty()) continue;
    cv::Mat background = mask == 0;
    cv::erode(background, background, cv::Mat::ones(9, 9, CV_8U));
    EXPECT_GT(cv::countNonZero(background), 1000) << "too little background";
    cv::Scalar mean, sd;
    cv::meanStdDev(image, mean, sd, background);
    const double grey = (mean[0] + mean[1] + mean[2]) / 3;
    const cv::Vec3d chroma(mean[0] - grey, mean[1] - grey, mean[2] - grey);
    auto cosine = [&](const cv::Vec3d& c) {
      return chroma.dot(c) / (cv::norm(chroma) * cv::norm(c) + 1e-9);
    };
    const bool flat = std::max({sd[0], sd[1], sd[2]}) < 8;
    photos += flat && std::max(cosine(magenta), cosine(cyan)) > 0.9;
  }
  return photos;
}

TEST_F(RenderCli, BackgroundsFromPhotoDirectory) {
  fs::create_directories(dir_ + "/photos/sub");
  cv::imwrite(dir_ + "/photos/a.png",
              cv::Mat(120, 200, CV_8UC3, cv::Scalar(255, 0, 255)));
  cv::imwrite(dir_ + "/photos/sub/b.jpg",
              cv::Mat(300, 160, CV_8UC3, cv::Scalar(255, 255, 0)));
  const std::string common =
      " --classes=car --images_per_class=6 --size=96 --split=val --seed=4 "
      "--quiet";
  Result r = RunRender("--out=" + dir_ + "/photo_ds --backgrounds=" + dir_ +
                       "/photos" + common);
  ASSERT_EQ(r.exit_code, 0) << r.output;
  EXPECT_EQ(ImagesWithAPhotoBackground(dir_ + "/photo_ds", 6), 6);
  r = RunRender("--out=" + dir_ + "/procedural_ds" + common);
  ASSERT_EQ(r.exit_code, 0) << r.output;
  EXPECT_EQ(ImagesWithAPhotoBackground(dir_ + "/procedural_ds", 6), 0);

  fs::create_directories(dir_ + "/empty");
  r = RunRender("--out=" + dir_ + "/x --backgrounds=" + dir_ + "/empty" +
                common);
  EXPECT_NE(r.exit_code, 0);
  EXPECT_NE(r.output.find("no .jpg/.png/.bmp images"), std::string::npos)
      << r.output;
  std::FILE* f = std::fopen((dir_ + "/photos/broken.png").c_str(), "w");
  std::fputs("not a png", f);
  std::fclose(f);
  r = RunRender("--out=" + dir_ + "/x --backgrounds=" + dir_ + "/photos" +
                common);
  EXPECT_NE(r.exit_code, 0);
  EXPECT_NE(r.output.find("broken.png"), std::string::npos) << r.output;
  EXPECT_FALSE(fs::exists(dir_ + "/x/Annotations"));
}

}  // namespace
