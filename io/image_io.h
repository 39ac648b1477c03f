#pragma once
// Image files via OpenCV. In memory an image is CV_32FC3, RGB, values in [0, 1].
//
// Handling of what files contain:
//  - 8-bit is divided by 255, 16-bit by 65535 (other depths are rejected).
//  - grey is replicated to three channels.
//  - RGBA is composited over `background` (white by default, as the NeRF-synthetic scenes expect).
//  - JPEG EXIF orientation is applied, so images are upright, as cameras in other tools see them.
#include <array>
#include <filesystem>
#include <string>
#include <opencv2/core.hpp>

namespace sparsenvs {

struct ImageLoadOptions {
  std::array<float, 3> background{1.f, 1.f, 1.f};  // RGB used under transparent pixels
  int64_t max_pixels = 100'000'000;                  // larger images are refused with an error
};

// Throws sparsenvs::Error naming the file if it is missing, not an image, truncated or too large.
cv::Mat LoadImageRgb(const std::filesystem::path& path, const ImageLoadOptions& options = {});
// A file's bytes decoded by OpenCV with `flags` (cv::IMREAD_*): a header above max_pixels, a
// truncated JPEG and what OpenCV cannot decode (or refuses with an exception) are one Error naming
// `path`.
cv::Mat DecodeImage(const std::string& bytes, const std::filesystem::path& path, int flags, int64_t max_pixels = 100'000'000);
// How ReadImageSize looks at a file: kDecode decodes it (a file that cannot be decoded is refused
// here); kHeader reads a PNG's first 33 bytes only (signature and IHDR: the size, bit depth and colour
// type must be valid and the size within max_pixels), so a PNG damaged after its header is refused
// later, when it is loaded. Other formats are always decoded (a JPEG's EXIF orientation may swap its sides).
enum class ImageCheck { kDecode, kHeader };
// Width and height of the upright image.
cv::Size ReadImageSize(const std::filesystem::path& path, ImageCheck check = ImageCheck::kDecode);
// Area-averaged resize (the downsampling LLFF and NeRF use for their smaller image folders).
cv::Mat ResizeArea(const cv::Mat& image, int width, int height);
// Encodes CV_32FC3 RGB in [0,1] as `extension` (".png", ".jpg", ...), 8 or 16 bits per channel.
std::string EncodeImageRgb(const cv::Mat& rgb, const std::string& extension, int bits = 8, int jpeg_quality = 95);
// Writes 8-bit (or 16-bit when `bits` is 16) PNG/JPEG from CV_32FC3 RGB in [0,1], atomically.
void SaveImageRgb(const std::filesystem::path& path, const cv::Mat& rgb, int bits = 8);
bool IsImageFileName(const std::filesystem::path& path);

}  // namespace sparsenvs
