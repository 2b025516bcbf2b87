// Background photographs for the renderer: which files (a directory, or the
// photos of the Debian packages scripts/install_deps.sh installs), decoded
// once at a reduced size, and kept in a memory-bounded cache.
//
// Wallpaper photos are 2-16 megapixels; a background is at most a few
// hundred pixels wide. Decoding a JPEG at 1/2, 1/4 or 1/8 scale (libjpeg's
// DCT scaling, OpenCV's IMREAD_REDUCED_*) costs a fraction of a full decode,
// and the decoded photo is then reduced to `short_side` pixels on its
// shorter side, so a 13-megapixel photo takes 1 MB instead of 39 MB.
#ifndef POSEREG_SRC_RENDER_PHOTO_LIBRARY_H_
#define POSEREG_SRC_RENDER_PHOTO_LIBRARY_H_

#include <cstdint>
#include <list>
#include <memory>
#include <mutex>
#include <opencv2/core.hpp>
#include <string>
#include <vector>

namespace posereg::render {

// The value of --backgrounds that selects the installed packages' photos.
inline constexpr char kAutoBackgrounds[] = "auto";

// A Debian package that ships photographs, and the part of its file list
// that is photographs (a substring of the path; empty: every image).
struct PhotoPackage {
  const char* package;
  const char* path_contains;
};

// lomiri-wallpapers-16.04 (15 images, 13 of them photographs of indoor and
// outdoor scenes) and mate-backgrounds' nature/ folder (12 photographs);
// docs/render.md has the licences.
const std::vector<PhotoPackage>& AutoPhotoPackages();

// The images (.jpg, .jpeg, .png, .bmp) that the installed
// AutoPhotoPackages() own, read from dpkg's file lists
// <dpkg_info_dir>/<package>.list, sorted; empty when none is installed.
std::vector<std::string> AutoPhotoFiles(
    const std::string& dpkg_info_dir = "/var/lib/dpkg/info");

// The images under `directory` and its subdirectories, sorted by path.
// KDE wallpaper folders (<name>/contents/images/<W>x<H>.jpg) hold one photo
// at several resolutions and a screenshot.*: there only the smallest
// resolution whose shorter side is at least `short_side` is kept (else the
// largest), and screenshots are skipped, so each photo counts once. False
// with *error naming the directory when it is not one or has no image.
bool FindPhotoFiles(const std::string& directory, int short_side,
                    std::vector<std::string>* files, std::string* error);

// Width and height from the file's header (JPEG SOF, PNG IHDR, BMP info
// header) without decoding it; false when the header is not readable.
bool ReadImageSize(const std::string& path, cv::Size* size);

// Decodes `path` into CV_8UC3 RGB with its shorter side reduced to
// `short_side` (never enlarged); JPEGs are decoded at the largest DCT scale
// 1/2^k that keeps the shorter side >= short_side. Empty when it cannot be
// decoded.
cv::Mat DecodePhoto(const std::string& path, int short_side);

struct PhotoLibraryOptions {
  // Shorter side of the kept photos: twice the default 224-pixel render,
  // so that the smallest background crops (35% of it) are enlarged at most
  // 1.4x there.
  int short_side = 448;
  // Memory bound of the decoded photos. The 27 auto photos take ~30 MB at
  // short_side 448; a large directory (e.g. SUN397) is decoded on demand,
  // the least recently used photos dropped.
  int64_t cache_bytes = int64_t{512} << 20;
};

// A list of photo files with their decoded, reduced images in an LRU cache
// of at most cache_bytes (and at least one photo). Thread-safe: Photo() may
// be called from every render thread. What a photo decodes to does not
// depend on the cache, so renders do not either.
class PhotoLibrary {
 public:
  explicit PhotoLibrary(PhotoLibraryOptions options = {});

  // Checks every file's header (an unreadable one is an error naming it)
  // and decodes the photos in order while they fit in the cache.
  bool Load(std::vector<std::string> files, std::string* error);

  int size() const { return static_cast<int>(files_.size()); }
  const std::vector<std::string>& files() const { return files_; }
  const PhotoLibraryOptions& options() const { return options_; }

  // Photo `index` (CV_8UC3 RGB), decoded now if it is not in the cache;
  // null if it cannot be decoded.
  std::shared_ptr<const cv::Mat> Photo(int index) const;

  // Bytes and photos held by the cache now.
  int64_t cached_bytes() const;
  int cached_photos() const;

 private:
  // Inserts a decoded photo as the most recently used and evicts the least
  // recently used ones beyond the bound (never `index` itself). Needs mutex_.
  void InsertLocked(int index, std::shared_ptr<const cv::Mat> photo) const;

  PhotoLibraryOptions options_;
  std::vector<std::string> files_;
  mutable std::mutex mutex_;
  mutable std::vector<std::shared_ptr<const cv::Mat>> cached_;  // by index
  mutable std::list<int> recent_;  // cached indices, most recent first
  mutable std::vector<std::list<int>::iterator> position_;  // in recent_
  mutable int64_t bytes_ = 0;
};

}  // namespace posereg::render

#endif  // POSEREG_SRC_RENDER_PHOTO_LIBRARY_H_
