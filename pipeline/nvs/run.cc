#include "pipeline/nvs/run.h"

#include "pipeline/nvs/camera_path.h"

#include <cstdio>
#include <functional>
#include <map>
#include <set>

#include "io/check.h"
#include "io/digest.h"
#include "io/image_io.h"
#include "pipeline/common/photos.h"
#include "pipeline/common/stage.h"
#include "pipeline/nvs/eval_stage.h"
#include "pipeline/nvs/finetune.h"
#include "pipeline/nvs/infer.h"
#include "pipeline/nvs/render_stage.h"
#include "pipeline/nvs/stage_inputs.h"
#include "pipeline/sfm/normalize.h"
#include "pipeline/sfm/register.h"
#include "pipeline/sfm/sfm.h"

namespace sparsenvs {
namespace fs = std::filesystem;
using nlohmann::json;

void RunOptions::Check() const {
  if (workspace.empty()) throw Error("missing --workspace");
  if (finetune < 0) throw Error("--finetune must be >= 0");
  if (focal_px < 0) throw Error("--focal-px must be positive (or 0 for the EXIF focal)");
  InferOptions{workspace, kDefaultCheckpoint, resolution, feature_scale, feature_source, resolution_given}.Check();
  CheckVideoFormat(video);
  CheckPathKind(path);
  if (!(orbit_radius >= 0)) throw Error("--orbit-radius must be >= 0 (0: the cameras' mean distance)");
  static const std::set<std::string> stages = {"sfm", "register", "normalize", "infer", "finetune", "render", "eval"};
  for (const std::string* s : {&from, &only})
    if (!s->empty() && !stages.count(*s)) throw Error(Msg() << "unknown stage '" << *s << "' (sfm, register, normalize, infer, finetune, render, eval)");
  if (!from.empty() && !only.empty()) throw Error("give --from or --only, not both");
}

namespace {

// Runs the chain's stages in order: a stage runs when --only names it, from --from on, or when it
// is out of date (StageUpToDate); once one runs, every later one runs too.
class StageChain {
 public:
  StageChain(const Workspace& ws, const RunOptions& o) : ws_(ws), o_(o), rerun_(o.force), started_(o.from.empty()) {}

  void Stage(const std::string& name, const json& params, const std::map<std::string, std::string>* inputs, const std::function<void()>& body,
             const json& absent = json::object()) {
    if (!o_.only.empty() && name != o_.only) return;
    if (name == o_.from) started_ = true, rerun_ = true;
    if (!started_) return;
    if (!rerun_ && o_.only.empty() && StageUpToDate(ws_, name, params, inputs, absent)) {
      std::printf("run: %s is up to date\n", name.c_str());
      return;
    }
    std::printf("run: %s\n", name.c_str());
    std::fflush(stdout);
    body();
    rerun_ = true;
    ++ran_;
  }
  int ran() const { return ran_; }

 private:
  const Workspace& ws_;
  const RunOptions& o_;
  bool rerun_, started_;
  int ran_ = 0;
};

// sfm, register (with --holdout) and normalize on the --images photos. A resolution the photos
// cannot give is refused before any stage writes (sfm keeps at most max_image_size of each photo).
void PhotoStages(const RunOptions& o, StageChain* chain) {
  const std::vector<fs::path> listed = ListImages(o.images);
  SfmOptions sfm;
  if (o.resolution_given)
    for (const fs::path& p : listed) {
      const cv::Size size = ReadImageSize(p, ImageCheck::kHeader);
      CheckResolutionWithin(o.resolution, std::min(sfm.max_image_size, std::max(size.width, size.height)), p);
    }
  const auto photos = PhotoDigests(listed);
  sfm.images = o.images;
  sfm.workspace = o.workspace;
  sfm.force = o.force;
  sfm.focal_px = o.focal_px;
  chain->Stage("sfm", {{"camera_model", sfm.camera_model}, {"focal_px", sfm.focal_px}, {"max_image_size", sfm.max_image_size}}, &photos, [&] {
    const SfmSummary s = RunSfm(sfm);
    std::printf("sfm: %s registered %d/%d photos, %d points, focal %.1f px (%s), %.1f s\n", s.mapper.c_str(), s.registered, s.images, s.points,
                s.focal_px, s.focal_source.c_str(), s.seconds);
  });
  if (!o.holdout.empty()) {
    const auto held = PhotoDigests(ListImages(o.holdout));
    chain->Stage("register", json::object(), &held, [&] {
      for (const std::string& name : RegisterPhotos({o.workspace, o.holdout})) std::printf("register: %s is a test view\n", name.c_str());
    });
  }
  chain->Stage("normalize", json::object(), nullptr, [&] { Normalize({o.workspace}); });
}

RenderStageOptions RenderOptionsOf(const RunOptions& o) {
  RenderStageOptions r;
  r.workspace = o.workspace;
  r.render_scale = o.render_scale;
  r.path_render_scale = o.path_render_scale;
  r.path_frames = o.path_frames;
  r.path_size = o.path_size;
  r.path = o.path;
  r.orbit_radius = o.orbit_radius;
  r.video = o.video;
  r.mirror_average = o.mirror_average;
  return r;
}

}  // namespace

void RunPipeline(const RunOptions& o) {
  const Workspace ws(o.workspace);
  CheckWorkspaceUsable(ws);
  StageChain chain(ws, o);
  if (o.images.empty() && !ws.ReadStage("sfm") && !ws.HasScene()) throw Error("missing --images (the workspace has no sfm run or scene yet)");
  if (!o.images.empty()) PhotoStages(o, &chain);

  const std::string located = LocateWeights(o.checkpoint);
  if (!fs::exists(located)) throw Error(Msg() << o.checkpoint << ": weights not found (give --checkpoint)");
  const std::map<std::string, std::string> weights = {{o.checkpoint, DigestFile(located)}};
  const InferOptions infer{o.workspace, o.checkpoint, o.resolution, o.feature_scale, o.feature_source, o.resolution_given};
  chain.Stage("infer", InferParams(infer), &weights, [&] { Infer(infer); });
  if (o.finetune > 0) {
    FinetuneOptions f;
    f.workspace = o.workspace;
    f.steps = o.finetune;
    chain.Stage("finetune", FinetuneParams(f), nullptr, [&] { Finetune(f); });
  } else if (const auto f = ws.ReadStage("finetune"); f && f->status == "done") {
    std::printf("run: the workspace holds weights fine-tuned for %d steps; render and eval use them\n", f->params.value("steps", 0));
  }
  const RenderStageOptions r = RenderOptionsOf(o);
  const std::string active = ws.ReadStage("infer") ? ActiveWeights(ws, "render").digest : "";
  json render_params = RenderParams(r, active);
  for (const char* key : {"coarse_samples", "fine_samples"}) render_params.erase(key);  // not options of run
  render_params["mirror_average"] = r.mirror_average;
  chain.Stage("render", render_params, nullptr, [&] { RenderStage(r); }, {{"mirror_average", false}});
  chain.Stage("eval", {{"lpips", ""}}, nullptr, [&] { EvalStage({o.workspace, ""}); });
  if (chain.ran() == 0) std::printf("run: nothing to do; every stage of %s is up to date\n", o.workspace.c_str());
  else if (fs::exists(ws.ReportPath()))
    std::printf("run: renders in %s, metrics in %s, report %s\n", ws.RendersDir().string().c_str(), metrics_layout::Json(ws.MetricsDir()).string().c_str(),
                ws.ReportPath().string().c_str());
}

}  // namespace sparsenvs
