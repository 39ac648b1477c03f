#include "pipeline/common/photos.h"

#include <cstdio>

#include <algorithm>
#include <cmath>

#include "io/atomic_file.h"
#include "io/check.h"
#include "io/digest.h"
#include "io/exif.h"
#include "io/image_io.h"

namespace sparsenvs {
namespace fs = std::filesystem;

std::map<std::string, std::string> PhotoDigests(const std::vector<fs::path>& photos) {
  std::map<std::string, std::string> digests;
  for (const fs::path& p : photos) digests[p.string()] = DigestFile(p);
  return digests;
}

std::vector<fs::path> ListImages(const fs::path& dir) {
  std::error_code ec;
  if (!fs::is_directory(dir, ec)) throw Error(Msg() << dir.string() << ": not a folder of photos");
  std::vector<fs::path> files;
  for (fs::directory_iterator it(dir, ec), end; !ec && it != end; it.increment(ec))
    if (it->is_regular_file() && IsImageFileName(it->path())) files.push_back(it->path());
  if (ec) throw Error(Msg() << dir.string() << ": cannot list the folder (" << ec.message() << ")");
  if (files.empty()) throw Error(Msg() << dir.string() << ": holds no images (.jpg, .jpeg, .png, .tif, .bmp)");
  std::sort(files.begin(), files.end());
  return files;
}

void DownscaleOptions::Check() const {
  if (images.empty()) throw Error("missing --images");
  if (out.empty()) throw Error("missing --out");
  if (max_size < 16) throw Error(Msg() << "--max-size must be at least 16, got " << max_size);
  if (jpeg_quality < 1 || jpeg_quality > 100) throw Error(Msg() << "--jpeg-quality must be 1..100, got " << jpeg_quality);
  if (crop_width < 0 || crop_height < 0 || (crop_width == 0) != (crop_height == 0))
    throw Error(Msg() << "a crop needs both sides positive, got " << crop_width << "x" << crop_height);
  std::error_code ec;
  if (fs::equivalent(images, out, ec)) throw Error("--out must differ from --images: the originals are never overwritten");
}

std::vector<fs::path> DownscalePhotos(const DownscaleOptions& options) {
  const std::vector<fs::path> files = ListImages(options.images);
  std::vector<cv::Mat> photos;
  for (const fs::path& file : files) {
    photos.push_back(LoadImageRgb(file));
    if (options.quarter_turn.count(file.filename().string())) cv::rotate(photos.back(), photos.back(), cv::ROTATE_90_CLOCKWISE);
    const cv::Mat& rgb = photos.back();
    if (rgb.cols < options.crop_width || rgb.rows < options.crop_height)
      throw Error(Msg() << file.string() << ": is " << rgb.cols << "x" << rgb.rows << ", smaller than the crop " << options.crop_width << "x"
                        << options.crop_height);
    if (options.crop_width > 0)
      photos.back() = rgb(cv::Rect((rgb.cols - options.crop_width) / 2, (rgb.rows - options.crop_height) / 2, options.crop_width,
                                   options.crop_height));
  }
  fs::create_directories(options.out);
  std::vector<fs::path> written;
  for (size_t i = 0; i < files.size(); ++i) {
    const cv::Mat& rgb = photos[i];
    const double scale = std::min(1.0, static_cast<double>(options.max_size) / std::max(rgb.cols, rgb.rows));
    const int width = std::max(1, static_cast<int>(std::lround(rgb.cols * scale)));
    const int height = std::max(1, static_cast<int>(std::lround(rgb.rows * scale)));
    if (scale < 1)
      std::fprintf(stderr, "notice: %s is %dx%d; using it at %dx%d (longest side %d)\n", files[i].string().c_str(), rgb.cols, rgb.rows, width,
                   height, options.max_size);
    const std::string bytes = EncodeImageRgb(ResizeArea(rgb, width, height), files[i].extension().string(), 8, options.jpeg_quality);
    // Written under a temporary name, given its EXIF, then renamed: no half-written photo is left.
    const fs::path target = fs::path(options.out) / files[i].filename();
    const fs::path partial = fs::path(options.out) / (".partial-" + files[i].filename().string());
    WriteFileAtomic(partial, bytes);
    CopyExifForResizedImage(files[i], partial, width, height);
    fs::rename(partial, target);
    written.push_back(target);
  }
  return written;
}

}  // namespace sparsenvs
