#include "pipeline/stages/eval_stage.h"

#include <torch/script.h>

#include <algorithm>
#include <cstdio>
#include <optional>
#include <sstream>

#include "io/atomic_file.h"
#include "io/check.h"
#include "io/digest.h"
#include "io/image_io.h"
#include "pipeline/common/metrics.h"
#include "pipeline/common/stage.h"
#include "pipeline/stages/report.h"
#include "pipeline/stages/stage_inputs.h"
#include "pipeline/render/tensor_bridge.h"

namespace sparsenvs {
namespace fs = std::filesystem;
using nlohmann::json;

namespace {

// LPIPS through the user's TorchScript module: forward(a, b) on [1,3,H,W] images in [-1, 1].
class Lpips {
 public:
  explicit Lpips(const std::string& path) : path_(path) {
    try {
      module_ = torch::jit::load(path);
    } catch (const c10::Error& e) {
      throw Error(Msg() << path << ": not a TorchScript module (" << FirstLine(e.what()).substr(0, 120) << ")");
    }
    module_.eval();
  }
  double Distance(const cv::Mat& a, const cv::Mat& b) {
    torch::NoGradGuard no_grad;
    auto to_input = [](const cv::Mat& image) { return (ToFloatImage(ImageToUint8(image)) * 2 - 1).unsqueeze(0); };
    try {
      return module_.forward({to_input(a), to_input(b)}).toTensor().mean().item<double>();
    } catch (const c10::Error& e) {
      throw Error(Msg() << path_ << ": forward(a, b) on two [1,3,H,W] images failed (" << FirstLine(e.what()).substr(0, 120) << ")");
    }
  }

