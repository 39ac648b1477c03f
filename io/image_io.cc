#include "io/image_io.h"

#include <unistd.h>

#include <algorithm>
#include <cstdio>
#include <cctype>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <vector>

#include "io/atomic_file.h"
#include "io/check.h"

namespace sparsenvs {
namespace {

std::string ReadImageBytes(const std::filesystem::path& path) {
  std::string bytes = ReadFile(path);
  if (bytes.empty()) throw Error(Msg() << path.string() << ": empty file, not an image");
  return bytes;
}

bool IsJpeg(const std::string& bytes) {
  return bytes.size() > 2 && static_cast<unsigned char>(bytes[0]) == 0xFF && static_cast<unsigned char>(bytes[1]) == 0xD8;
}

// libjpeg decodes a truncated JPEG with a warning and grey filler; refuse it instead. In the
// entropy-coded data 0xFF is always followed by 0x00 or a restart marker, so the last start-of-scan
// marker (FF DA) belongs to the last image in the file and must be followed by an end-of-image (FF D9).
bool JpegIsComplete(const std::string& bytes) {
  const size_t scan = bytes.rfind("\xFF\xDA");
  return scan != std::string::npos && bytes.find("\xFF\xD9", scan) != std::string::npos;
}

// libpng and libjpeg print their complaints to stderr. Capture them while decoding so that the
// user sees one error line from us (quoting the library) instead of stray library output.
class CaptureStderr {
 public:
  CaptureStderr() {
    std::fflush(stderr);
    file_ = std::tmpfile();
    saved_ = file_ ? ::dup(STDERR_FILENO) : -1;
    if (saved_ >= 0) ::dup2(::fileno(file_), STDERR_FILENO);
  }
  ~CaptureStderr() { Restore(); }
  CaptureStderr(const CaptureStderr&) = delete;
  CaptureStderr& operator=(const CaptureStderr&) = delete;
  // Restores stderr and returns the first line written to it meanwhile.
  std::string Restore() {
    std::string first_line;
    if (saved_ >= 0) {
      std::fflush(stderr);
      ::dup2(saved_, STDERR_FILENO);
      ::close(saved_);
      saved_ = -1;
      std::rewind(file_);
      char buffer[256];
      if (std::fgets(buffer, sizeof(buffer), file_)) first_line = buffer;
      while (!first_line.empty() && (first_line.back() == '\n' || first_line.back() == '\r')) first_line.pop_back();
    }
    if (file_) std::fclose(file_);
    file_ = nullptr;
    return first_line;
  }

