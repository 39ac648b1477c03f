#pragma once
// What a fine-tune adds to its views beyond their photos: a patch of each held out of the loss (to
// check the result on), and depth where the sfm model saw points.
#include <filesystem>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include <opencv2/core.hpp>

#include "io/workspace.h"
#include "model/network.h"
#include "pipeline/render/training_data.h"
#include "pipeline/stages/infer.h"

namespace sparsenvs {

// The patch of view k of n that a fine-tune holds out of its loss: `side` times the image's width
// and height, centred a quarter of the way from the image centre to its border, at angle 2 pi k / n
// (so that the views hold out different parts of the scene).
cv::Rect HeldOutPatch(int k, int n, int width, int height, double side);
// The pixels a held-out check scores in that patch: every second one of every second row, as flat
// indices (row * width + column).
std::vector<int64_t> HeldOutPixels(int k, int n, int width, int height, double side);
// Every view's supervision.trainable: its pixels outside its HeldOutPatch.
void HoldOutPatches(TrainingScene* scene, double side);

// The workspace's source views at infer's resolution (held-out photos are never trained on), each
// with its held-out patch (hold_out > 0); at least two, else an error naming the cameras file.
// (finetune.cc)
TrainingScene SourceScene(const Workspace& ws, const InferRecord& infer, double hold_out);

// A fine-tune's folder is continued only under the settings it was started with: `dir` is removed
// (and `message` printed) when its settings file holds other ones; then the folder is made and the
// settings written.
void StartOverUnlessSettingsMatch(const std::filesystem::path& dir, const std::filesystem::path& settings_path,
                                  const nlohmann::json& settings, const char* message);

struct SfmPoints {
  int points = 0;            // points seen by two or more of the scene's views
  int64_t observations = 0;  // (point, view) pairs attached, over all views
  std::string fallback;      // why none are attached (empty when some are)
};
// Attaches to each view of `scene` (the workspace's training views) the sfm points it observed
// (ViewSupervision's point_*): their pixels and camera depths in the workspace's frame
// (normalization.json), each with the confidence min(1, (n - 1) / 2) / (1 + e^2) of a point seen by
// n of the scene's views with mean reprojection error e px. Points seen by fewer than two of them
// (photos added by `register` are not among them), behind the camera, outside the image, outside the
// view's sampling range or in its held-out patch are left out. A workspace without an sfm model (an
// imported scene) or without such points gets none, and `fallback` says why; a model that cannot
// be read is an error naming its file.
SfmPoints AttachSfmPoints(const Workspace& ws, TrainingScene* scene);

struct HeldOutScore {
  std::string view;
  int pixels = 0;
  double base_psnr = 0, tuned_psnr = 0;
};
// Each view's held-out patch (every second pixel and row) rendered from the views nearest it (at
// most three, itself not among them) with two sets of weights; the last entry is the mean over the
// views (PSNR of the mean squared error), named "all".
std::vector<HeldOutScore> ScoreHeldOutPatches(const TrainingScene& scene, double side, Network& base, Network& tuned,
                                              double feature_scale);

}  // namespace sparsenvs
