#include "io/image_io.h"

#include <optional>

#include <unistd.h>

#include <algorithm>
#include <cctype>
#include <cerrno>
#include <cstdio>
#include <cstring>
#include <fstream>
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

constexpr char kPngSignature[] = "\x89PNG\r\n\x1a\n";

// The big-endian 32-bit number at bytes[i..i+3] (PNG's byte order).
uint64_t BigEndian32(const std::string& bytes, size_t i) {
  uint64_t value = 0;
  for (size_t k = 0; k < 4; ++k) value = value << 8 | static_cast<unsigned char>(bytes[i + k]);
  return value;
}
constexpr size_t kPngHeaderBytes = 33;  // signature (8), IHDR length and type (8), IHDR data (13), CRC (4)

// The first `count` bytes of a file (fewer when it is shorter).
std::string ReadFilePrefix(const std::filesystem::path& path, size_t count) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw Error(Msg() << path.string() << ": cannot open (" << std::strerror(errno) << ")");
  std::string bytes(count, '\0');
  in.read(bytes.data(), static_cast<std::streamsize>(count));
  bytes.resize(static_cast<size_t>(in.gcount()));
  if (bytes.empty()) throw Error(Msg() << path.string() << ": empty file, not an image");
  return bytes;
}

// PNG's CRC-32 (ISO 3309 polynomial, reflected, as in the PNG specification's annex D), bit by bit.
uint32_t PngCrc32(const char* data, size_t size) {
  uint32_t crc = 0xFFFFFFFFu;
  for (size_t i = 0; i < size; ++i) {
    crc ^= static_cast<unsigned char>(data[i]);
    for (int bit = 0; bit < 8; ++bit) crc = (crc >> 1) ^ (0xEDB88320u & (0u - (crc & 1u)));
  }
  return crc ^ 0xFFFFFFFFu;
}

// A PNG's size from its signature and IHDR chunk alone (the PNG specification, section 11.2.2).
cv::Size PngHeaderSize(const std::string& head, const std::filesystem::path& path, int64_t max_pixels) {
  if (head.size() < kPngHeaderBytes || head.compare(8, 8, std::string("\0\0\0\x0dIHDR", 8)) != 0)
    throw Error(Msg() << path.string() << ": truncated or corrupt PNG (no complete IHDR chunk after the signature)");
  auto u8 = [&](size_t i) { return static_cast<unsigned>(static_cast<unsigned char>(head[i])); };
  if (BigEndian32(head, 29) != PngCrc32(head.data() + 12, 17)) throw Error(Msg() << path.string() << ": corrupt PNG header (IHDR checksum mismatch)");
  const uint64_t width = BigEndian32(head, 16), height = BigEndian32(head, 20);
  const unsigned depth = u8(24), colour = u8(25);
  // Allowed bit depths per colour type: grey 1-16, RGB 8/16, palette 1-8, grey+alpha and RGBA 8/16.
  const bool depth_ok = colour == 0 ? (depth == 1 || depth == 2 || depth == 4 || depth == 8 || depth == 16)
                        : colour == 3 ? (depth == 1 || depth == 2 || depth == 4 || depth == 8)
                        : (colour == 2 || colour == 4 || colour == 6) && (depth == 8 || depth == 16);
  if (!depth_ok) throw Error(Msg() << path.string() << ": corrupt PNG header (bit depth " << depth << " with colour type " << colour << ")");
  if (width == 0 || height == 0 || width > INT32_MAX || height > INT32_MAX)
    throw Error(Msg() << path.string() << ": corrupt PNG header (size " << width << "x" << height << ")");
  if (width * height > static_cast<uint64_t>(max_pixels))
    throw Error(Msg() << path.string() << ": header says " << width << "x" << height << ", above the limit of " << max_pixels << " pixels");
  return cv::Size(static_cast<int>(width), static_cast<int>(height));
}