 private:
  std::string path_;
  torch::jit::script::Module module_;
};

// One rendered still against its photo; its truth and error images go into `staged`.
ViewScore ScoreView(const Workspace& ws, const TrainingScene& scene, const json& still, const fs::path& staged, Lpips* lpips) {
  ViewScore v;
  v.name = still.at("view");
  const auto it = std::find_if(scene.views.begin(), scene.views.end(), [&](const TrainingView& t) { return t.name == v.name; });
  if (it == scene.views.end()) throw Error(Msg() << ws.StillsPath().string() << ": view " << v.name << " is not in the scene; rerun `sparsenvs render`");
  const fs::path render_path = renders_layout::Still(ws.RendersDir(), Stem(v.name));
  const cv::Mat render = LoadImageRgb(render_path);
  const cv::Mat truth = TensorToImage(ToFloatImage(it->image));
  if (render.size() != truth.size())
    throw Error(Msg() << render_path.string() << ": is " << render.cols << "x" << render.rows << ", the scene's views " << truth.cols << "x"
                      << truth.rows << "; rerun `sparsenvs render`");
  v.psnr = Psnr(render, truth);
  v.ssim = Ssim(render, truth);
  if (lpips) v.lpips = lpips->Distance(render, truth);
  SaveImageRgb(metrics_layout::Truth(staged, Stem(v.name)), truth);
  SaveImageRgb(metrics_layout::ErrorMap(staged, Stem(v.name)), ErrorMap(render, truth));
  v.target = still.at("target");
  for (const auto& n : still.at("sources")) v.sources += (v.sources.empty() ? "" : " ") + n.get<std::string>();
  v.seconds = still.at("seconds");
  v.rays_per_second = still.at("rays_per_second");
  v.samples_per_ray = still.at("samples_per_ray");
  if (still.contains("near") && still.contains("far")) v.near = still["near"].get<double>(), v.far = still["far"].get<double>();
  return v;
}

std::string PerViewCsv(const std::vector<ViewScore>& views, bool lpips) {
  std::ostringstream csv;
  csv << "view,target,sources,psnr,ssim" << (lpips ? ",lpips" : "") << ",seconds,rays_per_second,samples_per_ray\n";
  for (const ViewScore& v : views) {
    csv << v.name << "," << v.target << "," << v.sources << "," << v.psnr << "," << v.ssim;
    if (lpips) csv << "," << *v.lpips;
    csv << "," << v.seconds << "," << v.rays_per_second << "," << v.samples_per_ray << "\n";
  }
  return csv.str();
}

// metrics.json: the means, how the stills were rendered (from stills.json), and every view.
json MetricsJson(const std::vector<ViewScore>& views, const json& stills) {
  json per_view = json::array();
  for (const ViewScore& v : views) {
    json row = {{"view", v.name}, {"target", v.target}, {"sources", v.sources}, {"psnr", v.psnr}, {"ssim", v.ssim},
                {"seconds", v.seconds}, {"rays_per_second", v.rays_per_second}, {"samples_per_ray", v.samples_per_ray}};
    if (v.lpips) row["lpips"] = *v.lpips;
    per_view.push_back(row);
  }
  const ScoreMeans m = MeanScores(views);
  json metrics = {{"targets", views.front().target}, {"views", views.size()}, {"psnr", m.psnr}, {"ssim", m.ssim},
                  {"seconds_per_view", m.seconds}, {"rays_per_second", m.rays_per_second}, {"weights", stills.value("weights", "")},
                  {"finetuned", stills.value("finetuned", false)}, {"finetune_steps", stills.value("finetune_steps", 0)},
                  {"resolution", stills.value("resolution", json::array())}, {"render_scale", stills.value("render_scale", 1.0)},
                  {"mirror_average", stills.value("mirror_average", false)}, {"per_view", per_view}};
  if (m.lpips) metrics["lpips"] = *m.lpips;
  return metrics;
}

}  // namespace

void EvalStageOptions::Check() const {
  if (workspace.empty()) throw Error("missing --workspace");
  if (!lpips.empty() && !fs::exists(lpips)) throw Error(Msg() << lpips << ": LPIPS weights not found");
}

void EvalStage(const EvalStageOptions& o) {
  const StageStart start(o.workspace);
  const Workspace& ws = start.ws;
  RequireStage(ws, StageName::kRender, "eval");
  const InferRecord infer = RequireInfer(ws, "eval");
  const json stills = json::parse(ReadFile(ws.StillsPath()), nullptr, false);
  if (stills.is_discarded() || !stills.contains("views")) throw Error(Msg() << ws.StillsPath().string() << ": malformed; rerun `sparsenvs render`");
  const TrainingScene scene = WorkspaceScene(ws, infer.resolution);
  std::optional<Lpips> lpips;
  if (!o.lpips.empty()) lpips.emplace(o.lpips);

  StagedDirectory staging(ws.MetricsDir());
  std::vector<ViewScore> views;
  json metrics;
  // stills.json is render's own file; one that a hand or a disk changed has fields of the wrong
  // kind, refused here in one line (nothing is written: the metrics are staged).
  try {
    const fs::path& staged = staging.path();
    fs::create_directories(metrics_layout::Views(staged));
    for (const json& still : stills["views"]) views.push_back(ScoreView(ws, scene, still, staged, lpips ? &*lpips : nullptr));
    if (views.empty()) throw Error(Msg() << ws.StillsPath().string() << ": no rendered views to evaluate");
    metrics = MetricsJson(views, stills);
    WriteFileAtomic(metrics_layout::Json(staged), metrics.dump(2) + "\n");
    WriteFileAtomic(metrics_layout::PerView(staged), PerViewCsv(views, lpips.has_value()));
    ReportInputs report;
    report.scene = scene.name;
    report.weights = stills.value("weights", "");
    report.finetuned = stills.value("finetuned", false);
    report.finetune_steps = stills.value("finetune_steps", 0);
    report.width = scene.width(), report.height = scene.height();
    report.render_scale = stills.value("render_scale", 1.0);
    report.mirror_average = stills.value("mirror_average", false);
    report.video = stills.value("video", "");
    report.finetune_curve = fs::exists(finetune_layout::Curve(ws.FinetuneDir()));
    if (report.finetune_curve) fs::copy_file(finetune_layout::Curve(ws.FinetuneDir()), metrics_layout::FinetuneCurve(staged));
    if (const auto finetune = ws.ReadStage(StageName::kFinetune); finetune && finetune->status == "done") {
      report.finetune_message = finetune->message;
      for (const json& row : finetune->params.value("held_out_check", json::array())) {
        auto db = [&](const char* key) {
          char text[16] = "n/a";  // NaN is written as null
          if (row.value(key, json()).is_number()) std::snprintf(text, sizeof text, "%.2f", row[key].get<double>());
          return std::string(text);
        };
        report.finetune_check.push_back({row.value("view", ""), std::to_string(row.value("pixels", 0)), db("base_psnr"), db("finetuned_psnr")});
      }
    }
    report.bench_plot = fs::exists(ws.BenchPlotPath());
    report.generated_at = UtcNow();
    for (int i : ViewsOfSplit(scene, "train")) report.source_photos.push_back("../" + ws.Relative(ws.ImagePath(scene.views[i].name)));
    for (const fs::path& dir : {ws.RendersDir(), ws.ExportsDir()}) {
      if (!fs::is_directory(dir)) continue;
      std::vector<std::string> files;
      for (const auto& e : fs::recursive_directory_iterator(dir))
        if (e.is_regular_file() && e.path().string().find(".tmp-") == std::string::npos) files.push_back("../" + ws.Relative(e.path()));
      std::sort(files.begin(), files.end());
      report.outputs.insert(report.outputs.end(), files.begin(), files.end());
    }
    WriteFileAtomic(metrics_layout::Report(staged), ReportHtml(report, views));
  } catch (const json::exception& e) {
    throw Error(Msg() << ws.StillsPath().string() << ": a field of the wrong kind (" << e.what() << "); rerun `sparsenvs render`");
  }
  staging.Commit();
  ws.WriteStage(StageName::kEval, DoneRecord(ws, RecordParams(EvalRecord{o.lpips}), {{ws.Relative(ws.StillsPath()), DigestFile(ws.StillsPath())}},
                                   {ws.MetricsDir()}, start.timer));
  std::printf("eval: %zu %s views, PSNR %.2f dB, SSIM %.3f, %.1f s per view; report %s\n", views.size(), views.front().target.c_str(),
              metrics["psnr"].get<double>(), metrics["ssim"].get<double>(), metrics["seconds_per_view"].get<double>(),
              ws.ReportPath().string().c_str());
}

}  // namespace sparsenvs
