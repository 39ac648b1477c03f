#pragma once
// Animated GIF (GIF89a) written without any external encoder: the camera-path video's fallback
// where ffmpeg is missing, and a format that embeds anywhere (issues, READMEs, slides).
//
// One global palette for all frames: 6 x 7 x 6 levels of R, G, B (252 colours; green gets the
// extra level because the eye resolves it best) and a 4 x 4 ordered dither. Ordered rather than
// error-diffusion dithering keeps a static region identical from frame to frame, so a camera path
// does not shimmer.
#include <array>
#include <cstdint>
#include <filesystem>
#include <string>
#include <vector>

#include <opencv2/core.hpp>

namespace sparsenvs {

// The palette as 256 RGB triples (entries past 252 are black and unused).
std::vector<std::array<uint8_t, 3>> GifPalette();
// CV_32FC3 RGB in [0,1] -> CV_8UC1 palette indices (ordered dither).
cv::Mat QuantizeForGif(const cv::Mat& rgb);
// The GIF's LZW code stream for palette indices with `min_code_size` bits per symbol (GIF89a
// appendix F: clear code first, code width grows when the table reaches 2^width, a clear code
// when it reaches 4096 entries, end-of-information last), without the sub-block framing.
std::string GifLzw(const std::vector<uint8_t>& indices, int min_code_size);
// Frames of one size, CV_32FC3 RGB in [0,1]; loops forever; written atomically.
void WriteAnimatedGif(const std::filesystem::path& path, const std::vector<cv::Mat>& frames, int delay_centiseconds);

}  // namespace sparsenvs
