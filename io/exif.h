#pragma once
// EXIF facts that matter for a camera prior, read with exiv2.
#include <filesystem>
#include <optional>
#include <string>

namespace sparsenvs {

struct ExifInfo {
  std::optional<double> focal_length_mm;
  std::optional<double> focal_length_35mm;          // FocalLengthIn35mmFilm
  std::optional<double> focal_plane_px_per_mm_x;    // FocalPlaneXResolution converted to px/mm
  std::optional<double> focal_plane_px_per_mm_y;
  std::optional<int> pixel_width, pixel_height;     // PixelX/YDimension: the size the EXIF refers to
  int orientation = 1;                               // 1..8, as the EXIF Orientation tag
  std::string make, model;

  bool has_focal() const { return focal_length_mm.has_value() || focal_length_35mm.has_value(); }
};

// Reads the EXIF block; a file without EXIF gives an empty ExifInfo. Throws sparsenvs::Error naming
// the file when it cannot be opened or parsed as an image.
ExifInfo ReadExif(const std::filesystem::path& path);

// Copies the EXIF block of `from` into the image file `to` (already written, upright, new size):
// Orientation becomes 1, PixelX/YDimension the new size, and the focal-plane resolutions are
// scaled with the image so that every focal derivation above still holds. No-op without EXIF.
void CopyExifForResizedImage(const std::filesystem::path& from, const std::filesystem::path& to, int new_width, int new_height);

// How the focal length in pixels was derived, for logs and the manifest.
enum class FocalSource { kFocalPlane, kEquivalent35mm, kNone };
struct FocalEstimate {
  double focal_px = 0;
  FocalSource source = FocalSource::kNone;
  std::string explanation;
};

// Focal length in pixels for an image of image_width x image_height as loaded (upright: EXIF
// orientations 5-8 swap the axes). Preference: focal length x focal-plane resolution (a physical
// sensor density), then the 35 mm equivalent over the frame diagonal (CIPA DC-004: 43.27 mm).
// Returns source kNone when the EXIF cannot give one.
FocalEstimate FocalFromExif(const ExifInfo& exif, int image_width, int image_height);
const char* ToString(FocalSource source);

}  // namespace sparsenvs
