#include "src/render/background.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <opencv2/imgproc.hpp>
#include <utility>

namespace posereg::render {
namespace {

cv::Scalar RandomColour(util::Random* rng) {
  // Muted colours dominate real clutter; some saturated ones.
  const double grey = rng->Uniform(20, 230);
  const double sat = rng->Bernoulli(0.3) ? 120 : 50;
  return cv::Scalar(std::clamp(grey + rng->Uniform(-sat, sat), 0.0, 255.0),
                    std::clamp(grey + rng->Uniform(-sat, sat), 0.0, 255.0),
                    std::clamp(grey + rng->Uniform(-sat, sat), 0.0, 255.0));
}

}  // namespace

void DrawRandomShape(cv::Mat* image, util::Random* rng,
                     const cv::Scalar& colour, double scale) {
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

bool BackgroundSource::LoadPhotos(const std::string& spec, std::string* error) {
  std::vector<std::string> files;
  if (spec == kAutoBackgrounds) {
    files = AutoPhotoFiles();
    if (files.empty()) {
      std::string packages;
      for (const PhotoPackage& p : AutoPhotoPackages())
        packages += std::string(packages.empty() ? "" : ", ") + p.package;
      std::fprintf(stderr,
                   "backgrounds: auto: no photos installed (Debian packages "
                   "%s; scripts/install_deps.sh installs them), using "
                   "procedural backgrounds\n",
                   packages.c_str());
      photos_.reset();
      return true;
    }
  } else if (!FindPhotoFiles(spec, options_.photos.short_side, &files, error)) {
    return false;
  }
  return LoadPhotoFiles(std::move(files), error);
}

bool BackgroundSource::LoadPhotoFiles(std::vector<std::string> files,
                                      std::string* error) {
  auto library = std::make_shared<PhotoLibrary>(options_.photos);
  if (!library->Load(std::move(files), error)) return false;
  photos_ = std::move(library);
  return true;
}

cv::Mat BackgroundSource::Make(int width, int height, util::Random* rng) const {
  return photos_ ? MakeFromPhoto(width, height, rng)
                 : MakeProcedural(width, height, rng);
}

cv::Mat BackgroundSource::MakeFromPhoto(int width, int height,
                                        util::Random* rng) const {
  // Every draw takes the same random numbers whatever the photo, so that
  // the rest of the sample's stream does not depend on the photo's size.
  const int index = rng->Int(photos_->size());
  const double fraction = rng->Uniform(0.35, 1.0);
  const double u = rng->Uniform(), v = rng->Uniform();
  const bool mirror = rng->Bernoulli(0.5);
  const double brightness = std::exp(rng->Uniform(-0.35, 0.35));  // 0.70-1.42
  const double contrast = std::exp(rng->Uniform(-0.3, 0.3));      // 0.74-1.35
  const double saturation = rng->Uniform(0.5, 1.3);
  double cast[3];  // white balance: +-8% per channel
  for (double& g : cast) g = std::exp(rng->Uniform(-0.08, 0.08));
  const bool defocus = rng->Bernoulli(0.3);
  const double sigma = rng->Uniform(0.5, 2.0);

  const std::shared_ptr<const cv::Mat> photo = photos_->Photo(index);
  if (!photo) return MakeProcedural(width, height, rng);  // file gone since
  // A crop with the output's aspect ratio covering 35-100% of the largest
  // such rectangle in the photo, anywhere in it, possibly mirrored.
  const double aspect = static_cast<double>(width) / height;
  const double largest_h = std::min<double>(photo->rows, photo->cols / aspect);
  const int crop_h =
      std::clamp(static_cast<int>(fraction * largest_h), 1, photo->rows);
  const int crop_w =
      std::clamp(static_cast<int>(crop_h * aspect), 1, photo->cols);
  const int x = std::min(static_cast<int>(u * (photo->cols - crop_w + 1)),
                         photo->cols - crop_w);
  const int y = std::min(static_cast<int>(v * (photo->rows - crop_h + 1)),
                         photo->rows - crop_h);
  cv::Mat crop;
  cv::resize((*photo)(cv::Rect(x, y, crop_w, crop_h)), crop,
             cv::Size(width, height), 0, 0,
             crop_w > width ? cv::INTER_AREA : cv::INTER_LINEAR);
  if (mirror) cv::flip(crop, crop, 1);
  cv::Mat out;
  crop.convertTo(out, CV_32FC3, 1.0 / 255);
  if (!options_.jitter) return out;

  // Photometric jitter, one affine colour map p -> A p + t (RGB):
  //   saturation  p_s = s p + (1 - s) (w.p) 1      (w: Rec. 601 luma)
  //   contrast    p_c = c p_s + (1 - c) L 1        (L: the crop's mean luma)
  //   brightness and colour cast  p' = b diag(g) p_c
  // so A = b c diag(g) (s I + (1 - s) 1 w^T), t = b (1 - c) L diag(g) 1.
  const double w[3] = {0.299, 0.587, 0.114};
  const cv::Scalar mean = cv::mean(out);
  const double luma = w[0] * mean[0] + w[1] * mean[1] + w[2] * mean[2];
  cv::Matx34f affine;
  for (int r = 0; r < 3; ++r) {
    const double gain = brightness * cast[r];
    for (int c = 0; c < 3; ++c) {
      affine(r, c) = static_cast<float>(
          gain * contrast *
          ((r == c ? saturation : 0) + (1 - saturation) * w[c]));
    }
    affine(r, 3) = static_cast<float>(gain * (1 - contrast) * luma);
  }
  cv::transform(out, out, affine);
  cv::min(out, cv::Scalar::all(1.0), out);
  cv::max(out, cv::Scalar::all(0.0), out);
  // Defocus: photos are often taken with the background out of focus.
  if (defocus) cv::GaussianBlur(out, out, cv::Size(0, 0), sigma);
  return out;
}

cv::Mat BackgroundSource::MakeProcedural(int width, int height,
                                         util::Random* rng) const {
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
