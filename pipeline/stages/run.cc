#include "pipeline/stages/run.h"

#include <cstdio>
#include <functional>
#include <map>
#include <vector>

#include "io/check.h"
#include "io/digest.h"
#include "io/image_io.h"
#include "pipeline/common/photos.h"
#include "pipeline/common/stage.h"
#include "pipeline/stages/stage_inputs.h"
#include "pipeline/sfm/normalize.h"
#include "pipeline/sfm/register.h"
#include "pipeline/sfm/video_frames.h"

namespace sparsenvs {
namespace fs = std::filesystem;
using nlohmann::json;

RunOptions RunOptions::WithStageInputs() const {
  RunOptions o = *this;
  o.sfm.images = images;
  o.sfm.force = force;
  o.finetune.steps = finetune_steps > 0 ? finetune_steps : o.finetune.steps;
  for (std::string* w : {&o.sfm.workspace, &o.infer.workspace, &o.finetune.workspace, &o.render.workspace, &o.eval.workspace}) *w = workspace;
  return o;
}

void RunOptions::Check() const {
  if (workspace.empty()) throw Error("missing --workspace");
  if (finetune_steps < 0) throw Error("--finetune must be >= 0");
  const RunOptions o = WithStageInputs();
  if (!images.empty() && !sfm.input_video.empty()) throw Error("give --images or --input-video, not both");
  if (!images.empty() || !sfm.input_video.empty()) o.sfm.Check();
  else if (sfm.focal_px < 0) throw Error("--focal-px must be positive (or 0 for the EXIF focal)");
  o.infer.Check();
  if (finetune_steps > 0) o.finetune.Check();
  o.render.Check();
  o.eval.Check();
  std::string names;
  for (const char* s : kRunStages) names += std::string(names.empty() ? "" : ", ") + s;
  for (const std::string* s : {&from, &only}) {
    bool known = s->empty();
    for (const char* name : kRunStages) known = known || *s == name;
    if (!known) throw Error(Msg() << "unknown stage '" << *s << "' (" << names << ")");
  }
  if (!from.empty() && !only.empty()) throw Error("give --from or --only, not both");
}

namespace {

// One stage of the chain: whether it is up to date (asked when the walk reaches it, after the
// stages before it ran) and what runs it.
struct ChainStage {
  const char* name;
  std::function<bool()> up_to_date;
  std::function<void()> run;
};

// Walks the stages in order: a stage runs when --only names it, from --from on, or when it is out of
// date; once one runs, every later one runs too. Returns how many ran.
int WalkStages(const std::vector<ChainStage>& chain, const RunOptions& o) {
  bool rerun = o.force, started = o.from.empty();
  int ran = 0;
  for (const ChainStage& stage : chain) {
    if (!o.only.empty() && stage.name != o.only) continue;
    if (stage.name == o.from) started = rerun = true;
    if (!started) continue;
    if (!rerun && o.only.empty() && stage.up_to_date()) {
      std::printf("run: %s is up to date\n", stage.name);
      continue;
    }
    std::printf("run: %s\n", stage.name);
    std::fflush(stdout);
    stage.run();
    rerun = true;
    ++ran;
  }
  return ran;
}

using Digests = std::map<std::string, std::string>;

// sfm, register (with --holdout) and normalize on the --images photos. A resolution the photos
// cannot give is refused before any stage writes (sfm keeps at most max_image_size of each photo).
void AddPhotoStages(const Workspace& ws, const RunOptions& o, std::vector<ChainStage>* chain) {
  const std::vector<fs::path> listed = ListImages(o.images);
  if (o.infer.resolution_given)
    for (const fs::path& p : listed) {
      const cv::Size size = ReadImageSize(p, ImageCheck::kHeader);
      CheckResolutionWithin(o.infer.resolution, std::min(o.sfm.max_image_size, std::max(size.width, size.height)), p);
    }
  const Digests photos = PhotoDigests(listed);
  chain->push_back({StageName::kSfm, [&ws, &o, photos] { return StageUpToDate(ws, StageName::kSfm, SfmRecord::Of(o.sfm), &photos); },
                    [&o] {
                      const SfmSummary s = RunSfm(o.sfm);
                      std::printf("sfm: %s registered %d/%d photos, %d points, focal %.1f px (%s), %.1f s\n", s.mapper.c_str(), s.registered,
                                  s.images, s.points, s.focal_px, s.focal_source.c_str(), s.seconds);
                    }});
  if (!o.holdout.empty()) {
    const Digests held = PhotoDigests(ListImages(o.holdout));
    chain->push_back({StageName::kRegister, [&ws, held] { return StageUpToDate(ws, StageName::kRegister, NoOptionsRecord{}, &held); },
                      [&o] {
                        for (const std::string& name : RegisterPhotos({o.workspace, o.holdout}))
                          std::printf("register: %s is a test view\n", name.c_str());
                      }});
  }
  chain->push_back({StageName::kNormalize, [&ws] { return StageUpToDate(ws, StageName::kNormalize, NoOptionsRecord{}, nullptr); },
                    [&o] { Normalize({o.workspace}); }});
}

}  // namespace

void RunPipeline(const RunOptions& options) {
  RunOptions o = options.WithStageInputs();
  const Workspace ws(o.workspace);
  CheckWorkspaceUsable(ws);
  if (!o.sfm.input_video.empty()) {  // the video's frames are then the photos, as if given with --images
    o.images = o.sfm.images = FramesFromVideo(ws.root(), o.sfm.input_video, o.sfm.video_frames).string();
    o.sfm.input_video.clear();
  }
  if (o.images.empty() && !ws.ReadStage(StageName::kSfm) && !ws.HasScene())
    throw Error("missing --images (the workspace has no sfm run or scene yet)");
  std::vector<ChainStage> chain;
  if (!o.images.empty()) AddPhotoStages(ws, o, &chain);

  const std::string located = LocateWeights(o.infer.checkpoint);
  if (!fs::exists(located)) throw Error(Msg() << o.infer.checkpoint << ": weights not found (give --checkpoint)");
  const Digests weights = {{o.infer.checkpoint, DigestFile(located)}};
  chain.push_back({StageName::kInfer, [&] { return StageUpToDate(ws, StageName::kInfer, InferRecord::Of(o.infer), &weights); },
                   [&] { Infer(o.infer); }});
  if (o.finetune_steps > 0)
    chain.push_back({StageName::kFinetune, [&] { return StageUpToDate(ws, StageName::kFinetune, FinetuneRecord::Of(o.finetune), nullptr); },
                     [&] { Finetune(o.finetune); }});
  else if (const auto f = ws.ReadStage(StageName::kFinetune); f && f->status == "done") {
    const FinetuneRecord done = ReadRecord<FinetuneRecord>(f->params, ws.ManifestPath().string() + ": finetune");
    std::printf("run: the workspace holds %s fitted for %d steps%s\n", done.method == "splats" ? "splats" : "weights", done.steps,
                f->params.value("kept", "") == "base" ? " (not kept by their check: render uses the network)" : "; render and eval use them");
  }
  // What render draws from is known once infer (and finetune) are.
  chain.push_back({StageName::kRender,
                   [&] { return StageUpToDate(ws, StageName::kRender, RenderRecord::Of(o.render, RenderSourceDigest(ws)), nullptr); },
                   [&] { RenderStage(o.render); }});
  chain.push_back({StageName::kEval, [&] { return StageUpToDate(ws, StageName::kEval, EvalRecord{o.eval.lpips}, nullptr); },
                   [&] { EvalStage(o.eval); }});

  if (WalkStages(chain, o) == 0) std::printf("run: nothing to do; every stage of %s is up to date\n", o.workspace.c_str());
  else if (fs::exists(ws.ReportPath()))
    std::printf("run: renders in %s, metrics in %s, report %s\n", ws.RendersDir().string().c_str(), metrics_layout::Json(ws.MetricsDir()).string().c_str(),
                ws.ReportPath().string().c_str());
}

}  // namespace sparsenvs
