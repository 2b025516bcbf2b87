#include "src/render/background.h"

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

namespace posereg::render {
namespace {

cv::Scalar RandomColour(Random* rng) {
  // Muted colours dominate real clutter; some saturated ones.
  const double grey = rng->Uniform(20, 230);
  const double sat = rng->Bernoulli(0.3) ? 120 : 50;
  return cv::Scalar(std::clamp(grey + rng->Uniform(-sat, sat), 0.0, 255.0),
                    std::clamp(grey + rng->Uniform(-sat, sat), 0.0, 255.0),
                    std::clamp(grey + rng->Uniform(-sat, sat), 0.0, 255.0));
}

}  // namespace

void DrawRandomShape(cv::Mat* image, Random* rng, const cv::Scalar& colour,
                     double scale) {
  const int w = image->cols, h = image->rows;
  const cv::Point centre(rng->Int(w), rng->Int(h));
  const double size = scale * std::max(w, h) * rng->Uniform(0.05, 0.4);
  switch (rng->Int(5)) {
    case 0: {
      const cv::Point half(static_cast<int>(size * rng->Uniform(0.3, 1)),
                           static_cast<int>(size * rng->Uniform(0.3, 1)));
      cv::rectangle(*image, centre - half, centre + half, colour, cv::FILLED);
      break;
    }
    case 1:
      cv::ellipse(*image, centre,
                  cv::Size(static_cast<int>(size * rng->Uniform(0.3, 1)),
                           static_cast<int>(size * rng->Uniform(0.3, 1))),
                  rng->Uniform(0, 180), 0, 360, colour, cv::FILLED,
                  cv::LINE_AA);
      break;
    case 2: {
      const cv::Point end(
          centre.x + static_cast<int>(rng->Uniform(-2, 2) * size),
          centre.y + static_cast<int>(rng->Uniform(-2, 2) * size));
      cv::line(*image, centre, end, colour,
               std::max(1, static_cast<int>(size * rng->Uniform(0.03, 0.2))),
               cv::LINE_AA);
      break;
    }
    default: {
      std::vector<cv::Point> polygon;
      const int n = rng->Int(3, 7);
      for (int k = 0; k < n; ++k) {
        const double a = 6.283185307179586 * (k + rng->Uniform(0, 0.8)) / n;
        const double r = size * rng->Uniform(0.4, 1.0);
        polygon.emplace_back(centre.x + static_cast<int>(r * std::cos(a)),
                             centre.y + static_cast<int>(r * std::sin(a)));
      }
      cv::fillPoly(*image, std::vector<std::vector<cv::Point>>{polygon}, colour,
                   cv::LINE_AA);
      break;
    }
  }
}

bool BackgroundSource::LoadPhotos(const std::string& directory,
                                  std::string* error) {
  namespace fs = std::filesystem;
  std::error_code ec;
  if (!fs::is_directory(directory, ec)) {
    *error = "backgrounds: not a directory: " + directory;
    return false;
  }
  std::vector<std::string> files;
  for (const auto& entry : fs::recursive_directory_iterator(directory, ec)) {
    if (!entry.is_regular_file()) continue;
    std::string ext = entry.path().extension().string();
    std::transform(ext.begin(), ext.end(), ext.begin(), ::tolower);
    if (ext == ".jpg" || ext == ".jpeg" || ext == ".png" || ext == ".bmp") {
      files.push_back(entry.path().string());
    }
  }
  std::sort(files.begin(), files.end());
  if (files.empty()) {
    *error = "backgrounds: no .jpg/.png/.bmp images in " + directory;
    return false;
  }
  photos_.clear();
  for (const auto& file : files) {
    cv::Mat bgr = cv::imread(file, cv::IMREAD_COLOR);
    if (bgr.empty()) {
      *error = "backgrounds: cannot decode image " + file;
      return false;
    }
    const double s = 512.0 / std::max(bgr.cols, bgr.rows);
    if (s < 1) cv::resize(bgr, bgr, cv::Size(), s, s, cv::INTER_AREA);
    cv::Mat rgb;
    cv::cvtColor(bgr, rgb, cv::COLOR_BGR2RGB);
    photos_.push_back(rgb);
  }
  return true;
}

cv::Mat BackgroundSource::Make(int width, int height, Random* rng) const {
  return photos_.empty() ? MakeProcedural(width, height, rng)
                         : MakeFromPhoto(width, height, rng);
}

cv::Mat BackgroundSource::MakeFromPhoto(int width, int height,
                                        Random* rng) const {
  const cv::Mat& photo = photos_[rng->Int(static_cast<int>(photos_.size()))];
  // A random crop with the output's aspect ratio covering 40-100% of the
  // photo's shorter side, possibly mirrored.
  const double aspect = static_cast<double>(width) / height;
  const double frac = rng->Uniform(0.4, 1.0);
  int crop_h = static_cast<int>(
      frac * std::min<double>(photo.rows, photo.cols / aspect));
  int crop_w = static_cast<int>(crop_h * aspect);
  crop_h = std::max(1, std::min(crop_h, photo.rows));
  crop_w = std::max(1, std::min(crop_w, photo.cols));
  const int x = rng->Int(photo.cols - crop_w + 1);
  const int y = rng->Int(photo.rows - crop_h + 1);
  cv::Mat crop;
  cv::resize(photo(cv::Rect(x, y, crop_w, crop_h)), crop,
             cv::Size(width, height), 0, 0, cv::INTER_AREA);
  if (rng->Bernoulli(0.5)) cv::flip(crop, crop, 1);
  cv::Mat out;
  crop.convertTo(out, CV_32FC3, 1.0 / 255);
  return out;
}

cv::Mat BackgroundSource::MakeProcedural(int width, int height,
                                         Random* rng) const {
  // 1. Low-frequency colour field: a small random grid upsampled smoothly,
  //    on top of a linear gradient.
  const int grid = rng->Int(2, 6);
  cv::Mat small(grid, grid, CV_8UC3);
  const cv::Scalar base = RandomColour(rng);
  for (int i = 0; i < grid; ++i)
    for (int j = 0; j < grid; ++j)
      for (int c = 0; c < 3; ++c)
        small.at<cv::Vec3b>(i, j)[c] = static_cast<uint8_t>(
            std::clamp(base[c] + rng->Uniform(-60, 60), 0.0, 255.0));
  cv::Mat image;
  cv::resize(small, image, cv::Size(width, height), 0, 0, cv::INTER_CUBIC);
  // 2. Clutter: random shapes of random colours, large ones first.
  const int shapes = rng->Int(4, 30);
  for (int k = 0; k < shapes; ++k) {
    DrawRandomShape(&image, rng, RandomColour(rng),
                    1.0 - 0.8 * k / std::max(1, shapes));
  }
  // 3. Horizon-like band with a gradient (ground / wall), sometimes.
  if (rng->Bernoulli(0.5)) {
    const int horizon = static_cast<int>(height * rng->Uniform(0.4, 0.8));
    const cv::Scalar ground = RandomColour(rng);
    cv::Mat band = image.rowRange(horizon, height);
    cv::Mat fill(band.size(), band.type(), ground);
    cv::addWeighted(band, 0.35, fill, 0.65, 0, band);
  }
  // 4. Defocus.
  const double sigma = rng->Uniform(0, 2.5);
  if (sigma > 0.3) cv::GaussianBlur(image, image, cv::Size(0, 0), sigma);
  cv::Mat out;
  image.convertTo(out, CV_32FC3, 1.0 / 255);
  return out;
}

}  // namespace posereg::render
