// Backgrounds behind rendered objects: procedural clutter by default
// (gradient, low-frequency colour noise, random shapes, blur, grain), or
// random crops of photos (a directory, or the installed Debian packages'
// photos with "auto", src/render/photo_library.h), each drawn with its own
// scale, position, mirror, brightness, contrast, saturation, colour cast and
// defocus.
#ifndef POSEREG_SRC_RENDER_BACKGROUND_H_
#define POSEREG_SRC_RENDER_BACKGROUND_H_

#include <memory>
#include <opencv2/core.hpp>
#include <string>
#include <vector>

#include "src/render/photo_library.h"
#include "src/util/random.h"

namespace posereg::render {

struct BackgroundOptions {
  PhotoLibraryOptions photos;
  // Per-draw photometric changes of a photo (brightness, contrast,
  // saturation, colour cast, defocus): a few dozen photos then give many
  // backgrounds, and the network cannot key on their exact colours.
  bool jitter = true;
};

class BackgroundSource {
 public:
  // Procedural backgrounds until LoadPhotos succeeds.
  BackgroundSource() = default;
  explicit BackgroundSource(BackgroundOptions options) : options_(options) {}

  // `spec` is a directory, searched recursively for .jpg, .jpeg, .png and
  // .bmp files (FindPhotoFiles: one file per resolution group, no
  // screenshots), or kAutoBackgrounds ("auto"): the photos of the installed
  // AutoPhotoPackages(); when none is installed, "auto" keeps the
  // procedural backgrounds (true, with a warning on stderr). False with
  // *error naming the directory or file when a directory has no image or
  // an image cannot be read.
  bool LoadPhotos(const std::string& spec, std::string* error);
  // The given files (e.g. AutoPhotoFiles()).
  bool LoadPhotoFiles(std::vector<std::string> files, std::string* error);

  // A width x height background, CV_32FC3, RGB in [0, 1]. Depends only on
  // the generator's state and the photo list (not on what is cached).
  cv::Mat Make(int width, int height, util::Random* rng) const;

  bool uses_photos() const { return photos_ != nullptr; }
  int photo_count() const { return photos_ ? photos_->size() : 0; }
  // Null with procedural backgrounds.
  const PhotoLibrary* photos() const { return photos_.get(); }

 private:
  cv::Mat MakeProcedural(int width, int height, util::Random* rng) const;
  cv::Mat MakeFromPhoto(int width, int height, util::Random* rng) const;

  BackgroundOptions options_;
  // Shared, so that a copy of the source shares the decoded photos.
  std::shared_ptr<const PhotoLibrary> photos_;
};

// Draws random clutter shapes into an 8-bit RGB image (also used for
// occluders).
void DrawRandomShape(cv::Mat* image, util::Random* rng,
                     const cv::Scalar& colour, double scale);

}  // namespace posereg::render

#endif  // POSEREG_SRC_RENDER_BACKGROUND_H_
