#pragma once
// Photo folders as users have them: list the images, and downscale them with EXIF kept (so the
// EXIF focal prior still holds at the new size).
#include <filesystem>
#include <map>
#include <set>
#include <string>
#include <vector>

namespace sparsenvs {

// Image files directly in `dir`, sorted by name. Throws sparsenvs::Error naming the folder when it
// is missing, unreadable or holds no images.
std::vector<std::filesystem::path> ListImages(const std::filesystem::path& dir);
// Path (as given) -> digest of each photo: the inputs that sfm and register record, and that `run`
// compares to decide whether they are up to date.
std::map<std::string, std::string> PhotoDigests(const std::vector<std::filesystem::path>& photos);

struct DownscaleOptions {
  std::string images;   // input folder
  std::string out;      // output folder (created)
  int max_size = 1008;  // longest side in pixels; smaller photos are copied unchanged in size
  int jpeg_quality = 95;
  int crop_width = 0, crop_height = 0;  // centre-crop every photo to this size before downscaling (0: no crop)
  std::set<std::string> quarter_turn;   // file names of photos turned a quarter turn clockwise first (before the crop)
  void Check() const;   // throws sparsenvs::Error
};

// Writes every photo upright, those in quarter_turn turned clockwise, centre-cropped to
// crop_width x crop_height when they are set, area-downsampled so that its longest side is at most
// max_size, in its own format, with its EXIF adjusted by CopyExifForResizedImage. Every photo is
// decoded before the first is written. Returns the files written.
std::vector<std::filesystem::path> DownscalePhotos(const DownscaleOptions& options);

}  // namespace sparsenvs
