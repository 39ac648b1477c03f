#pragma once
// `sparsenvs train` (docs/design.md §5): per step a scene, a target view, V sources among its nearest views
// and a batch of target rays; Adam with an exponential learning-rate decay; seeded; checkpoints
// every N steps and on SIGINT/SIGTERM; --resume continues bit for bit.
#include <map>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "model/network_config.h"
#include "model/renderer.h"
#include "pipeline/render/training_data.h"
#include "pipeline/train/distributed.h"
#include "pipeline/train/step_on_threads.h"

namespace sparsenvs {

struct TrainOptions {
  std::string data = "../shared/data/train";   // every scene folder below is used ...
  std::vector<std::string> extra_scenes;       // ... plus these scene folders (generated ones)
  std::vector<std::string> validation_scenes = {"beer"};  // held back from the batches, rendered for validation
  std::string out = "runs/default";            // checkpoint latest.ckpt, train_log.csv, curve png
  int steps = 1000;                            // train until this step count
  bool resume = false;
  int batch_rays = 512;
  double lr = 5e-4, lr_end = 5e-5;
  int lr_decay_steps = 100000;                 // lr reaches lr_end here (independent of --steps)
  int min_views = 2, max_views = 4;            // sources per step, drawn uniformly
  int max_image_size = 400;                    // longest image side while training
  double data_fraction = 0;                    // > 0: this share of the steps draws a --data scene, the rest a --scene one
                                               // (0: every scene equally likely, whichever list it came from)
  int pool_factor_max = 2;                     // sources among the k·V nearest views, k drawn from 2..this per step (DrawSources)
  // > 0: this share of the steps takes its 2-3 sources spread over the whole capture (SpreadSources)
  // instead of among the target's nearest (0: no step does, and nothing is drawn for it).
  double spread = 0;
  double feature_scale = 1;                    // sources enlarged (or shrunk) by this before the feature net (ResizeForEncoder)
  double mirror = 0;                           // this share of the steps sees its scene in a mirror (MirroredView: target and sources)
  // > 0: each step draws its coarse sample count k uniformly from [min_samples, max_samples] and
  // takes k · fine/coarse fine samples (the network's ratio), so that weights learn to render with
  // counts other than their own (0: every step uses the network's counts).
  int min_samples = 0, max_samples = 0;
  // > 0: steps train the surface pass that `render --surface-samples K --surface-context C` uses:
  // each ray's interval from its own render with the step's samples (no gradient; widened by
  // surface_margin, SetOwnSurfaceIntervals), then surface_samples inside it and surface_context over
  // the whole ray, one pass, with gradient. Validation renders the same way. 0: the coarse-to-fine pass.
  int surface_samples = 0, surface_context = 0;
  double surface_margin = 0.1;
  // With surface_samples: each step trains the coarse-to-fine pass as without them and, beside it,
  // the surface pass inside each ray's interval from that fine pass (RenderOptions::joint_mass), one
  // loss over the three; so that render's guide (the coarse-to-fine pass) keeps learning too.
  bool surface_joint = false;
  bool freeze_features = false;                // the feature net keeps its weights; only the per-ray network learns
  // Non-empty: only these modules learn (names of NetworkImpl's modules, comma-separated, e.g.
  // "color_in,color_mlp"); without feature_net among them the feature net is frozen as above.
  std::string learn;
  int64_t frozen_maps_bytes = int64_t{1} << 30;  // with freeze_features: each source's feature map is kept, up to this
                                               // many bytes, and reused by later steps (0: encoded every step; the same run)
  bool lazy_images = false;                    // decode training images when used instead of holding them (validation scenes stay loaded)
  int log_every = 10, checkpoint_every = 100, validate_every = 500;
  // > 0: every this many steps the weights are also kept as step_<step>.ckpt beside latest.ckpt,
  // without Adam's moments (a snapshot to render with or `average`, not to resume; 0: none kept).
  int keep_every = 0;
  int seed = 0;
  NetworkConfig network;                       // used when starting fresh; a resumed run keeps its own
  std::string init_checkpoint;                 // start from these weights (and their config) instead of random ones
  bool init_adam = false;                      // and from its Adam moments where it has them (else Adam starts afresh)
  bool composite_background = false;           // a fresh run (--init too) sets NetworkConfig::composite_background
  DistributedOptions distributed;              // world size 1: one process
  // Threads a step's rays are spread over (StepOnThreads): 0 takes LibTorch's thread count. At 1
  // the step runs as one autograd graph; a run resumes bit for bit
  // with the same count (other counts change the gradients by float rounding only).
  int step_threads = 0;
  // Fine-tuning's extra terms (few_view_losses.h; all off at 0, and then nothing of theirs is drawn):
  // depth_rays rays a step through the target's sfm points (ViewSupervision), their depth error
  // weighted by depth_weight beside the colour loss;
  int depth_rays = 0;
  double depth_weight = 0;
  // unseen_rays rays a step, in 4x4 patches, from a pose between two views of the scene (or a little
  // past them) rendered from the views nearest it: their colours held to what anchor_checkpoint's
  // weights render there (anchor_weight) and their depth kept smooth within a patch (smooth_weight).
  int unseen_rays = 0;
  double anchor_weight = 0, smooth_weight = 0;
  std::string anchor_checkpoint;
  void Check() const;                          // throws sparsenvs::Error
};

constexpr int kUnseenPatch = 4;  // side of TrainOptions::unseen_rays' patches

struct TrainSummary {
  int first_step = 0, last_step = 0;
  double seconds = 0;
  double last_psnr = 0;
  int64_t feature_maps_encoded = 0;  // source images sent through the feature net by the steps (validation not counted)
  std::map<int, int> coarse_sample_counts;  // steps of this call by their coarse sample count
};

TrainSummary Train(const TrainOptions& options);
// The options as a checkpoint's meta records them ("options"); keys of options left at their
// off value are left out, and an absent key reads as off.
nlohmann::json TrainOptionsJson(const TrainOptions& options);
// The file name of the snapshot TrainOptions::keep_every keeps at `step`: step_006000.ckpt.
std::string SnapshotName(int step);

// The parameters outside the modules `learn` names (TrainOptions::learn) stop learning; a name that
// is no module of the network is an error naming those that are.
void LearnOnly(Network& network, const std::string& learn);
// The loop itself on scenes already in memory (Train reads them from options.data / extra_scenes).
TrainSummary TrainOnScenes(const TrainOptions& options, const std::vector<TrainingScene>& scenes, const std::vector<TrainingScene>& validation);

// Names of evaluation scenes that must never be trained on; a scene folder with one of these
// names is refused.
bool IsEvaluationScene(const std::string& folder_name);

}  // namespace sparsenvs