 private:
  std::FILE* file_ = nullptr;
  int saved_ = -1;
};

cv::Mat Decode(const std::string& bytes, const std::filesystem::path& path, int flags) {
  if (IsJpeg(bytes) && !JpegIsComplete(bytes))
    throw Error(Msg() << path.string() << ": truncated JPEG (no end-of-image marker after the image data)");
  cv::Mat decoded;
  CaptureStderr capture;
  try {
    decoded = cv::imdecode(cv::Mat(1, static_cast<int>(bytes.size()), CV_8U, const_cast<char*>(bytes.data())), flags);
  } catch (const cv::Exception& e) {
    capture.Restore();
    throw Error(Msg() << path.string() << ": cannot decode image (" << e.err << ")");
  }
  const std::string complaint = capture.Restore();
  if (decoded.empty())
    throw Error(Msg() << path.string() << ": cannot decode image ("
                      << (complaint.empty() ? "unknown format, truncated or corrupt" : complaint) << ")");
  // libjpeg decodes corrupt data with a warning and filler pixels: treat that as corrupt too.
  if (IsJpeg(bytes) && complaint.find("Corrupt JPEG") != std::string::npos)
    throw Error(Msg() << path.string() << ": corrupt JPEG (" << complaint << ")");
  return decoded;
}

}  // namespace

bool IsImageFileName(const std::filesystem::path& path) {
  std::string ext = path.extension().string();
  std::transform(ext.begin(), ext.end(), ext.begin(), [](unsigned char c) { return std::tolower(c); });
  return ext == ".png" || ext == ".jpg" || ext == ".jpeg" || ext == ".tif" || ext == ".tiff" || ext == ".bmp";
}

cv::Mat LoadImageRgb(const std::filesystem::path& path, const ImageLoadOptions& options) {
  // IMREAD_UNCHANGED keeps alpha and 16-bit but ignores EXIF orientation, which only JPEGs carry
  // here: those are decoded with IMREAD_COLOR, which applies it.
  const std::string bytes = ReadImageBytes(path);
  cv::Mat raw = Decode(bytes, path, IsJpeg(bytes) ? cv::IMREAD_COLOR : cv::IMREAD_UNCHANGED);
  if (static_cast<int64_t>(raw.total()) > options.max_pixels)
    throw Error(Msg() << path.string() << ": image is " << raw.cols << "x" << raw.rows << ", above the limit of " << options.max_pixels << " pixels");
  double scale = 0;
  switch (raw.depth()) {
    case CV_8U: scale = 1.0 / 255.0; break;
    case CV_16U: scale = 1.0 / 65535.0; break;
    default: throw Error(Msg() << path.string() << ": unsupported pixel depth (only 8- and 16-bit images are read)");
  }
  cv::Mat values;
  raw.convertTo(values, CV_32F, scale);
  cv::Mat rgb;
  switch (values.channels()) {
    case 1: cv::cvtColor(values, rgb, cv::COLOR_GRAY2RGB); break;
    case 3: cv::cvtColor(values, rgb, cv::COLOR_BGR2RGB); break;
    case 4: {
      cv::Mat rgba;
      cv::cvtColor(values, rgba, cv::COLOR_BGRA2RGBA);
      rgb.create(rgba.size(), CV_32FC3);
      rgba.forEach<cv::Vec4f>([&](const cv::Vec4f& p, const int* pos) {
        const float a = p[3];
        cv::Vec3f& out = rgb.at<cv::Vec3f>(pos[0], pos[1]);
        for (int c = 0; c < 3; ++c) out[c] = p[c] * a + options.background[c] * (1 - a);
      });
      break;
    }
    default: throw Error(Msg() << path.string() << ": unsupported channel count " << values.channels());
  }
  return rgb;
}

cv::Size ReadImageSize(const std::filesystem::path& path) {
  return Decode(ReadImageBytes(path), path, cv::IMREAD_COLOR).size();
}

cv::Mat ResizeArea(const cv::Mat& image, int width, int height) {
  if (image.cols == width && image.rows == height) return image.clone();
  cv::Mat out;
  cv::resize(image, out, cv::Size(width, height), 0, 0, cv::INTER_AREA);
  return out;
}

std::string EncodeImageRgb(const cv::Mat& rgb, const std::string& extension, int bits, int jpeg_quality) {
  SNV_CHECK_EQ(rgb.type(), CV_32FC3);
  SNV_CHECK(bits == 8 || bits == 16) << bits;
  cv::Mat bgr;
  cv::cvtColor(rgb, bgr, cv::COLOR_RGB2BGR);
  cv::Mat quantised;
  bgr.convertTo(quantised, bits == 8 ? CV_8U : CV_16U, bits == 8 ? 255.0 : 65535.0);  // rounds and saturates
  std::vector<uchar> buffer;
  if (!cv::imencode(extension, quantised, buffer, {cv::IMWRITE_JPEG_QUALITY, jpeg_quality}))
    throw Error(Msg() << "cannot encode a " << rgb.cols << "x" << rgb.rows << " image as " << extension);
  return std::string(buffer.begin(), buffer.end());
}

void SaveImageRgb(const std::filesystem::path& path, const cv::Mat& rgb, int bits) {
  const std::string ext = path.extension().string();
  WriteFileAtomic(path, EncodeImageRgb(rgb, ext.empty() ? ".png" : ext, bits));
}

}  // namespace sparsenvs
