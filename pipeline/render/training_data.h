#pragma once
// Scenes held in memory for training and evaluation: undistorted pinhole views at a working
// resolution, as uint8 tensors, from any format the io layer reads.
#include <opencv2/core.hpp>
#include <torch/torch.h>

#include <filesystem>
#include <string>
#include <vector>

#include "io/image_io.h"
#include "io/scene.h"
#include "pipeline/render/tensor_bridge.h"

namespace sparsenvs {

// What fine-tuning adds to a view's supervision (undefined tensors: nothing; loaders never set it).
struct ViewSupervision {
  torch::Tensor trainable;      // long [n]: the flat pixel indices a step may draw (the others are held out)
  torch::Tensor point_pixels;   // long [P]: flat pixel indices where sfm points were observed
  torch::Tensor point_depths;   // float [P]: those points' camera depths, in the scene's units
  torch::Tensor point_weights;  // float [P]: their confidence, in (0, 1]
};

struct TrainingView {
  std::string name;
  std::string split;
  torch::Tensor image;  // uint8 [3,H,W]; undefined for a lazy view (read with ViewImage)
  Camera camera;        // undistorted pinhole at the image's size
  Rigid3 cam_from_world;
  CameraTensors tensors;
  double near = 0, far = 0;
  // A lazy view: the file, and its camera at the file's size (before undistortion and resizing).
  std::filesystem::path source_image;
  Camera file_camera;
  ViewSupervision supervision;
};

// The view's image: `image`, or for a lazy view the file decoded, undistorted and resized as an
// eager load would have done it (the same bytes).
torch::Tensor ViewImage(const TrainingView& view);

struct TrainingScene {
  std::string name;
  SceneKind kind = SceneKind::kForwardFacing;
  std::vector<TrainingView> views;
  bool from_data = false;  // training: one of the --data folders (not a --scene one)
  std::optional<std::array<float, 3>> background;  // Scene::background
  int width() const { return views.front().camera.width; }
  int height() const { return views.front().camera.height; }
};

// Which reader a folder needs: LLFF (poses_bounds.npy, images folder detected), Blender
// (transforms_train.json) or instant-ngp (transforms.json). `check` as in io/image_io.h.
Scene ReadAnyScene(const std::filesystem::path& dir, ImageCheck check = ImageCheck::kDecode);
// Reads the scene and its images; distorted cameras are undistorted (OpenCV, same K); images are
// area-downsampled so the longest side is at most max_size. Images must share one size.
// lazy: keep only the cameras in memory and decode a view's image each time it is used (for
// training on more scenes than memory holds: the files stay in the page cache, shared between
// processes). Every image of a lazy scene must have the first one's size.
// Only the PNG headers are read for the cameras (ImageCheck::kHeader): an eager load then decodes
// every image, a lazy one its first, and a PNG damaged after its header is refused (naming the
// file) by an eager load, or, when lazy, by the step that first uses it.
TrainingScene LoadTrainingScene(const std::filesystem::path& dir, int max_size, bool lazy = false);
// The working size for an image of `file_width` x `file_height`: at most max_size on the longer side
// (never enlarged).
cv::Size WorkingSize(int file_width, int file_height, int max_size);
TrainingScene MakeTrainingScene(const Scene& scene, const std::string& name, int max_size, bool lazy = false);

// The view in a mirror: the world reflected in its plane x = 0 and the image flipped left to right
// (principal point cx -> width - cx), without the view's supervision. The reflected views of a scene are the views of the reflected
// scene: a world point X seen at (u, v) is seen at (width - u, v) as (-X.x, X.y, X.z). The image is
// held in memory (a lazy view is decoded).
TrainingView MirroredView(const TrainingView& view);
// The same reflection for a camera without an image (a camera-path frame, say).
Camera MirroredCamera(const Camera& camera);
Rigid3 MirroredPose(const Rigid3& cam_from_world);

// Sampling range for rays of a view: its LLFF-style bounds widened by 10 % each way, as NeRF-style
// loaders do for forward-facing scenes.
std::pair<double, double> RayRange(const TrainingView& view);

// How NearestViews ranks views: by the scene's kind (camera-centre distance for forward-facing
// scenes, viewing-direction angle for object scenes), or by one of the two whatever the kind, as
// the evaluation protocols of docs/design.md §5 do (LLFF: centre distance; Blender: angle).
enum class Nearness { kBySceneKind, kCentreDistance, kViewAngle };

// The `count` views nearest to `target` among `candidates` (indices into scene.views, target
// excluded), nearest first.
std::vector<int> NearestViews(const TrainingScene& scene, int target, const std::vector<int>& candidates, int count,
                              Nearness by = Nearness::kBySceneKind);

// A training step's sources: `count` views drawn without replacement from the k·count views nearest
// to `target` (all others in the scene when it has fewer), k = 2, or with pool_factor_max > 2 drawn
// uniformly from 2..pool_factor_max per step, so that some steps see wider baselines (the spacing
// of 2-3 photos a user takes rather than of a dense capture). With pool_factor_max = 2 nothing is
// drawn for k, so runs without the option draw as they always did.
std::vector<int> DrawSources(const TrainingScene& scene, int target, int count, int pool_factor_max, at::Generator& generator);

// A training step's sources spread over the whole capture, as a user's 2-3 photos are rather than
// a target's nearest views: the views other than `target` shuffled, the first of them taken, then
// from the first half of the shuffled views (at least `count`) each time the view farthest (by the
// scene's kind, as NearestViews ranks) from those already taken. The half keeps steps from always
// taking the capture's extremes, so targets fall between the sources and around them.
std::vector<int> SpreadSources(const TrainingScene& scene, int target, int count, at::Generator& generator);

// Pixel centres and colours of a view at flat indices `pick` (row * width + column), without
// building the whole pixel grid or a float copy of the image. -> pixels [R,2], colours [R,3]
struct PixelSample {
  torch::Tensor pixels, colours;
};
PixelSample SamplePixels(const TrainingView& view, const torch::Tensor& pick);

// The network's source tensors for views `indices` of a scene (feature net run on them).
// The images and cameras of scene.views[indices] as SourceViews with the given feature maps
// ([V,d,h,w]; undefined leaves them unset).
SourceViews StackSources(const TrainingScene& scene, const std::vector<int>& indices, const torch::Tensor& features);
// feature_scale: the images are resized by it before the feature net (ResizeForEncoder); the
// sources' colours and cameras stay at the scene's size.
SourceViews EncodeSources(Network& network, const TrainingScene& scene, const std::vector<int>& indices, double feature_scale = 1);

// Images [N,3,H,W] resized by `scale` for the feature net: area-averaged when smaller, bilinearly
// enlarged when larger (finer feature maps than the images' own H/4); unchanged at 1.
torch::Tensor ResizeForEncoder(const torch::Tensor& images, double scale);

}  // namespace sparsenvs
