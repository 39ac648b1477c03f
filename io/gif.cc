#include "io/gif.h"

#include <algorithm>
#include <cmath>
#include <unordered_map>

#include "io/atomic_file.h"
#include "io/check.h"

namespace sparsenvs {
namespace {

constexpr int kLevels[3] = {6, 7, 6};  // R, G, B
constexpr int kMaxCodes = 4096;        // GIF's 12-bit code limit

// 4 x 4 Bayer matrix: thresholds (m + 0.5) / 16 spread evenly over [0, 1).
constexpr int kBayer[4][4] = {{0, 8, 2, 10}, {12, 4, 14, 6}, {3, 11, 1, 9}, {15, 7, 13, 5}};

// Codes of varying width packed least significant bit first, as GIF stores them.
class BitWriter {
 public:
  void Put(int code, int width) {
    buffer_ |= static_cast<uint32_t>(code) << bits_;
    bits_ += width;
    while (bits_ >= 8) {
      bytes_.push_back(static_cast<char>(buffer_ & 0xff));
      buffer_ >>= 8;
      bits_ -= 8;
    }
  }
  std::string Finish() {
    if (bits_ > 0) bytes_.push_back(static_cast<char>(buffer_ & 0xff));
    buffer_ = 0, bits_ = 0;
    return std::move(bytes_);
  }

 private:
  std::string bytes_;
  uint32_t buffer_ = 0;
  int bits_ = 0;
};

void PutU16(std::string* out, int v) {
  out->push_back(static_cast<char>(v & 0xff));
  out->push_back(static_cast<char>((v >> 8) & 0xff));
}

}  // namespace

std::vector<std::array<uint8_t, 3>> GifPalette() {
  std::vector<std::array<uint8_t, 3>> palette(256, {0, 0, 0});
  for (int r = 0; r < kLevels[0]; ++r)
    for (int g = 0; g < kLevels[1]; ++g)
      for (int b = 0; b < kLevels[2]; ++b) {
        auto level = [](int q, int levels) { return static_cast<uint8_t>(std::lround(255.0 * q / (levels - 1))); };
        palette[(r * kLevels[1] + g) * kLevels[2] + b] = {level(r, kLevels[0]), level(g, kLevels[1]), level(b, kLevels[2])};
      }
  return palette;
}

cv::Mat QuantizeForGif(const cv::Mat& rgb) {
  SNV_CHECK(rgb.type() == CV_32FC3) << "type " << rgb.type();
  cv::Mat indices(rgb.size(), CV_8UC1);
  for (int y = 0; y < rgb.rows; ++y)
    for (int x = 0; x < rgb.cols; ++x) {
      const cv::Vec3f& p = rgb.at<cv::Vec3f>(y, x);
      const float threshold = (kBayer[y % 4][x % 4] + 0.5f) / 16.f;
      int q[3];
      for (int c = 0; c < 3; ++c) {
        const float v = std::isfinite(p[c]) ? std::clamp(p[c], 0.f, 1.f) : 0.f;
        q[c] = std::min(kLevels[c] - 1, static_cast<int>(std::floor(v * (kLevels[c] - 1) + threshold)));
      }
      indices.at<uint8_t>(y, x) = static_cast<uint8_t>((q[0] * kLevels[1] + q[1]) * kLevels[2] + q[2]);
    }
  return indices;
}

std::string GifLzw(const std::vector<uint8_t>& indices, int min_code_size) {
  SNV_CHECK(min_code_size >= 2 && min_code_size <= 8) << min_code_size;
  SNV_CHECK(!indices.empty());
  const int clear = 1 << min_code_size, end = clear + 1;
  std::unordered_map<uint32_t, int> table;  // (prefix code << 8 | next index) -> code
  int width = min_code_size + 1, next = clear + 2;
  BitWriter out;
  out.Put(clear, width);
  // A decoder adds each entry one code later than the encoder, so the width grows once the entry
  // count passes 2^width (not when it reaches it); the last code before the end code counts too.
  auto emit = [&](int code, bool is_last) {
    out.Put(code, width);
    ++next;
    if (next > (1 << width) && width < 12) ++width;
    if (next == kMaxCodes && !is_last) {
      out.Put(clear, width);
      table.clear();
      width = min_code_size + 1, next = clear + 2;
    }
  };
  int prefix = indices[0];
  SNV_CHECK(prefix < clear) << "index " << prefix;
  for (size_t i = 1; i < indices.size(); ++i) {
    const int k = indices[i];
    SNV_CHECK(k < clear) << "index " << k;
    const uint32_t key = static_cast<uint32_t>(prefix) << 8 | static_cast<uint32_t>(k);
    if (const auto it = table.find(key); it != table.end()) {
      prefix = it->second;
      continue;
    }
    table.emplace(key, next);  // the code `emit` is about to count
    emit(prefix, false);
    prefix = k;
  }
  emit(prefix, true);
  out.Put(end, width);
  return out.Finish();
}

void WriteAnimatedGif(const std::filesystem::path& path, const std::vector<cv::Mat>& frames, int delay_centiseconds) {
  SNV_CHECK(!frames.empty());
  const int width = frames.front().cols, height = frames.front().rows;
  if (width > 65535 || height > 65535) throw Error(Msg() << path.string() << ": " << width << "x" << height << " is too large for a GIF");
  std::string gif = "GIF89a";
  PutU16(&gif, width);
  PutU16(&gif, height);
  gif += '\xf7';  // global colour table of 2^(7+1) entries, 8 bits per primary
  gif += '\0';    // background colour index
  gif += '\0';    // pixel aspect ratio: unspecified
  for (const auto& rgb : GifPalette()) gif.append(reinterpret_cast<const char*>(rgb.data()), 3);
  gif += std::string("\x21\xff\x0bNETSCAPE2.0\x03\x01\x00\x00\x00", 19);  // loop forever
  for (const cv::Mat& frame : frames) {
    SNV_CHECK(frame.cols == width && frame.rows == height) << "frames of different sizes";
    gif += std::string("\x21\xf9\x04\x04", 4);  // graphic control: dispose = leave in place
    PutU16(&gif, delay_centiseconds);
    gif += std::string("\x00\x00", 2);
    gif += '\x2c';  // image descriptor at (0, 0), full size, no local table
    PutU16(&gif, 0);
    PutU16(&gif, 0);
    PutU16(&gif, width);
    PutU16(&gif, height);
    gif += '\0';
    const cv::Mat indices = QuantizeForGif(frame);
    const std::vector<uint8_t> flat(indices.begin<uint8_t>(), indices.end<uint8_t>());
    gif += '\x08';  // LZW minimum code size
    const std::string data = GifLzw(flat, 8);
    for (size_t at = 0; at < data.size(); at += 255) {
      const size_t n = std::min<size_t>(255, data.size() - at);
      gif += static_cast<char>(n);
      gif.append(data, at, n);
    }
    gif += '\0';
  }
  gif += '\x3b';
  WriteFileAtomic(path, gif);
}

}  // namespace sparsenvs