// Width and height as a PNG's IHDR or a JPEG's start-of-frame header states them, read before
// decoding so that a header claiming a huge image is refused without allocating it.
std::optional<cv::Size> HeaderSize(const std::string& bytes) {
  auto u8 = [&](size_t i) { return static_cast<unsigned>(static_cast<unsigned char>(bytes[i])); };
  auto be16 = [&](size_t i) { return u8(i) << 8 | u8(i + 1); };
  if (bytes.size() >= 24 && bytes.compare(0, 8, kPngSignature, 8) == 0 && bytes.compare(12, 4, "IHDR") == 0) {
    const uint64_t w = BigEndian32(bytes, 16), h = BigEndian32(bytes, 20);
    return cv::Size(static_cast<int>(std::min<uint64_t>(w, INT32_MAX)), static_cast<int>(std::min<uint64_t>(h, INT32_MAX)));
  }
  if (!IsJpeg(bytes)) return std::nullopt;
  for (size_t i = 2; i + 9 < bytes.size();) {
    // libjpeg skips bytes that are not a marker ("extraneous bytes before marker") and reads the
    // frame header after them: so does this reader (such a file once passed with an unchecked size).
    if (u8(i) != 0xff) {
      ++i;
      continue;
    }
    const unsigned marker = u8(i + 1);
    if (marker == 0xff) {  // fill byte
      ++i;
      continue;
    }
    if (marker == 0x00) {  // a stuffed zero is no marker: libjpeg discards the pair and reads on (a fuzzer finding)
      i += 2;
      continue;
    }
    if (marker == 0x01 || (marker >= 0xd0 && marker <= 0xd8)) {  // no length field
      i += 2;
      continue;
    }
    const bool is_frame = marker >= 0xc0 && marker <= 0xcf && marker != 0xc4 && marker != 0xc8 && marker != 0xcc;
    if (is_frame) return cv::Size(static_cast<int>(be16(i + 7)), static_cast<int>(be16(i + 5)));
    if (marker == 0xda) return std::nullopt;  // image data before any frame header
    i += 2 + be16(i + 2);
  }
  return std::nullopt;
}

}  // namespace

cv::Mat DecodeImage(const std::string& bytes, const std::filesystem::path& path, int flags, int64_t max_pixels) {
  if (const auto size = HeaderSize(bytes); size && static_cast<int64_t>(size->width) * size->height > max_pixels)
    throw Error(Msg() << path.string() << ": header says " << size->width << "x" << size->height << ", above the limit of " << max_pixels
                      << " pixels");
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

bool IsImageFileName(const std::filesystem::path& path) {
  std::string ext = path.extension().string();
  std::transform(ext.begin(), ext.end(), ext.begin(), [](unsigned char c) { return std::tolower(c); });
  return ext == ".png" || ext == ".jpg" || ext == ".jpeg" || ext == ".tif" || ext == ".tiff" || ext == ".bmp";
}

cv::Mat LoadImageRgb(const std::filesystem::path& path, const ImageLoadOptions& options) {
  // IMREAD_UNCHANGED keeps alpha and 16-bit but ignores EXIF orientation, which only JPEGs carry
  // here: those are decoded with IMREAD_COLOR, which applies it.
  const std::string bytes = ReadImageBytes(path);
  cv::Mat raw = DecodeImage(bytes, path, IsJpeg(bytes) ? cv::IMREAD_COLOR : cv::IMREAD_UNCHANGED, options.max_pixels);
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

cv::Size ReadImageSize(const std::filesystem::path& path, ImageCheck check) {
  const int64_t max_pixels = ImageLoadOptions().max_pixels;
  if (check == ImageCheck::kHeader) {
    const std::string head = ReadFilePrefix(path, kPngHeaderBytes);
    if (head.size() >= 8 && head.compare(0, 8, kPngSignature, 8) == 0) return PngHeaderSize(head, path, max_pixels);
  }
  return DecodeImage(ReadImageBytes(path), path, cv::IMREAD_COLOR, max_pixels).size();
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
