#include "src/render/photo_library.h"

#include <algorithm>
#include <array>
#include <cctype>
#include <filesystem>
#include <fstream>
#include <map>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <regex>
#include <utility>

namespace posereg::render {
namespace {

namespace fs = std::filesystem;

std::string LowerExtension(const fs::path& path) {
  std::string ext = path.extension().string();
  std::transform(ext.begin(), ext.end(), ext.begin(),
                 [](unsigned char c) { return std::tolower(c); });
  return ext;
}

bool IsImageFile(const fs::path& path) {
  const std::string ext = LowerExtension(path);
  return ext == ".jpg" || ext == ".jpeg" || ext == ".png" || ext == ".bmp";
}

bool IsJpeg(const fs::path& path) {
  const std::string ext = LowerExtension(path);
  return ext == ".jpg" || ext == ".jpeg";
}

uint32_t BigEndian(const unsigned char* p, int bytes) {
  uint32_t v = 0;
  for (int i = 0; i < bytes; ++i) v = (v << 8) | p[i];
  return v;
}

// JPEG: markers FF xx from SOI on; the frame header SOFn (C0-CF except DHT
// C4, JPG C8, DAC CC) holds precision (1 byte), height, width (2 bytes
// each, big-endian). Every other marker segment but the standalone ones
// (RSTn D0-D7, TEM 01) starts with its 2-byte length, which counts itself.
bool ReadJpegSize(std::ifstream& in, cv::Size* size) {
  unsigned char b[8];
  if (!in.read(reinterpret_cast<char*>(b), 2) || b[0] != 0xFF || b[1] != 0xD8)
    return false;
  for (;;) {
    int c = in.get();
    if (c != 0xFF) return false;
    while (c == 0xFF) c = in.get();                        // fill bytes
    if (c == EOF || c == 0xD9 || c == 0xDA) return false;  // EOI, scan: no SOF
    const int marker = c;
    if (marker == 0x01 || (marker >= 0xD0 && marker <= 0xD7)) continue;
    if (!in.read(reinterpret_cast<char*>(b), 2)) return false;
    const uint32_t length = BigEndian(b, 2);
    if (length < 2) return false;
    const bool sof = marker >= 0xC0 && marker <= 0xCF && marker != 0xC4 &&
                     marker != 0xC8 && marker != 0xCC;
    if (sof) {
      if (length < 7 || !in.read(reinterpret_cast<char*>(b), 5)) return false;
      *size = cv::Size(static_cast<int>(BigEndian(b + 3, 2)),
                       static_cast<int>(BigEndian(b + 1, 2)));
      return size->width > 0 && size->height > 0;
    }
    in.seekg(length - 2, std::ios::cur);
  }
}

// PNG: the 8-byte signature, then the IHDR chunk (length, "IHDR", width,
// height, big-endian).
bool ReadPngSize(std::ifstream& in, cv::Size* size) {
  static constexpr unsigned char kSignature[8] = {0x89, 'P',  'N',  'G',
                                                  '\r', '\n', 0x1A, '\n'};
  unsigned char b[24];
  if (!in.read(reinterpret_cast<char*>(b), 24) ||
      !std::equal(kSignature, kSignature + 8, b) ||
      std::string(reinterpret_cast<char*>(b + 12), 4) != "IHDR")
    return false;
  *size = cv::Size(static_cast<int>(BigEndian(b + 16, 4)),
                   static_cast<int>(BigEndian(b + 20, 4)));
  return size->width > 0 && size->height > 0;
}

// BMP: "BM", then at offset 18 the info header's width and height (int32,
// little-endian; a negative height is a top-down bitmap).
bool ReadBmpSize(std::ifstream& in, cv::Size* size) {
  unsigned char b[26];
  if (!in.read(reinterpret_cast<char*>(b), 26) || b[0] != 'B' || b[1] != 'M')
    return false;
  auto little = [&](int at) {
    return static_cast<int32_t>(uint32_t(b[at]) | uint32_t(b[at + 1]) << 8 |
                                uint32_t(b[at + 2]) << 16 |
                                uint32_t(b[at + 3]) << 24);
  };
  *size = cv::Size(little(18), std::abs(little(22)));
  return size->width > 0 && size->height > 0;
}

// "Elephants_3840x2160.jpg" and "Elephants.jpg" name one image at two
// resolutions, as do "1920x1080.png" and "5120x2880.png" in one folder: the
// key is the directory and the name without a "<W>x<H>" suffix.
std::string ResolutionGroupKey(const fs::path& path) {
  static const std::regex kSizeSuffix("[_-]?[0-9]+x[0-9]+$");
  return path.parent_path().string() + "/" +
         std::regex_replace(path.stem().string(), kSizeSuffix, "") + "|" +
         LowerExtension(path);
}

}  // namespace

const std::vector<PhotoPackage>& AutoPhotoPackages() {
  static const std::vector<PhotoPackage> packages = {
      {"lomiri-wallpapers-16.04", ""},
      {"mate-backgrounds", "/backgrounds/mate/nature/"},
  };
  return packages;
}

std::vector<std::string> AutoPhotoFiles(const std::string& dpkg_info_dir) {
  std::vector<std::string> files;
  for (const PhotoPackage& p : AutoPhotoPackages()) {
    std::ifstream list(dpkg_info_dir + "/" + p.package + ".list");
    for (std::string line; std::getline(list, line);) {
      std::error_code ec;
      if (IsImageFile(line) &&
          line.find(p.path_contains) != std::string::npos &&
          fs::is_regular_file(line, ec))
        files.push_back(line);
    }
  }
  std::sort(files.begin(), files.end());
  files.erase(std::unique(files.begin(), files.end()), files.end());
  return files;
}

bool FindPhotoFiles(const std::string& directory, int short_side,
                    std::vector<std::string>* files, std::string* error) {
  std::error_code ec;
  if (!fs::is_directory(directory, ec)) {
    *error = "backgrounds: not a directory: " + directory;
    return false;
  }
  // Resolution groups, each with its members' sizes (0 x 0 if unreadable:
  // Load reports those files).
  std::map<std::string, std::vector<std::pair<std::string, cv::Size>>> groups;
  for (auto it = fs::recursive_directory_iterator(
           directory, fs::directory_options::skip_permission_denied, ec);
       it != fs::recursive_directory_iterator(); it.increment(ec)) {
    if (ec) break;
    const fs::path& path = it->path();
    if (!it->is_regular_file(ec) || !IsImageFile(path) ||
        path.stem() == "screenshot")
      continue;
    cv::Size size(0, 0);
    ReadImageSize(path.string(), &size);
    groups[ResolutionGroupKey(path)].emplace_back(path.string(), size);
  }
  files->clear();
  for (auto& [key, members] : groups) {
    if (members.size() == 1) {
      files->push_back(members[0].first);
      continue;
    }
    // Smallest with shorter side >= short_side, else the largest.
    auto pixels = [](const cv::Size& s) { return int64_t{s.width} * s.height; };
    std::sort(members.begin(), members.end(),
              [&](const auto& a, const auto& b) {
                return pixels(a.second) != pixels(b.second)
                           ? pixels(a.second) < pixels(b.second)
                           : a.first < b.first;
              });
    const auto big_enough =
        std::find_if(members.begin(), members.end(), [&](const auto& m) {
          return std::min(m.second.width, m.second.height) >= short_side;
        });
    files->push_back(big_enough != members.end() ? big_enough->first
                                                 : members.back().first);
  }
  std::sort(files->begin(), files->end());
  if (files->empty()) {
    *error = "backgrounds: no .jpg/.png/.bmp images in " + directory;
    return false;
  }
  return true;
}

bool ReadImageSize(const std::string& path, cv::Size* size) {
  std::ifstream in(path, std::ios::binary);
  if (!in) return false;
  const std::string ext = LowerExtension(path);
  if (ext == ".jpg" || ext == ".jpeg") return ReadJpegSize(in, size);
  if (ext == ".png") return ReadPngSize(in, size);
  if (ext == ".bmp") return ReadBmpSize(in, size);
  return false;
}

cv::Mat DecodePhoto(const std::string& path, int short_side) {
  int flags = cv::IMREAD_COLOR;
  cv::Size size;
  if (IsJpeg(path) && ReadImageSize(path, &size)) {
    // libjpeg rounds a scaled dimension up: ceil(side / k).
    const int side = std::min(size.width, size.height);
    for (const auto& [k, flag] : std::array<std::pair<int, int>, 3>{
             {{8, cv::IMREAD_REDUCED_COLOR_8},
              {4, cv::IMREAD_REDUCED_COLOR_4},
              {2, cv::IMREAD_REDUCED_COLOR_2}}}) {
      if ((side + k - 1) / k >= short_side) {
        flags = flag;
        break;
      }
    }
  }
  cv::Mat bgr = cv::imread(path, flags);
  if (bgr.empty()) return bgr;
  const double scale =
      static_cast<double>(short_side) / std::min(bgr.cols, bgr.rows);
  if (scale < 1) {
    cv::Mat reduced;
    // Both sides from the one scale, rounded, at least one pixel.
    const cv::Size target(
        std::max(1, static_cast<int>(std::lround(bgr.cols * scale))),
        std::max(1, static_cast<int>(std::lround(bgr.rows * scale))));
    cv::resize(bgr, reduced, target, 0, 0, cv::INTER_AREA);
    bgr = reduced;
  }
  cv::Mat rgb;
  cv::cvtColor(bgr, rgb, cv::COLOR_BGR2RGB);
  return rgb;
}

PhotoLibrary::PhotoLibrary(PhotoLibraryOptions options) : options_(options) {}

bool PhotoLibrary::Load(std::vector<std::string> files, std::string* error) {
  std::lock_guard<std::mutex> lock(mutex_);
  files_ = std::move(files);
  cached_.assign(files_.size(), nullptr);
  position_.assign(files_.size(), recent_.end());
  recent_.clear();
  bytes_ = 0;
  if (files_.empty()) {
    *error = "backgrounds: no photos to load";
    return false;
  }
  bool full = false;
  for (size_t i = 0; i < files_.size(); ++i) {
    cv::Size size;
    if (!ReadImageSize(files_[i], &size)) {
      *error = "backgrounds: cannot decode image " + files_[i] +
               " (unreadable .jpg/.png/.bmp header)";
      return false;
    }
    if (full) continue;
    auto photo = std::make_shared<const cv::Mat>(
        DecodePhoto(files_[i], options_.short_side));
    if (photo->empty()) {
      *error = "backgrounds: cannot decode image " + files_[i];
      return false;
    }
    const int64_t bytes = static_cast<int64_t>(photo->total() * 3);
    if (bytes_ > 0 && bytes_ + bytes > options_.cache_bytes) {
      full = true;  // the rest is decoded when drawn
      continue;
    }
    InsertLocked(static_cast<int>(i), std::move(photo));
  }
  return true;
}

std::shared_ptr<const cv::Mat> PhotoLibrary::Photo(int index) const {
  {
    std::lock_guard<std::mutex> lock(mutex_);
    if (cached_[index]) {
      recent_.splice(recent_.begin(), recent_, position_[index]);
      return cached_[index];
    }
  }
  // Decoded outside the lock (tens of milliseconds); two threads may both
  // decode one photo, to the same pixels, and the first insert wins.
  auto photo = std::make_shared<const cv::Mat>(
      DecodePhoto(files_[index], options_.short_side));
  if (photo->empty()) return nullptr;
  std::lock_guard<std::mutex> lock(mutex_);
  if (cached_[index]) return cached_[index];
  InsertLocked(index, photo);
  return photo;
}

void PhotoLibrary::InsertLocked(int index,
                                std::shared_ptr<const cv::Mat> photo) const {
  bytes_ += static_cast<int64_t>(photo->total() * photo->elemSize());
  cached_[index] = std::move(photo);
  recent_.push_front(index);
  position_[index] = recent_.begin();
  while (bytes_ > options_.cache_bytes && recent_.size() > 1) {
    const int oldest = recent_.back();
    recent_.pop_back();
    bytes_ -= static_cast<int64_t>(cached_[oldest]->total() *
                                   cached_[oldest]->elemSize());
    cached_[oldest].reset();  // renders still holding it keep their copy
    position_[oldest] = recent_.end();
  }
}

int64_t PhotoLibrary::cached_bytes() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return bytes_;
}

int PhotoLibrary::cached_photos() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return static_cast<int>(recent_.size());
}

}  // namespace posereg::render
