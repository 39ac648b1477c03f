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

// Exiv2 prints a warning per malformed tag it skips (phones' thumbnails often are): noise beside
// our own messages, for tags we never read. Its errors still print.
void QuietExiv2Warnings() {
  static const bool once = (Exiv2::LogMsg::setLevel(Exiv2::LogMsg::error), true);
  (void)once;
}

}  // namespace

ExifInfo ReadExif(const std::filesystem::path& path) {
  QuietExiv2Warnings();
  ExifInfo info;
  Exiv2::ExifData data;
  try {
    auto image = Exiv2::ImageFactory::open(path.string());
    if (image.get() == nullptr) throw Error(Msg() << path.string() << ": cannot open image to read EXIF");
    image->readMetadata();
    data = image->exifData();
  } catch (const Exiv2::AnyError& e) {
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
  // A side beyond any camera's (the tag is a 32-bit count) is left out rather than cast.
  constexpr double kMaxSide = 1 << 20;
  if (auto w = PositiveNumber(data, "Exif.Photo.PixelXDimension"); w && *w <= kMaxSide) info.pixel_width = static_cast<int>(*w);
  if (auto h = PositiveNumber(data, "Exif.Photo.PixelYDimension"); h && *h <= kMaxSide) info.pixel_height = static_cast<int>(*h);
  if (auto o = PositiveNumber(data, "Exif.Image.Orientation"); o && *o >= 1 && *o <= 8) info.orientation = static_cast<int>(*o);
  info.make = Text(data, "Exif.Image.Make");
  info.model = Text(data, "Exif.Image.Model");
  return info;
}

void CopyExifForResizedImage(const std::filesystem::path& from, const std::filesystem::path& to, int new_width, int new_height) {
  QuietExiv2Warnings();
  try {
    auto source = Exiv2::ImageFactory::open(from.string());
    source->readMetadata();
    Exiv2::ExifData exif = source->exifData();
    if (exif.empty()) return;
    const auto old_width = PositiveNumber(exif, "Exif.Photo.PixelXDimension");
    const auto old_height = PositiveNumber(exif, "Exif.Photo.PixelYDimension");
    const auto old_x_res = PositiveNumber(exif, "Exif.Photo.FocalPlaneXResolution");
    const auto old_y_res = PositiveNumber(exif, "Exif.Photo.FocalPlaneYResolution");
    // The output is upright: for orientations 5-8 its x axis is the stored frame's y axis.
    const bool swapped = PositiveNumber(exif, "Exif.Image.Orientation").value_or(1) >= 5;
    const auto new_x_res = swapped ? old_y_res : old_x_res;
    const auto new_y_res = swapped ? old_x_res : old_y_res;
    const auto along_x = swapped ? old_height : old_width;
    const auto along_y = swapped ? old_width : old_height;
    for (const char* key : {"Exif.Photo.FocalPlaneXResolution", "Exif.Photo.FocalPlaneYResolution"}) {
      const auto it = exif.findKey(Exiv2::ExifKey(key));
      if (it != exif.end()) exif.erase(it);
    }
    // Without the size the resolution referred to, it cannot be rescaled: it is dropped instead.
    if (new_x_res && along_x)
      exif["Exif.Photo.FocalPlaneXResolution"] = Exiv2::floatToRationalCast(static_cast<float>(*new_x_res * new_width / *along_x));
    if (new_y_res && along_y)
      exif["Exif.Photo.FocalPlaneYResolution"] = Exiv2::floatToRationalCast(static_cast<float>(*new_y_res * new_height / *along_y));
    exif["Exif.Image.Orientation"] = uint16_t(1);
    exif["Exif.Photo.PixelXDimension"] = uint32_t(new_width);
    exif["Exif.Photo.PixelYDimension"] = uint32_t(new_height);
    // Thumbnails would still show the old size; drop them.
    Exiv2::ExifThumb(exif).erase();
    auto target = Exiv2::ImageFactory::open(to.string());
    target->readMetadata();
    target->setExifData(exif);
    target->writeMetadata();
  } catch (const Exiv2::AnyError& e) {
    throw Error(Msg() << to.string() << ": cannot copy EXIF from " << from.string() << " (" << e.what() << ")");
  }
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
