#include "pipeline/stages/report.h"

#include <algorithm>
#include <cstdio>
#include <filesystem>
#include <opencv2/imgproc.hpp>
#include <sstream>

namespace sparsenvs {

cv::Mat ErrorMap(const cv::Mat& render, const cv::Mat& truth) {
  cv::Mat diff, grey(render.size(), CV_8U);
  cv::absdiff(render, truth, diff);
  diff.forEach<cv::Vec3f>([&](const cv::Vec3f& d, const int* pos) {
    grey.at<uint8_t>(pos[0], pos[1]) = static_cast<uint8_t>(std::clamp((d[0] + d[1] + d[2]) / 3 * 4 * 255, 0.0f, 255.0f));
  });
  cv::Mat bgr, rgb;
  cv::applyColorMap(grey, bgr, cv::COLORMAP_INFERNO);
  cv::cvtColor(bgr, rgb, cv::COLOR_BGR2RGB);
  rgb.convertTo(rgb, CV_32FC3, 1.0 / 255);
  return rgb;
}

std::string HtmlEscape(const std::string& text) {
  std::string out;
  for (char c : text) {
    if (c == '<') out += "&lt;";
    else if (c == '>') out += "&gt;";
    else if (c == '&') out += "&amp;";
    else if (c == '"') out += "&quot;";
    else out += c;
  }
  return out;
}

ScoreMeans MeanScores(const std::vector<ViewScore>& views) {
  ScoreMeans m;
  double lpips = 0;
  const bool with_lpips = !views.empty() && views.front().lpips.has_value();
  for (const ViewScore& v : views) {
    m.psnr += v.psnr, m.ssim += v.ssim, m.seconds += v.seconds, m.rays_per_second += v.rays_per_second;
    if (with_lpips) lpips += *v.lpips;
  }
  const double n = static_cast<double>(views.size());
  m.psnr /= n, m.ssim /= n, m.seconds /= n, m.rays_per_second /= n;
  if (with_lpips) m.lpips = lpips / n;
  return m;
}

namespace {

// A view's rows: its title, the four images, and its figures.
std::string ViewRows(const ViewScore& v) {
  // The depth map's colours (ColouriseDepth): turbo over inverse depth, red at near, blue at far.
  char depth_caption[128] = "depth: red near, blue far";
  if (v.near && v.far) std::snprintf(depth_caption, sizeof(depth_caption), "depth: red at %.3g, blue at %.3g", *v.near, *v.far);
  char cells[512];
  std::snprintf(cells, sizeof(cells), "<td colspan=4>PSNR %.2f dB &middot; SSIM %.3f &middot; %.1f s</td>", v.psnr, v.ssim, v.seconds);
  const std::string stem = HtmlEscape(std::filesystem::path(v.name).stem().string());
  // Each image is shown scaled to the column and links to the file at its full resolution.
  auto cell = [](const std::string& src, const std::string& caption) {
    return "<td><a href=\"" + src + "\"><img src=\"" + src + "\"></a><br>" + caption + "</td>";
  };
  std::ostringstream rows;
  rows << "<tr><th colspan=4>" << HtmlEscape(v.name) << " (" << HtmlEscape(v.target) << ", sources " << HtmlEscape(v.sources)
       << ")</th></tr>\n<tr>" << cell("views/" + stem + "_truth.png", "ground truth") << cell("../renders/views/" + stem + ".png", "render")
       << cell("views/" + stem + "_error.png", "|error| &times; 4") << cell("../renders/views/" + stem + "_depth.png", depth_caption)
       << "</tr>\n<tr>" << cells << "</tr>\n";
  return rows.str();
}

// The table of the views' means.
std::string SummaryTable(const std::vector<ViewScore>& views) {
  const ScoreMeans m = MeanScores(views);
  char summary[512];
  std::snprintf(summary, sizeof(summary),
                "<table class=summary><tr><th>targets</th><th>views</th><th>PSNR (dB)</th><th>SSIM</th>%s<th>s / view</th><th>rays/s</th></tr>"
                "<tr><td>%s</td><td>%zu</td><td>%.2f</td><td>%.3f</td>%s<td>%.1f</td><td>%.0f</td></tr></table>",
                m.lpips ? "<th>LPIPS</th>" : "", HtmlEscape(views.front().target).c_str(), views.size(), m.psnr, m.ssim,
                m.lpips ? ("<td>" + std::to_string(*m.lpips) + "</td>").c_str() : "", m.seconds, m.rays_per_second);
  return summary;
}

}  // namespace

std::string ReportHtml(const ReportInputs& in, const std::vector<ViewScore>& views) {
  std::string rows;
  for (const ViewScore& v : views) rows += ViewRows(v);
  std::string path;
  if (in.video.size() > 4 && in.video.substr(in.video.size() - 4) == ".gif") path = "<h2>Camera path</h2><img src=\"../renders/" + in.video + "\">";
  else if (!in.video.empty()) path = "<h2>Camera path</h2><video src=\"../renders/" + in.video + "\" controls loop autoplay muted></video>";
  std::string curve;
  if (in.finetune_curve || !in.finetune_check.empty()) {
    curve = "<h2>Fine-tuning</h2>\n";
    if (!in.finetune_message.empty()) curve += "<p>" + HtmlEscape(in.finetune_message) + "</p>\n";
    if (!in.finetune_check.empty()) {
      curve += "<table class=summary><tr><th>held-out patch of</th><th>pixels</th><th>base (dB)</th><th>fine-tuned (dB)</th></tr>\n";
      for (const auto& row : in.finetune_check)
        curve += "<tr><td>" + HtmlEscape(row[0]) + "</td><td>" + HtmlEscape(row[1]) + "</td><td>" + HtmlEscape(row[2]) + "</td><td>" +
                 HtmlEscape(row[3]) + "</td></tr>\n";
      curve += "</table>\n";
    }
    if (in.finetune_curve) curve += "<img class=wide src=\"finetune_curve.png\">";
  }
  const std::string speed = in.bench_plot ? "<h2>Speed against error</h2><img class=wide src=\"../bench/bench.png\">" : "";
  std::string sources;
  if (!in.source_photos.empty()) {
    sources = "<h2>Source photos</h2>\n<table><tr>";
    for (const std::string& p : in.source_photos)
      sources += "<td><img src=\"" + HtmlEscape(p) + "\"><br>" + HtmlEscape(std::filesystem::path(p).filename().string()) + "</td>";
    sources += "</tr></table>\n";
  }
  std::string outputs;
  if (!in.outputs.empty()) {
    outputs = "<h2>Files</h2>\n<ul class=files>\n";
    for (const std::string& p : in.outputs) {
      const std::string shown = p.rfind("../", 0) == 0 ? p.substr(3) : p;
      outputs += "<li><a href=\"" + HtmlEscape(p) + "\">" + HtmlEscape(shown) + "</a></li>\n";
    }
    outputs += "</ul>\n";
  }
  std::ostringstream html;
  html << "<!doctype html>\n<html><head><meta charset=utf-8><title>sparsenvs report: " << HtmlEscape(in.scene) << "</title>\n<style>"
       << "body{font-family:sans-serif;margin:2em;color:#222}table{border-collapse:collapse}td,th{padding:4px 8px;text-align:center}"
       << "table.summary td,table.summary th{border:1px solid #ccc}img{max-width:320px}img.wide{max-width:800px}</style></head><body>\n"
       << "<h1>sparsenvs report: " << HtmlEscape(in.scene) << "</h1>\n<p>Weights " << HtmlEscape(in.weights)
       << (in.finetuned ? " (fine-tuned " + std::to_string(in.finetune_steps) + " steps)" : " (no fine-tuning)") << ", " << in.width
       << "&times;" << in.height << ", rays at scale " << in.render_scale
       << (in.mirror_average ? ", averaged with the mirrored scene's renders" : "") << ", generated " << in.generated_at << ".</p>\n"
       << SummaryTable(views) << "\n" << sources << "<h2>Views</h2>\n<table>\n" << rows << "</table>\n" << path << curve << speed << outputs
       << "\n</body></html>\n";
  return html.str();
}

}  // namespace sparsenvs
