#include "io/exif.h"

#include <exiv2/exiv2.hpp>

#include <cmath>
#include <sstream>

#include "io/check.h"

namespace sparsenvs {
namespace {

std::optional<double> PositiveNumber(const Exiv2::ExifData& data, const char* key) {
  const auto it = data.findKey(Exiv2::ExifKey(key));
  if (it == data.end() || it->count() == 0) return std::nullopt;
  const double value = it->toFloat(0);
  if (!std::isfinite(value) || value <= 0) return std::nullopt;
  return value;
}

std::string Text(const Exiv2::ExifData& data, const char* key) {
  const auto it = data.findKey(Exiv2::ExifKey(key));
  if (it == data.end()) return "";
  std::string s = it->toString();
  while (!s.empty() && (s.back() == ' ' || s.back() == '\0')) s.pop_back();
  return s;
}

}  // namespace

ExifInfo ReadExif(const std::filesystem::path& path) {
  ExifInfo info;
  Exiv2::ExifData data;
  try {
    auto image = Exiv2::ImageFactory::open(path.string());
    if (image.get() == nullptr) throw Error(Msg() << path.string() << ": cannot open image to read EXIF");
    image->readMetadata();
    data = image->exifData();
  } catch (const Exiv2::Error& e) {
    throw Error(Msg() << path.string() << ": cannot read image metadata (" << e.what() << ")");
  }
  if (data.empty()) return info;
  info.focal_length_mm = PositiveNumber(data, "Exif.Photo.FocalLength");
  info.focal_length_35mm = PositiveNumber(data, "Exif.Photo.FocalLengthIn35mmFilm");
  const auto x_res = PositiveNumber(data, "Exif.Photo.FocalPlaneXResolution");
  const auto y_res = PositiveNumber(data, "Exif.Photo.FocalPlaneYResolution");
  const auto unit = PositiveNumber(data, "Exif.Photo.FocalPlaneResolutionUnit");
  // Unit 2 = inch (the default), 3 = centimetre; 4 = millimetre is a common non-standard value.
  const double mm_per_unit = !unit || *unit == 2 ? 25.4 : *unit == 3 ? 10.0 : *unit == 4 ? 1.0 : 0.0;
  if (x_res && mm_per_unit > 0) info.focal_plane_px_per_mm_x = *x_res / mm_per_unit;
  if (y_res && mm_per_unit > 0) info.focal_plane_px_per_mm_y = *y_res / mm_per_unit;
  if (auto w = PositiveNumber(data, "Exif.Photo.PixelXDimension")) info.pixel_width = static_cast<int>(*w);
  if (auto h = PositiveNumber(data, "Exif.Photo.PixelYDimension")) info.pixel_height = static_cast<int>(*h);
  if (auto o = PositiveNumber(data, "Exif.Image.Orientation"); o && *o >= 1 && *o <= 8) info.orientation = static_cast<int>(*o);
  info.make = Text(data, "Exif.Image.Make");
  info.model = Text(data, "Exif.Image.Model");
  return info;
}

FocalEstimate FocalFromExif(const ExifInfo& exif, int image_width, int image_height) {
  FocalEstimate estimate;
  // The EXIF sizes describe the stored (unrotated) frame; the loaded image is upright.
  const bool swapped = exif.orientation >= 5;
  const int stored_width = swapped ? image_height : image_width;
  if (exif.focal_length_mm && exif.focal_plane_px_per_mm_x && exif.pixel_width) {
    // The focal-plane resolution refers to the sensor read out at PixelXDimension.
    const double focal_px_at_exif = *exif.focal_length_mm * *exif.focal_plane_px_per_mm_x;
    estimate.focal_px = focal_px_at_exif * stored_width / *exif.pixel_width;
    estimate.source = FocalSource::kFocalPlane;
    std::ostringstream s;
    s << "focal " << *exif.focal_length_mm << " mm x focal-plane resolution " << *exif.focal_plane_px_per_mm_x
      << " px/mm at " << *exif.pixel_width << " px wide, scaled to " << stored_width << " px";
    estimate.explanation = s.str();
    return estimate;
  }
  if (exif.focal_length_35mm) {
    constexpr double kFullFrameDiagonalMm = 43.2666;  // sqrt(36^2 + 24^2)
    const double diagonal_px = std::hypot(image_width, image_height);
    estimate.focal_px = *exif.focal_length_35mm / kFullFrameDiagonalMm * diagonal_px;
    estimate.source = FocalSource::kEquivalent35mm;
    std::ostringstream s;
    s << "35 mm-equivalent focal " << *exif.focal_length_35mm << " mm over a " << diagonal_px << " px diagonal";
    estimate.explanation = s.str();
    return estimate;
  }
  estimate.explanation = exif.focal_length_mm ? "EXIF has a focal length in mm but no sensor size or 35 mm equivalent"
                                              : "no focal length in EXIF";
  return estimate;
}

const char* ToString(FocalSource source) {
  switch (source) {
    case FocalSource::kFocalPlane: return "exif_focal_plane";
    case FocalSource::kEquivalent35mm: return "exif_35mm_equivalent";
    case FocalSource::kNone: return "none";
  }
  return "none";
}

}  // namespace sparsenvs
