// Photo backgrounds (src/render/photo_library.h, background.h): which files
// are found, headers and reduced decoding, the bounded cache, the per-draw
// crop and photometric jitter, "auto", and a render over a photo.
#include "src/render/background.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <string>
#include <vector>

#include "src/render/dataset_generator.h"
#include "src/render/photo_library.h"
#include "src/render/procedural_cad.h"
#include "src/render/synthesizer.h"
#include "src/util/atomic_file.h"
#include "tests/fixtures/scoped_temp_dir.h"

namespace posereg::render {
namespace {

namespace fs = std::filesystem;

// Writes a BGR image of `size` filled with `bgr` to `path` (parents made).
std::string WriteImage(const std::string& path, cv::Size size,
                       const cv::Scalar& bgr = cv::Scalar(40, 120, 200)) {
  fs::create_directories(fs::path(path).parent_path());
  EXPECT_TRUE(cv::imwrite(path, cv::Mat(size, CV_8UC3, bgr))) << path;
  return path;
}

void WriteText(const std::string& path, const std::string& text) {
  fs::create_directories(fs::path(path).parent_path());
  std::ofstream(path) << text;
}

TEST(PhotoFiles, FoundRecursivelyOneFilePerResolutionGroup) {
  const test_util::ScopedTempDir dir("photos");
  const std::string root = dir.path();
  // Sorted by path.
  const std::vector<std::string> expected = {
      WriteImage(root + "/a.png", {60, 40}),
      // KDE's layout: <name>/contents/images/<W>x<H>.png and a screenshot;
      // the smallest with shorter side >= 448.
      WriteImage(root + "/kde/Path/contents/images/1280x720.png", {1280, 720}),
      // mate-backgrounds' layout: one image as Elephants.jpg (small here)
      // and Elephants_<W>x<H>.jpg.
      WriteImage(root + "/mate/Elephants_800x600.jpg", {800, 600}),
      WriteImage(root + "/sub/d.jpeg", {50, 50}),
      WriteImage(root + "/sub/deeper/c.bmp", {30, 20}),
  };
  WriteImage(root + "/mate/Elephants.jpg", {200, 150});
  WriteImage(root + "/mate/Elephants_1600x1200.jpg", {1600, 1200});
  WriteImage(root + "/kde/Path/contents/images/640x360.png", {640, 360});
  WriteImage(root + "/kde/Path/contents/images/2560x1440.png", {2560, 1440});
  WriteImage(root + "/kde/Path/contents/screenshot.png", {400, 250});
  WriteText(root + "/sub/notes.txt", "not an image");

  std::vector<std::string> files;
  std::string error;
  ASSERT_TRUE(FindPhotoFiles(root, 448, &files, &error)) << error;
  EXPECT_EQ(files, expected);

  // Every group member too small: the largest is kept.
  files.clear();
  ASSERT_TRUE(FindPhotoFiles(root + "/mate", 2000, &files, &error)) << error;
  EXPECT_EQ(files,
            std::vector<std::string>{root + "/mate/Elephants_1600x1200.jpg"});

  BackgroundSource source;
  ASSERT_TRUE(source.LoadPhotos(root, &error)) << error;
  EXPECT_TRUE(source.uses_photos());
  EXPECT_EQ(source.photo_count(), 5);
  EXPECT_EQ(source.photos()->files(), expected);
}

TEST(PhotoFiles, MissingEmptyOrBrokenIsAnErrorNamingThePath) {
  const test_util::ScopedTempDir dir("photos");
  BackgroundSource source;
  std::string error;
  EXPECT_FALSE(source.LoadPhotos(dir.File("missing"), &error));
  EXPECT_EQ(error, "backgrounds: not a directory: " + dir.File("missing"));
  WriteText(dir.File("empty/readme.txt"), "no images here");
  WriteImage(dir.File("empty/contents/screenshot.png"), {20, 20});
  EXPECT_FALSE(source.LoadPhotos(dir.File("empty"), &error));
  EXPECT_EQ(error,
            "backgrounds: no .jpg/.png/.bmp images in " + dir.File("empty"));
  WriteImage(dir.File("photos/good.jpg"), {40, 30});
  WriteText(dir.File("photos/broken.png"), "not a png");
  EXPECT_FALSE(source.LoadPhotos(dir.File("photos"), &error));
  EXPECT_NE(error.find("cannot decode image " + dir.File("photos/broken.png")),
            std::string::npos)
      << error;
  EXPECT_FALSE(source.uses_photos());  // a failed load keeps procedural
}

TEST(PhotoFiles, ImageSizeFromTheHeader) {
  const test_util::ScopedTempDir dir("photos");
  const cv::Mat image(45, 123, CV_8UC3, cv::Scalar(1, 2, 3));
  ASSERT_TRUE(cv::imwrite(dir.File("a.png"), image));
  ASSERT_TRUE(cv::imwrite(dir.File("b.bmp"), image));
  ASSERT_TRUE(cv::imwrite(dir.File("c.jpg"), image));
  ASSERT_TRUE(
      cv::imwrite(dir.File("d.jpg"), image, {cv::IMWRITE_JPEG_PROGRESSIVE, 1}));
  for (const char* name : {"a.png", "b.bmp", "c.jpg", "d.jpg"}) {
    cv::Size size;
    ASSERT_TRUE(ReadImageSize(dir.File(name), &size)) << name;
    EXPECT_EQ(size, cv::Size(123, 45)) << name;
  }
  WriteText(dir.File("e.jpg"), "\xFF\xD8 truncated");
  cv::Size size;
  EXPECT_FALSE(ReadImageSize(dir.File("e.jpg"), &size));
  EXPECT_FALSE(ReadImageSize(dir.File("missing.png"), &size));
}

TEST(PhotoFiles, DecodedOnceAtTheReducedSizeInRgb) {
  const test_util::ScopedTempDir dir("photos");
  // 2000 x 1200: decoded at 1/2 (shorter side 600 >= 448), then reduced to
  // 448 on the shorter side; BGR blue on disk is RGB (0, 0, 255).
  WriteImage(dir.File("big.jpg"), {2000, 1200}, cv::Scalar(255, 0, 0));
  const cv::Mat big = DecodePhoto(dir.File("big.jpg"), 448);
  ASSERT_EQ(big.type(), CV_8UC3);
  EXPECT_EQ(big.rows, 448);
  EXPECT_EQ(big.cols, 747);  // 2000 * 448 / 1200 = 746.7
  const cv::Vec3b centre = big.at<cv::Vec3b>(224, 373);
  EXPECT_LT(centre[0], 10);
  EXPECT_GT(centre[2], 245);
  // Never enlarged.
  WriteImage(dir.File("small.png"), {300, 200});
  EXPECT_EQ(DecodePhoto(dir.File("small.png"), 448).size(), cv::Size(300, 200));
  EXPECT_TRUE(DecodePhoto(dir.File("missing.jpg"), 448).empty());
}

// Six photos of different random textures, 600 x 450.
std::string WriteTexturedPhotos(const test_util::ScopedTempDir& dir) {
  cv::RNG rng(7);
  for (int k = 0; k < 6; ++k) {
    cv::Mat small(9, 12, CV_8UC3);
    rng.fill(small, cv::RNG::UNIFORM, 0, 256);
    cv::Mat photo;
    cv::resize(small, photo, cv::Size(600, 450), 0, 0, cv::INTER_CUBIC);
    EXPECT_TRUE(cv::imwrite(dir.File("p/" + std::to_string(k) + ".png").c_str(),
                            photo));
  }
  return dir.File("p");
}

TEST(PhotoBackgrounds, CacheBoundDoesNotChangeTheBackgrounds) {
  const test_util::ScopedTempDir dir("photos");
  fs::create_directories(dir.File("p"));
  const std::string photos = WriteTexturedPhotos(dir);
  BackgroundSource all;  // every photo cached at load
  BackgroundOptions one_at_a_time;
  one_at_a_time.photos.cache_bytes = 1;  // at least one photo is kept
  BackgroundSource bounded(one_at_a_time);
  std::string error;
  ASSERT_TRUE(all.LoadPhotos(photos, &error)) << error;
  ASSERT_TRUE(bounded.LoadPhotos(photos, &error)) << error;
  EXPECT_EQ(all.photos()->cached_photos(), 6);
  // 600 x 450 -> 597 x 448 RGB.
  EXPECT_EQ(all.photos()->cached_bytes(), 6 * 597 * 448 * 3);
  for (uint64_t seed = 0; seed < 40; ++seed) {
    util::Random a(seed), b(seed);
    const cv::Mat x = all.Make(64, 48, &a), y = bounded.Make(64, 48, &b);
    ASSERT_EQ(cv::norm(x, y, cv::NORM_INF), 0) << "seed " << seed;
    EXPECT_EQ(a.Next(), b.Next()) << "same draws taken, seed " << seed;
    EXPECT_EQ(bounded.photos()->cached_photos(), 1);
    EXPECT_EQ(bounded.photos()->cached_bytes(), 597 * 448 * 3);
  }
}

TEST(PhotoBackgrounds, DatasetBytesDoNotDependOnTheThreadCount) {
  // Render threads share the photo cache; the images stay those of the
  // seed.
  const test_util::ScopedTempDir dir("photos");
  fs::create_directories(dir.File("p"));
  const std::string photos = WriteTexturedPhotos(dir);
  auto render = [&](const std::string& out, int threads) {
    RenderDatasetOptions o;
    o.out_dir = out;
    o.classes = {5, 6};
    o.images_per_class = 4;
    o.cad_per_class = 4;
    o.seed = 3;
    o.threads = threads;
    o.show_progress = false;
    o.backgrounds_dir = photos;
    o.synth.width = o.synth.height = 64;
    o.synth.occlusion_probability = 0.5;  // occluders draw a photo too
    RenderDatasetStats stats;
    std::string error;
    EXPECT_TRUE(RenderDataset(o, &stats, &error)) << error;
    EXPECT_EQ(stats.rendered, 8);
  };
  render(dir.File("one"), 1);
  render(dir.File("two"), 2);
  int compared = 0;
  for (const auto& e : fs::recursive_directory_iterator(dir.File("one"))) {
    if (!e.is_regular_file() || e.path().extension() != ".jpg") continue;
    std::string a, b;
    ASSERT_TRUE(util::ReadFile(e.path().string(), &a));
    ASSERT_TRUE(util::ReadFile(
        dir.File("two/" + fs::relative(e.path(), dir.File("one")).string()),
        &b));
    EXPECT_TRUE(a == b) << e.path();
    ++compared;
  }
  EXPECT_EQ(compared, 8);
}

// Left half red, right half blue; 800 x 400.
std::string WriteSplitPhoto(const test_util::ScopedTempDir& dir) {
  cv::Mat photo(400, 800, CV_8UC3, cv::Scalar(0, 0, 255));  // BGR red
  photo.colRange(400, 800).setTo(cv::Scalar(255, 0, 0));    // blue
  EXPECT_TRUE(cv::imwrite(dir.File("split/photo.png"), photo));
  return dir.File("split");
}

TEST(PhotoBackgrounds, RandomCropsOfThePhotoMirroredHalfTheTime) {
  const test_util::ScopedTempDir dir("photos");
  fs::create_directories(dir.File("split"));
  BackgroundOptions plain;
  plain.jitter = false;
  BackgroundSource source(plain);
  std::string error;
  ASSERT_TRUE(source.LoadPhotos(WriteSplitPhoto(dir), &error)) << error;
  // A square crop (side 140-400) starts in the blue half in about 1 of 5
  // draws, and ends there in 4 of 5, so its left column is blue in about 1
  // of 5 draws unmirrored and, by that symmetry, 1 of 2 with the mirror.
  int blue_left = 0, both = 0;
  const int draws = 200;
  for (int seed = 0; seed < draws; ++seed) {
    util::Random rng(seed);
    const cv::Mat b = source.Make(32, 32, &rng);
    ASSERT_EQ(b.type(), CV_32FC3);
    ASSERT_EQ(b.size(), cv::Size(32, 32));
    double lo, hi;
    cv::minMaxLoc(b.reshape(1), &lo, &hi);
    EXPECT_GE(lo, 0);
    EXPECT_LE(hi, 1);
    // Every pixel is the photo's: no green, red + blue = 1 (interpolated).
    for (int i = 0; i < 32; ++i) {
      for (int j = 0; j < 32; ++j) {
        const cv::Vec3f p = b.at<cv::Vec3f>(i, j);
        ASSERT_NEAR(p[1], 0, 1e-6);
        ASSERT_NEAR(p[0] + p[2], 1, 2e-2);
      }
    }
    const cv::Scalar left = cv::mean(b.col(0)), right = cv::mean(b.col(31));
    blue_left += left[2] > left[0];
    both += (left[2] > left[0]) != (right[2] > right[0]);
  }
  EXPECT_GT(blue_left, 0.35 * draws);
  EXPECT_LT(blue_left, 0.65 * draws);
  EXPECT_GT(both, 0.05 * draws) << "crops that span the two halves";
}

TEST(PhotoBackgrounds, JitterChangesBrightnessAndColourPerDraw) {
  const test_util::ScopedTempDir dir("photos");
  WriteImage(dir.File("grey/g.png"), {300, 200}, cv::Scalar(128, 128, 128));
  BackgroundOptions plain;
  plain.jitter = false;
  BackgroundSource jittered, fixed(plain);
  std::string error;
  ASSERT_TRUE(jittered.LoadPhotos(dir.File("grey"), &error)) << error;
  ASSERT_TRUE(fixed.LoadPhotos(dir.File("grey"), &error)) << error;
  // Mean grey and the red / blue balance of each draw.
  std::vector<double> grey, balance;
  for (int seed = 0; seed < 100; ++seed) {
    util::Random a(seed), b(seed);
    const cv::Scalar m = cv::mean(jittered.Make(24, 24, &a));
    grey.push_back((m[0] + m[1] + m[2]) / 3);
    balance.push_back(std::log(m[0] / m[2]));
    const cv::Scalar f = cv::mean(fixed.Make(24, 24, &b));
    for (int c = 0; c < 3; ++c) ASSERT_NEAR(f[c], 128 / 255.0, 1e-6);
  }
  auto sd = [](const std::vector<double>& v) {
    double mean = 0, sq = 0;
    for (double x : v) mean += x / v.size();
    for (double x : v) sq += (x - mean) * (x - mean) / v.size();
    return std::sqrt(sq);
  };
  // Brightness exp(U(-0.35, 0.35)) x 0.5: sd ~ 0.1; cast: log ratio of two
  // U(-0.08, 0.08), sd ~ 0.065.
  EXPECT_GT(sd(grey), 0.06);
  EXPECT_GT(sd(balance), 0.04);
  EXPECT_LT(*std::max_element(grey.begin(), grey.end()), 0.8);
  EXPECT_GT(*std::min_element(grey.begin(), grey.end()), 0.3);
}

TEST(PhotoBackgrounds, AutoReadsThePackagesFileLists) {
  const test_util::ScopedTempDir dir("photos");
  const std::string root = dir.path();
  const std::string photo = WriteImage(root + "/bg/x_by_someone.jpg", {40, 30});
  const std::string nature =
      WriteImage(root + "/backgrounds/mate/nature/a.png", {40, 30});
  WriteImage(root + "/backgrounds/mate/abstract/b.png", {40, 30});
  WriteText(root + "/info/lomiri-wallpapers-16.04.list",
            "/.\n" + root + "/bg\n" + photo + "\n" + root +
                "/bg/removed.jpg\n" + root + "/bg/copyright\n");
  WriteText(root + "/info/mate-backgrounds.list",
            root + "/backgrounds/mate/nature/a.png\n" + root +
                "/backgrounds/mate/abstract/b.png\n");
  EXPECT_EQ(AutoPhotoFiles(root + "/info"),
            (std::vector<std::string>{nature, photo}));
  EXPECT_TRUE(AutoPhotoFiles(root + "/nothing_installed").empty());
}

TEST(PhotoBackgrounds, AutoFindsTheInstalledPackages) {
  const std::vector<std::string> files = AutoPhotoFiles();
  if (files.empty()) {
    GTEST_SKIP() << "no photo package installed (lomiri-wallpapers-16.04, "
                    "mate-backgrounds: scripts/install_deps.sh)";
  }
  BackgroundSource source;
  std::string error;
  ASSERT_TRUE(source.LoadPhotos(kAutoBackgrounds, &error)) << error;
  EXPECT_EQ(source.photo_count(), static_cast<int>(files.size()));
  // Both packages: 15 + 12 photos.
  EXPECT_EQ(source.photo_count(), 27);
  // Decoded at the reduced size.
  const auto photo = source.photos()->Photo(0);
  ASSERT_NE(photo, nullptr);
  EXPECT_EQ(std::min(photo->rows, photo->cols), 448);
}

TEST(PhotoBackgrounds, RenderDiffersOutsideTheObjectOnly) {
  const test_util::ScopedTempDir dir("photos");
  // A magenta photo: procedural clutter is never that everywhere.
  WriteImage(dir.File("m/magenta.png"), {400, 300}, cv::Scalar(255, 0, 255));
  BackgroundSource procedural, photo;
  std::string error;
  ASSERT_TRUE(photo.LoadPhotos(dir.File("m"), &error)) << error;
  std::vector<std::vector<Mesh>> cad(12);
  cad[5] = MakeCadSet(5, 4, 1);  // cars
  SynthOptions options;
  options.width = options.height = 96;
  options.noise_sigma = 0;  // the noise follows the background's draws
  const Synthesizer a(cad, &procedural, options), b(cad, &photo, options);
  for (uint64_t seed = 1; seed <= 4; ++seed) {
    const PoseDegrees pose{45.0 * seed, 10, 0};
    const SynthSample x = a.Render(5, pose, seed), y = b.Render(5, pose, seed);
    ASSERT_EQ(cv::norm(x.mask, y.mask, cv::NORM_INF), 0);
    // Inside the silhouette (eroded past the anti-aliased rim) the object's
    // pixels are the same; away from it the backgrounds differ.
    cv::Mat inside = x.mask > 0, outside = x.mask == 0;
    cv::erode(inside, inside, cv::Mat::ones(5, 5, CV_8U));
    cv::erode(outside, outside, cv::Mat::ones(5, 5, CV_8U));
    ASSERT_GT(cv::countNonZero(inside), 200);
    ASSERT_GT(cv::countNonZero(outside), 2000);
    cv::Mat diff;
    cv::absdiff(x.image, y.image, diff);
    std::vector<cv::Mat> channels;
    cv::split(diff, channels);
    for (const cv::Mat& channel : channels) {
      double inside_max;
      cv::minMaxLoc(channel, nullptr, &inside_max, nullptr, nullptr, inside);
      EXPECT_EQ(inside_max, 0) << "seed " << seed;
    }
    const cv::Scalar outside_mean = cv::mean(diff, outside);
    EXPECT_GT(outside_mean[0] + outside_mean[1] + outside_mean[2], 60)
        << "seed " << seed;
    // And the photo's background keeps its hue: green far below red, blue.
    const cv::Scalar bg = cv::mean(y.image, outside);  // BGR
    EXPECT_GT(bg[0] - bg[1], 40) << "seed " << seed;
    EXPECT_GT(bg[2] - bg[1], 40) << "seed " << seed;
  }
}

}  // namespace
}  // namespace posereg::render
