#include "pipeline/stages/splat_fit.h"

#include <torch/torch.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <random>

#include "io/check.h"

namespace sparsenvs {
namespace {

const char* const kArrays[] = {"position", "log_scale", "rotation", "opacity", "sh"};
constexpr int kWidths[] = {3, 3, 4, 1, 3 * kSplatShCoefficients};
std::vector<float>& Array(Splats& s, int a) { return a == 0 ? s.position : a == 1 ? s.log_scale : a == 2 ? s.rotation : a == 3 ? s.opacity : s.sh; }
const std::vector<float>& Array(const Splats& s, int a) { return Array(const_cast<Splats&>(s), a); }

// The 11 x 11 Gaussian window (sigma 1.5) as a separable [3,1,11,1] / [3,1,1,11] pair.
std::pair<torch::Tensor, torch::Tensor> SsimWindow() {
  torch::Tensor g = torch::arange(11, torch::kFloat) - 5;
  g = torch::exp(-g * g / (2 * 1.5 * 1.5));
  g = g / g.sum();
  return {g.view({1, 1, 11, 1}).repeat({3, 1, 1, 1}), g.view({1, 1, 1, 11}).repeat({3, 1, 1, 1})};
}

torch::Tensor Blur(const torch::Tensor& x, const std::pair<torch::Tensor, torch::Tensor>& w) {
  namespace F = torch::nn::functional;
  const auto grouped = F::Conv2dFuncOptions().groups(3);
  return F::conv2d(F::conv2d(x, w.first, grouped), w.second, grouped);
}

struct ViewLoss {
  double loss = 0, mse = 0;
  std::vector<float> grad_rgb, grad_depth;
};

// The loss of one render against its view, and its gradients with respect to the render.
ViewLoss Loss(const SplatImage& img, const FitView& view, const SplatFitOptions& o, double weight) {
  const int w = img.width, h = img.height;
  torch::Tensor rgb = torch::from_blob(const_cast<float*>(img.rgb.data()), {1, 3, h, w}, torch::kFloat).clone().requires_grad_(true);
  const torch::Tensor truth = torch::from_blob(const_cast<float*>(view.rgb.data()), {1, 3, h, w}, torch::kFloat);
  const torch::Tensor mask = view.mask.empty() ? torch::ones({1, 1, h, w}) : torch::from_blob(const_cast<float*>(view.mask.data()), {1, 1, h, w}, torch::kFloat);
  const torch::Tensor count = mask.sum().clamp_min(1);
  const torch::Tensor diff = rgb - truth;
  const torch::Tensor l1 = (diff.abs() * mask).sum() / (3 * count);
  torch::Tensor loss = (1 - o.ssim_weight) * l1;
  if (o.ssim_weight > 0 && w > 11 && h > 11) {
    static const auto window = SsimWindow();
    const torch::Tensor mx = Blur(rgb, window), my = Blur(truth, window);
    const torch::Tensor sxx = Blur(rgb * rgb, window) - mx * mx, syy = Blur(truth * truth, window) - my * my;
    const torch::Tensor sxy = Blur(rgb * truth, window) - mx * my;
    const double c1 = 1e-4, c2 = 9e-4;
    const torch::Tensor ssim = ((2 * mx * my + c1) * (2 * sxy + c2)) / ((mx * mx + my * my + c1) * (sxx + syy + c2));
    // Only windows that hold no masked pixel: a window reaching into a held-out patch would carry
    // the patch's pixels into the loss.
    const torch::Tensor whole = 1 - torch::max_pool2d(1 - mask, {11, 11}, {1, 1}, {5, 5});
    const torch::Tensor m = whole.narrow(2, 5, h - 10).narrow(3, 5, w - 10);
    loss = loss + o.ssim_weight * (1 - (ssim * m).sum() / (3 * m.sum().clamp_min(1)));
  }
  torch::Tensor depth;
  if (o.depth_weight > 0 && !view.depth.empty()) {
    depth = torch::from_blob(const_cast<float*>(img.depth.data()), {1, 1, h, w}, torch::kFloat).clone().requires_grad_(true);
    const torch::Tensor target = torch::from_blob(const_cast<float*>(view.depth.data()), {1, 1, h, w}, torch::kFloat);
    const torch::Tensor has = (target > 0).to(torch::kFloat) * mask;
    loss = loss + o.depth_weight * ((depth - target).abs() / target.clamp_min(1e-6) * has).sum() / has.sum().clamp_min(1);
  }
  loss = loss * weight;
  loss.backward();
  ViewLoss out;
  out.loss = loss.item<double>();
  out.mse = ((diff.detach() * diff.detach()) * mask).sum().item<double>() / (3 * count.item<double>());
  const torch::Tensor g = rgb.grad().contiguous();
  out.grad_rgb.assign(g.data_ptr<float>(), g.data_ptr<float>() + g.numel());
  if (depth.defined()) {
    const torch::Tensor gd = depth.grad().contiguous();
    out.grad_depth.assign(gd.data_ptr<float>(), gd.data_ptr<float>() + gd.numel());
  }
  return out;
}

bool Finite(const std::vector<float>& v) {
  return std::all_of(v.begin(), v.end(), [](float x) { return std::isfinite(x); });
}

void Keep(Splats* s, const std::vector<char>& keep) {
  for (int a = 0; a < 5; ++a) {
    std::vector<float>& v = Array(*s, a);
    size_t out = 0;
    for (size_t i = 0; i < keep.size(); ++i)
      if (keep[i])
        for (int k = 0; k < kWidths[a]; ++k) v[out++] = v[kWidths[a] * i + k];
    v.resize(out);
  }
}

void Append(Splats* to, const Splats& from, size_t i) {
  for (int a = 0; a < 5; ++a) {
    const std::vector<float>& v = Array(from, a);
    Array(*to, a).insert(Array(*to, a).end(), v.begin() + kWidths[a] * i, v.begin() + kWidths[a] * (i + 1));
  }
}

// 3D Gaussian splatting's adaptive density control: clone small Gaussians with a large mean
// screen-space gradient, split large ones in two (drawn from themselves, scales divided by 1.6),
// prune those nearly transparent. Adam's moments start at zero for the new ones.
void Densify(const SplatFitOptions& o, SplatFitState* s, std::mt19937& rng, bool grow) {
  Splats& sp = s->splats;
  const size_t n = sp.size();
  std::vector<char> keep(n, 1);
  Splats added;
  size_t room = o.max_splats > static_cast<int>(n) ? o.max_splats - n : 0;
  std::normal_distribution<float> normal;
  for (size_t i = 0; i < n && grow; ++i) {
    const float grad = s->grad_count[i] > 0 ? s->grad_accum[i] / s->grad_count[i] : 0;
    if (!(grad >= o.grad_threshold) || room == 0) continue;
    const float* ls = &sp.log_scale[3 * i];
    const float largest = std::exp(std::max({ls[0], ls[1], ls[2]}));
    if (largest <= o.percent_dense * s->extent) {
      Append(&added, sp, i);
      --room;
      continue;
    }
    if (room < 2) continue;
    const std::array<double, 9> R = SplatRotation(sp, i);
    for (int copy = 0; copy < 2; ++copy) {
      Append(&added, sp, i);
      const size_t j = added.size() - 1;
      float d[3];
      for (int k = 0; k < 3; ++k) d[k] = normal(rng) * std::exp(ls[k]);
      for (int r = 0; r < 3; ++r) added.position[3 * j + r] += static_cast<float>(R[3 * r] * d[0] + R[3 * r + 1] * d[1] + R[3 * r + 2] * d[2]);
      for (int k = 0; k < 3; ++k) added.log_scale[3 * j + k] = ls[k] - std::log(1.6f);
    }
    keep[i] = 0;
    room -= 2;
  }
  for (size_t i = 0; i < n; ++i)
    if (1 / (1 + std::exp(-sp.opacity[i])) < o.min_opacity) keep[i] = 0;
  for (Splats* m : {&s->adam_m, &s->adam_v}) Keep(m, keep);
  Keep(&sp, keep);
  for (size_t i = 0; i < added.size(); ++i) {
    Append(&sp, added, i);
    for (Splats* m : {&s->adam_m, &s->adam_v}) {
      Splats zero;
      zero.Resize(1);
      Append(m, zero, 0);
    }
  }
  s->grad_accum.assign(sp.size(), 0), s->grad_count.assign(sp.size(), 0);
}

}  // namespace

void FitSplats(const std::vector<FitView>& views, const SplatFitOptions& o, SplatFitState* s,
               const std::function<void(const SplatFitState&, const SplatFitLog&)>& every) {
  if (views.empty()) throw Error("splat fit: no views to fit");
  std::vector<int> photos, pseudo;
  for (size_t i = 0; i < views.size(); ++i) (views[i].pseudo ? pseudo : photos).push_back(static_cast<int>(i));
  if (photos.empty()) throw Error("splat fit: no photo among the views");
  const int n0 = static_cast<int>(s->splats.size());
  if (s->adam_m.size() != s->splats.size()) s->adam_m.Resize(n0), s->adam_v.Resize(n0);
  if (s->grad_accum.size() != s->splats.size()) s->grad_accum.assign(n0, 0), s->grad_count.assign(n0, 0);
  const double lrs[] = {o.lr_position * s->extent, o.lr_scale, o.lr_rotation, o.lr_opacity, o.lr_sh_dc};
  const double beta1 = 0.9, beta2 = 0.999, eps = 1e-15;
  while (s->step < o.steps) {
    const auto start = std::chrono::steady_clock::now();
    const int step = s->step + 1;
    // Everything random in a step comes from (seed, step): a resumed fit draws what the unbroken one drew.
    std::mt19937 rng(static_cast<uint32_t>(o.seed) * 1000003u + static_cast<uint32_t>(step));
    const bool on_pseudo = !pseudo.empty() && std::uniform_real_distribution<double>(0, 1)(rng) < o.pseudo_share;
    const std::vector<int>& pool = on_pseudo ? pseudo : photos;
    const FitView& view = views[pool[std::uniform_int_distribution<size_t>(0, pool.size() - 1)(rng)]];
    RasterState raster;
    const SplatImage img = Rasterize(s->splats, view.camera, o.background, &raster);
    const ViewLoss loss = Loss(img, view, o, on_pseudo ? o.pseudo_weight : 1.0);
    SplatGrads grads;
    std::vector<float> mean2d;
    RasterizeBackward(s->splats, raster, loss.grad_rgb, loss.grad_depth, &grads, &mean2d);
    bool finite = std::isfinite(loss.loss);
    for (int a = 0; a < 5 && finite; ++a) finite = Finite(Array(grads, a));
    if (!finite)
      throw Error(Msg() << "splat fit: step " << step << " on " << view.name
                        << " gave a non-finite loss or gradient; the step was refused and the state of step " << s->step << " kept");
    // Adam, with the position's rate decayed exponentially to 1 % over the steps.
    const double t = static_cast<double>(step) / std::max(1, o.steps);
    // In place: with finite gradients Adam's step is bounded (|m| / sqrt(v) <= 1 / sqrt(1 - beta2)).
    Splats& updated = s->splats;
    SplatGrads &m = s->adam_m, &v = s->adam_v;
    const double bc1 = 1 - std::pow(beta1, step), bc2 = 1 - std::pow(beta2, step);
    for (int a = 0; a < 5; ++a) {
      const double lr_a = a == 0 ? lrs[0] * std::pow(0.01, t) : lrs[a];
      std::vector<float>& p = Array(updated, a);
      const std::vector<float>& g = Array(grads, a);
      std::vector<float>& ma = Array(m, a);
      std::vector<float>& va = Array(v, a);
      for (size_t i = 0; i < p.size(); ++i) {
        const double lr_i = a == 4 && i % kSplatShCoefficients != 0 ? o.lr_sh_rest : lr_a;
        ma[i] = static_cast<float>(beta1 * ma[i] + (1 - beta1) * g[i]);
        va[i] = static_cast<float>(beta2 * va[i] + (1 - beta2) * g[i] * g[i]);
        p[i] -= static_cast<float>(lr_i * (ma[i] / bc1) / (std::sqrt(va[i] / bc2) + eps));
      }
    }
    s->step = step;
    // Screen-space gradient in 3D Gaussian splatting's units (normalised device coordinates: x W/2).
    for (size_t i = 0; i < mean2d.size(); ++i)
      if (raster.projected.rect[4 * i] < raster.projected.rect[4 * i + 2])
        s->grad_accum[i] += mean2d[i] * 0.5f * view.camera.width, s->grad_count[i] += 1;
    const int from = static_cast<int>(o.densify_from * o.steps), until = static_cast<int>(o.densify_until * o.steps);
    if (o.densify_every > 0 && step % o.densify_every == 0 && step > from && step <= until) {
      Densify(o, s, rng, true);
      if (o.opacity_reset_every > 0 && step % o.opacity_reset_every == 0) {
        const float cap = std::log(0.01f / 0.99f);
        for (float& x : s->splats.opacity) x = std::min(x, cap);
      }
    }
    SplatFitLog log;
    log.step = step, log.loss = loss.loss, log.psnr = -10 * std::log10(std::max(loss.mse, 1e-12)), log.splats = s->splats.size();
    log.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
    if (every) every(*s, log);
  }
}

void PutSplatState(const SplatFitState& s, Checkpoint* c) {
  auto put = [c](const std::string& name, const std::vector<float>& v) {
    c->tensors[name] = torch::from_blob(const_cast<float*>(v.data()), {static_cast<int64_t>(v.size())}, torch::kFloat).clone();
  };
  for (int a = 0; a < 5; ++a) {
    put(std::string("splats/") + kArrays[a], Array(s.splats, a));
    put(std::string("adam_m/") + kArrays[a], Array(s.adam_m, a));
    put(std::string("adam_v/") + kArrays[a], Array(s.adam_v, a));
  }
  put("stats/grad_accum", s.grad_accum), put("stats/grad_count", s.grad_count);
  c->meta["step"] = s.step, c->meta["extent"] = s.extent, c->meta["splats"] = s.splats.size();
}

SplatFitState GetSplatState(const Checkpoint& c, const std::string& origin) {
  auto get = [&](const std::string& name) {
    const auto it = c.tensors.find(name);
    if (it == c.tensors.end()) throw Error(Msg() << origin << ": no tensor '" << name << "' (not a splat checkpoint)");
    const torch::Tensor t = it->second.to(torch::kFloat).contiguous().view({-1});
    return std::vector<float>(t.data_ptr<float>(), t.data_ptr<float>() + t.numel());
  };
  SplatFitState s;
  for (int a = 0; a < 5; ++a) {
    Array(s.splats, a) = get(std::string("splats/") + kArrays[a]);
    Array(s.adam_m, a) = get(std::string("adam_m/") + kArrays[a]);
    Array(s.adam_v, a) = get(std::string("adam_v/") + kArrays[a]);
  }
  s.grad_accum = get("stats/grad_accum"), s.grad_count = get("stats/grad_count");
  try {
    s.splats.CheckShapes(), s.adam_m.CheckShapes(), s.adam_v.CheckShapes();
  } catch (const std::invalid_argument& e) {
    throw Error(Msg() << origin << ": " << e.what());
  }
  if (s.adam_m.size() != s.splats.size() || s.adam_v.size() != s.splats.size() || s.grad_accum.size() != s.splats.size() ||
      s.grad_count.size() != s.splats.size())
    throw Error(Msg() << origin << ": the arrays of the splat checkpoint disagree in length");
  s.step = MetaValue(c.meta, "step", 0, origin);
  s.extent = MetaValue(c.meta, "extent", 1.0, origin);
  return s;
}

}  // namespace sparsenvs
