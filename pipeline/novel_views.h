#pragma once
// The stages after normalize (DESIGN §3): infer (weights chosen, source feature maps computed
// once), finetune (optional, resumable), render (stills of the target views and a camera-path
// video), eval (metrics, per-view CSV, report.html), and `run`, which chains every stage from photos.
#include <string>
#include <vector>

#include "pipeline/protocol.h"
#include "pipeline/training_data.h"

namespace sparsenvs {

// The camera path a viewer expects through `views` of the scene: LLFF's spiral (two turns around the
// average camera, radii from the 90th percentile of the camera offsets, looking at LLFF's focus
// depth) for forward-facing scenes; an orbit at the cameras' mean distance and height around the
// point nearest every optical axis for object scenes.
std::vector<Rigid3> CameraPath(const TrainingScene& scene, const std::vector<int>& views, int frames);

struct InferOptions {
  std::string workspace;
  std::string checkpoint = kDefaultCheckpoint;
  int resolution = 504;  // longest image side the network works at
  double feature_scale = kDefaultFeatureScale;  // sources encoded at this multiple of the working resolution (EncodeView)
  std::string feature_source = "working";  // above scale 1: "working" images enlarged, or "photos" read again at that size
  void Check() const;
};
// Writes ws/model/features.ckpt (each source view's feature map, tied to the weights' digest);
// render encodes and rays sample the sources at infer's resolution and feature scale.
void Infer(const InferOptions& options);

constexpr char kColourHead[] = "color_in,color_mlp";  // the modules of the colour head (FinetuneOptions::learn)

struct FinetuneOptions {
  std::string workspace;
  int steps = 1000;  // total steps; rerun with more to continue
  int batch_rays = 512;
  double lr = 1e-4;
  bool freeze_features = false;  // train only the per-ray network (view fusion, ray attention, density and colour heads)
  bool adam_from_base = false;   // Adam starts from the base weights' moments (where their checkpoint has them), not afresh
  // TrainOptions::learn: only these modules learn; "all": every module; empty: every module, or
  // only the colour head (kColourHead) on a scene of three views or fewer.
  std::string learn = "";
  int checkpoint_every = 50;
  int seed = 0;
  int step_threads = 0;  // TrainOptions::step_threads (0: LibTorch's thread count); not a setting of the run
  void Check() const;
};
// Fine-tunes the infer stage's weights on the workspace's source views (each in turn the target,
// the others its sources) into ws/model/finetune/latest.ckpt; a killed run continues on rerun.
void Finetune(const FinetuneOptions& options);

struct RenderStageOptions {
  std::string workspace;
  int coarse_samples = 0;    // 0: the weights'
  int fine_samples = -1;     // -1: the weights'
  double render_scale = 0.5; // rays cast at this fraction of the working resolution, upsampled (see bench)
  double termination = 1e-4; // early ray termination threshold in the fine pass (0: off)
  int path_frames = 30;      // camera-path video frames (0: no video)
  int path_size = 256;       // longest side of the video frames
  std::string video = "auto";  // auto: MP4 through ffmpeg, GIF without it; mp4; gif
  int chunk_rays = 1024;
  bool mirror_average = false;  // stills and path frames also rendered in the mirrored scene and averaged (ProtocolConfig)
  void Check() const;
};
// Target views: the registered held-out photos, or, when there are none, each source view rendered
// from the others (leave-one-out). Writes ws/renders/{views/*.png, stills.json, path/*.png, path.mp4 or path.gif}.
void RenderStage(const RenderStageOptions& options);

struct EvalStageOptions {
  std::string workspace;
  std::string lpips;  // TorchScript LPIPS module (optional): forward(a, b) on [1,3,H,W] in [-1,1] -> distance
  void Check() const;
};
// Writes ws/metrics/{metrics.json, per_view.csv, report.html, views/*_error.png}.
void EvalStage(const EvalStageOptions& options);

struct RunOptions {
  std::string images, workspace, holdout;  // holdout: folder of photos registered as evaluation targets
  std::string checkpoint = kDefaultCheckpoint;
  int finetune = 0;                        // fine-tuning steps (0: none)
  double focal_px = 0;                     // sfm's focal prior (0: from EXIF)
  std::string from, only;                  // rerun from this stage on / only this stage
  bool force = false;                      // rerun every stage
  int resolution = 504;
  double feature_scale = kDefaultFeatureScale;
  std::string feature_source = "working";
  double render_scale = 0.5;
  int path_frames = 30;
  int path_size = 256;
  std::string video = "auto";
  bool mirror_average = false;
  void Check() const;
};
void RunPipeline(const RunOptions& options);

}  // namespace sparsenvs
