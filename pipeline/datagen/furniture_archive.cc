#include "pipeline/datagen/furniture_archive.h"

#include <algorithm>
#include <cctype>
#include <opencv2/imgproc.hpp>

namespace sparsenvs::furniture_internal {
namespace fs = std::filesystem;

std::string Lower(std::string s) {
  std::transform(s.begin(), s.end(), s.begin(), [](unsigned char c) { return static_cast<char>(std::tolower(c)); });
  return s;
}

bool IsImageName(const std::string& name) {
  const std::string ext = Lower(fs::path(name).extension().string());
  return ext == ".jpg" || ext == ".jpeg" || ext == ".png" || ext == ".bmp";
}

cv::Mat DecodeTexture(const cv::Mat& decoded) {
  if (decoded.empty()) return {};
  cv::Mat bgr;
  if (decoded.channels() == 4) cv::cvtColor(decoded, bgr, cv::COLOR_BGRA2BGR);
  else if (decoded.channels() == 1) cv::cvtColor(decoded, bgr, cv::COLOR_GRAY2BGR);
  else bgr = decoded;
  const int longer = std::max(bgr.cols, bgr.rows);
  if (longer > kMaxTextureSize) {
    const double f = static_cast<double>(kMaxTextureSize) / longer;
    cv::resize(bgr, bgr, cv::Size(), f, f, cv::INTER_AREA);
  }
  cv::Mat rgb;
  cv::cvtColor(bgr, rgb, cv::COLOR_BGR2RGB);
  rgb.convertTo(rgb, CV_32FC3, bgr.depth() == CV_16U ? 1.0 / 65535 : 1.0 / 255);
  return rgb;
}

fs::path FindTexture(const fs::path& folder, std::string name) {
  std::replace(name.begin(), name.end(), '\\', '/');
  if (fs::exists(folder / name)) return folder / name;
  const std::string wanted = Lower(fs::path(name).filename().string());
  for (const auto& entry : fs::recursive_directory_iterator(folder))
    if (entry.is_regular_file() && Lower(entry.path().filename().string()) == wanted) return entry.path();
  return {};
}

}  // namespace sparsenvs::furniture_internal
