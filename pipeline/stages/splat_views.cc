#include "pipeline/stages/splat_views.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>

#include "io/check.h"
#include "pipeline/stages/camera_path.h"
#include "pipeline/stages/stage_inputs.h"

namespace sparsenvs {

SplatCamera ToSplatCamera(const Camera& camera, const Rigid3& cam_from_world, double near) {
  SplatCamera c;
  c.width = camera.width, c.height = camera.height;
  c.fx = camera.fx, c.fy = camera.fy, c.cx = camera.cx, c.cy = camera.cy;
  for (int i = 0; i < 9; ++i) c.rotation[i] = cam_from_world.rotation(i / 3, i % 3);
  for (int k = 0; k < 3; ++k) c.centre[k] = cam_from_world.centre[k];
  c.near = near;
  return c;
}

std::vector<Rigid3> PseudoPoses(const TrainingScene& scene, int count) {
  if (count <= 0) return {};
  std::vector<int> all(scene.views.size());
  for (size_t i = 0; i < all.size(); ++i) all[i] = static_cast<int>(i);
  return CameraPath(scene, all, count, "auto");
}

namespace {

std::vector<float> Planar(const cv::Mat& rgb) {
  const int h = rgb.rows, w = rgb.cols;
  std::vector<float> out(3 * h * w);
  for (int y = 0; y < h; ++y)
    for (int x = 0; x < w; ++x) {
      const cv::Vec3f c = rgb.at<cv::Vec3f>(y, x);
      for (int ch = 0; ch < 3; ++ch) out[ch * h * w + y * w + x] = std::clamp(c[ch], 0.0f, 1.0f);
    }
  return out;
}

std::vector<float> Plane(const cv::Mat& m) {
  std::vector<float> out(m.rows * m.cols);
  for (int y = 0; y < m.rows; ++y)
    for (int x = 0; x < m.cols; ++x) out[y * m.cols + x] = m.at<float>(y, x);
  return out;
}

// Gaussians at every `stride`-th pixel of a render where its opacity reaches min_alpha, at the
// render's depth, of the colour `rgb` ([3,H,W]) there.
void BackProject(const TrainingView& view, const ViewResult& render, const std::vector<float>& rgb, int stride, const SplatSeedOptions& o,
                 Splats* out) {
  const Camera& c = view.camera;
  const Eigen::Matrix3d world_from_cam = view.cam_from_world.rotation.transpose();
  const int w = c.width, h = c.height;
  const float logit = static_cast<float>(std::log(o.opacity / (1 - o.opacity)));
  for (int y = stride / 2; y < h; y += stride)
    for (int x = stride / 2; x < w; x += stride) {
      const float alpha = render.opacity.at<float>(y, x);
      const double d = render.depth.at<float>(y, x);  // the expected depth of what the ray hit
      if (!(alpha >= o.min_alpha) || !(d > 0) || !std::isfinite(d)) continue;
      const Eigen::Vector3d in_cam(d * (x + 0.5 - c.cx) / c.fx, d * (y + 0.5 - c.cy) / c.fy, d);
      const Eigen::Vector3d p = world_from_cam * in_cam + view.cam_from_world.centre;
      const float s = static_cast<float>(std::log(o.scale * stride * d / std::sqrt(c.fx * c.fy)));
      out->position.insert(out->position.end(), {static_cast<float>(p.x()), static_cast<float>(p.y()), static_cast<float>(p.z())});
      out->log_scale.insert(out->log_scale.end(), {s, s, s});
      out->rotation.insert(out->rotation.end(), {1, 0, 0, 0});
      out->opacity.push_back(logit);
      for (int ch = 0; ch < 3; ++ch) out->sh.insert(out->sh.end(), {(rgb[ch * w * h + y * w + x] - 0.5f) / kShC0, 0, 0, 0});
    }
}

}  // namespace

SplatSeed SeedSplats(Network& network, const TrainingScene& scene, const ViewConfig& base_config, const SplatSeedOptions& o) {
  const auto start = std::chrono::steady_clock::now();
  torch::NoGradGuard no_grad;
  const int n = static_cast<int>(scene.views.size());
  if (n < 2) throw Error("splat seed: at least two source views are needed");
  SplatSeed seed;
  ViewConfig config = base_config;
  config.render_scale = o.render_scale;
  config.progress = {};
  FeatureCache cache;
  std::vector<int> all(n);
  for (int i = 0; i < n; ++i) all[i] = i;
  double near = 1e300;
  for (const TrainingView& v : scene.views) near = std::min(near, RayRange(v).first);
  auto others_of = [&](int k) {
    std::vector<int> others;
    for (int i : all)
      if (i != k) others.push_back(i);
    return NearestViews(scene, k, others, 3);
  };
  // The held-out patches filled with the network's render of them from the other sources. Those
  // are rendered from photos whose own patches hold their mean colour outside the patch, so that no
  // patch's pixels reach another's fill (and through it the seeds and the pseudo-views).
  TrainingScene patched = scene, neutral = scene;
  std::vector<std::vector<float>> photos(n), masks(n);
  for (int k = 0; k < n; ++k) {
    const TrainingView& view = scene.views[k];
    const torch::Tensor original = ViewImage(view);  // decoded once (a lazy view reads its file)
    const torch::Tensor image = ToFloatImage(original).contiguous();
    photos[k].assign(image.data_ptr<float>(), image.data_ptr<float>() + image.numel());
    // Planar copies ([3,H,W] in memory): a view's image may be a permuted [H,W,3] buffer.
    patched.views[k].image = original.clone(at::MemoryFormat::Contiguous);
    neutral.views[k].image = original.clone(at::MemoryFormat::Contiguous);
    if (!view.supervision.trainable.defined()) continue;
    const int pixels = view.camera.width * view.camera.height;
    masks[k].assign(pixels, 0.0f);
    const torch::Tensor t = view.supervision.trainable.to(torch::kLong).contiguous();
    for (int64_t i = 0; i < t.numel(); ++i) masks[k][t.data_ptr<int64_t>()[i]] = 1.0f;
    uint8_t* bytes = neutral.views[k].image.data_ptr<uint8_t>();
    for (int ch = 0; ch < 3; ++ch) {
      double sum = 0, count = 0;
      for (int i = 0; i < pixels; ++i)
        if (masks[k][i] != 0) sum += bytes[ch * pixels + i], ++count;
      const auto mean = static_cast<uint8_t>(std::lround(count > 0 ? sum / count : 128));
      for (int i = 0; i < pixels; ++i)
        if (masks[k][i] == 0) bytes[ch * pixels + i] = mean;
    }
  }
  for (int k = 0; k < n; ++k) {
    if (masks[k].empty()) continue;
    const int pixels = static_cast<int>(masks[k].size());
    const std::vector<float> rendered = Planar(RenderView(network, neutral, k, others_of(k), config, &cache).rgb);
    uint8_t* bytes = patched.views[k].image.data_ptr<uint8_t>();
    for (int ch = 0; ch < 3; ++ch)
      for (int i = 0; i < pixels; ++i)
        if (masks[k][i] == 0) bytes[ch * pixels + i] = static_cast<uint8_t>(std::lround(255 * rendered[ch * pixels + i]));
  }
  FeatureCache patched_cache;
  // Each source from the others (as the network was trained), its colours the photo's outside the
  // held-out patch, the network's inside it.
  for (int k = 0; k < n; ++k) {
    const TrainingView& view = patched.views[k];
    const ViewResult r = RenderView(network, patched, k, others_of(k), config, &patched_cache);
    FitView fit;
    fit.name = view.name;
    fit.camera = ToSplatCamera(view.camera, view.cam_from_world, 0.5 * near);
    fit.rgb = photos[k];
    fit.mask = masks[k];
    std::vector<float> colours = fit.rgb;
    const std::vector<float> rendered = Planar(r.rgb);
    for (size_t i = 0; i < fit.mask.size(); ++i)
      if (fit.mask[i] == 0)
        for (int ch = 0; ch < 3; ++ch) colours[ch * fit.mask.size() + i] = rendered[ch * fit.mask.size() + i];
    BackProject(view, r, colours, o.source_stride, o, &seed.splats);
    seed.views.push_back(std::move(fit));
  }
  {
    TrainingScene with = patched;
    const std::vector<Rigid3> poses = PseudoPoses(scene, o.pseudo_views);
    for (size_t p = 0; p < poses.size(); ++p) {
      TrainingView v;
      v.name = "pseudo_" + std::to_string(p);
      v.split = "pseudo";
      v.camera = scene.views.front().camera;
      v.cam_from_world = poses[p];
      v.tensors = ToTensors(v.camera, v.cam_from_world);
      v.near = scene.views.front().near, v.far = scene.views.front().far;
      for (const TrainingView& s : scene.views) v.near = std::min(v.near, s.near), v.far = std::max(v.far, s.far);
      with.views.push_back(v);
      const int t = static_cast<int>(with.views.size()) - 1;
      const ViewResult r = RenderView(network, with, t, NearestViews(with, t, all, 3), config, &patched_cache);
      FitView fit;
      fit.name = v.name;
      fit.pseudo = true;
      fit.camera = ToSplatCamera(v.camera, v.cam_from_world, 0.5 * near);
      fit.rgb = Planar(r.rgb);
      std::vector<float> depth = Plane(r.depth), alpha = Plane(r.opacity);  // the expected depth of what each ray hit
      for (size_t i = 0; i < depth.size(); ++i) depth[i] = alpha[i] >= o.min_alpha ? depth[i] : 0;
      fit.depth = depth;
      BackProject(v, r, fit.rgb, o.pseudo_stride, o, &seed.splats);
      seed.views.push_back(std::move(fit));
    }
  }
  Eigen::Vector3d mean = Eigen::Vector3d::Zero();
  for (const TrainingView& v : scene.views) mean += v.cam_from_world.centre / n;
  double radius = 0;
  for (const TrainingView& v : scene.views) radius = std::max(radius, (v.cam_from_world.centre - mean).norm());
  seed.extent = 1.1 * std::max(radius, 1e-3);
  seed.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  return seed;
}

SplatView RenderSplatView(const Splats& splats, const Camera& camera, const Rigid3& cam_from_world, double near,
                          const std::array<float, 3>& background) {
  const auto start = std::chrono::steady_clock::now();
  const SplatImage img = Rasterize(splats, ToSplatCamera(camera, cam_from_world, near), background);
  const int w = img.width, h = img.height, plane = w * h;
  SplatView v;
  v.rgb.create(h, w, CV_32FC3), v.depth.create(h, w, CV_32F), v.opacity.create(h, w, CV_32F);
  for (int y = 0; y < h; ++y)
    for (int x = 0; x < w; ++x) {
      const int i = y * w + x;
      v.rgb.at<cv::Vec3f>(y, x) = cv::Vec3f(img.rgb[i], img.rgb[plane + i], img.rgb[2 * plane + i]);
      v.opacity.at<float>(y, x) = img.alpha[i];
      v.depth.at<float>(y, x) = img.alpha[i] > 1e-4f ? img.depth[i] / img.alpha[i] : 0;
    }
  v.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  return v;
}

void PutFitViews(const std::vector<FitView>& views, Checkpoint* c) {
  nlohmann::json list = nlohmann::json::array();
  auto put = [c](const std::string& name, const std::vector<float>& v) {
    c->tensors[name] = torch::from_blob(const_cast<float*>(v.data()), {static_cast<int64_t>(v.size())}, torch::kFloat).clone();
  };
  for (size_t i = 0; i < views.size(); ++i) {
    const FitView& v = views[i];
    const SplatCamera& k = v.camera;
    list.push_back({{"name", v.name}, {"pseudo", v.pseudo}, {"width", k.width}, {"height", k.height}, {"fx", k.fx}, {"fy", k.fy}, {"cx", k.cx},
                    {"cy", k.cy}, {"rotation", k.rotation}, {"centre", k.centre}, {"near", k.near}});
    const std::string key = "views/" + std::to_string(i) + "/";
    put(key + "rgb", v.rgb), put(key + "mask", v.mask), put(key + "depth", v.depth);
  }
  c->meta["views"] = list;
}

std::vector<FitView> GetFitViews(const Checkpoint& c, const std::string& origin) {
  if (!c.meta.contains("views") || !c.meta["views"].is_array()) throw Error(Msg() << origin << ": holds no splat-fit views");
  std::vector<FitView> views;
  try {
    for (size_t i = 0; i < c.meta["views"].size(); ++i) {
      const nlohmann::json& j = c.meta["views"][i];
      FitView v;
      v.name = j.at("name").get<std::string>(), v.pseudo = j.at("pseudo").get<bool>();
      SplatCamera& k = v.camera;
      k.width = j.at("width").get<int>(), k.height = j.at("height").get<int>();
      k.fx = j.at("fx").get<double>(), k.fy = j.at("fy").get<double>(), k.cx = j.at("cx").get<double>(), k.cy = j.at("cy").get<double>();
      k.rotation = j.at("rotation").get<std::array<double, 9>>(), k.centre = j.at("centre").get<std::array<double, 3>>();
      k.near = j.at("near").get<double>();
      const std::string key = "views/" + std::to_string(i) + "/";
      auto get = [&](const std::string& name, size_t expected, bool may_be_empty) {
        const auto it = c.tensors.find(key + name);
        if (it == c.tensors.end()) throw Error(Msg() << origin << ": no tensor '" << key << name << "'");
        const torch::Tensor t = it->second.to(torch::kFloat).contiguous().view({-1});
        if (!(static_cast<size_t>(t.numel()) == expected || (may_be_empty && t.numel() == 0)))
          throw Error(Msg() << origin << ": '" << key << name << "' holds " << t.numel() << " values, not " << expected);
        return std::vector<float>(t.data_ptr<float>(), t.data_ptr<float>() + t.numel());
      };
      const size_t pixels = static_cast<size_t>(k.width) * k.height;
      v.rgb = get("rgb", 3 * pixels, false), v.mask = get("mask", pixels, true), v.depth = get("depth", pixels, true);
      views.push_back(std::move(v));
    }
  } catch (const nlohmann::json::exception& e) {
    throw Error(Msg() << origin << ": its splat-fit views are malformed (" << e.what() << ")");
  }
  return views;
}

}  // namespace sparsenvs
