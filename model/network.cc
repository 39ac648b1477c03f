#include "model/network.h"

#include <ATen/autocast_mode.h>

#include <chrono>
#include <limits>
#include <mutex>
#include <stdexcept>

#include "model/bilinear.h"
#include "model/fused_kernels.h"

namespace sparsenvs {
namespace F = torch::nn::functional;
namespace {

torch::Tensor NegativeInfinity(const torch::Tensor& like) {
  return torch::full({}, -std::numeric_limits<double>::infinity(), like.options());
}

}  // namespace

Projection ProjectToViews(const SourceViews& s, const torch::Tensor& points) {
  // x_cam = R x + t for every view: [V,M,3]
  const torch::Tensor cam = torch::matmul(points.unsqueeze(0), s.rotation.transpose(1, 2)) + s.translation.unsqueeze(1);
  const torch::Tensor z = cam.select(2, 2);
  // In front of the camera by a scale-free margin (the ray is at most ~89.9999 deg off the axis),
  // so that the test means the same for a scene scaled by 1e-3 or 1e3.
  const torch::Tensor in_front = z > 1e-6 * cam.norm(2, -1);
  const torch::Tensor safe_z = torch::where(in_front, z, torch::ones_like(z));
  const torch::Tensor homogeneous = torch::matmul(cam, s.intrinsics.transpose(1, 2));  // [V,M,3]
  Projection p;
  p.pixels = homogeneous.narrow(2, 0, 2) / safe_z.unsqueeze(-1);
  const double width = static_cast<double>(s.images.size(3)), height = static_cast<double>(s.images.size(2));
  const torch::Tensor u = p.pixels.select(2, 0), v = p.pixels.select(2, 1);
  p.valid = in_front & (u >= 0) & (u < width) & (v >= 0) & (v < height);
  return p;
}

NetworkImpl::NetworkImpl(const NetworkConfig& c) : config(c) {
  config.Check();
  const int d = c.feature_dim, D = c.fusion_dim;
  feature_net = register_module("feature_net", FeatureNet(c));
  fusion_in = register_module("fusion_in", torch::nn::Linear(3 * d + c.PixelColourInputs(), D));
  class_token = register_parameter("class_token", torch::randn({1, 1, D}) * 0.02);
  fusion_layers = register_module("fusion_layers", torch::nn::ModuleList());
  if (c.fusion == "vit") {
    for (int i = 0; i < c.fusion_layers; ++i) fusion_layers->push_back(TransformerLayer(D, c.fusion_heads, 2 * D));
  } else {
    fusion_layers->push_back(SelfAttention(D, c.fusion_heads));
  }
  if (c.ray_position_frequencies > 0)
    ray_position = register_module("ray_position", torch::nn::Linear(2 * c.ray_position_frequencies, D));
  ray_attention = register_module("ray_attention", SelfAttention(D, c.ray_heads));
  ray_norm = register_module("ray_norm", torch::nn::LayerNorm(torch::nn::LayerNormOptions({D})));
  const int h = c.density_hidden;
  density_mlp = register_module("density_mlp", torch::nn::Sequential(torch::nn::Linear(D, h), torch::nn::ReLU(), torch::nn::Linear(h, h),
                                                                     torch::nn::ReLU(), torch::nn::Linear(h, h), torch::nn::ReLU(),
                                                                     torch::nn::Linear(h, 1)));
  color_in = register_module("color_in", torch::nn::Linear(3 * d + 4 + c.PixelColourInputs(), c.color_hidden));
  color_mlp = register_module("color_mlp", torch::nn::Sequential(torch::nn::ReLU(), torch::nn::Linear(c.color_hidden, c.color_hidden),
                                                                 torch::nn::ReLU(), torch::nn::Linear(c.color_hidden, 1)));
}

SourceViews NetworkImpl::Encode(const torch::Tensor& images, const torch::Tensor& intrinsics, const torch::Tensor& rotation,
                                const torch::Tensor& translation) {
  SourceViews s;
  s.images = images;
  s.features = feature_net(images);
  s.intrinsics = intrinsics;
  s.rotation = rotation;
  s.translation = translation;
  s.centres = -torch::matmul(rotation.transpose(1, 2), translation.unsqueeze(-1)).squeeze(-1);
  return s;
}

namespace {

// Adds the seconds from construction to destruction to (*profile)[name] when profile is set. Tiles
// rendered on several threads add to the same profile, so the update takes a lock.
class ProfileScope {
 public:
  ProfileScope(Profile* profile, const char* name) : profile_(profile), name_(name), start_(std::chrono::steady_clock::now()) {}
  ~ProfileScope() {
    if (!profile_) return;
    const double seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start_).count();
    static std::mutex mutex;
    const std::lock_guard<std::mutex> lock(mutex);
    (*profile_)[name_] += seconds;
  }
  ProfileScope(const ProfileScope&) = delete;
  ProfileScope& operator=(const ProfileScope&) = delete;

 private:
  Profile* profile_;
  const char* name_;
  std::chrono::steady_clock::time_point start_;
};

torch::Tensor UnitRows(const torch::Tensor& x) { return F::normalize(x, F::NormalizeFuncOptions().dim(-1)); }

}  // namespace

SampleFeatures NetworkImpl::FuseSamples(const SourceViews& s, const torch::Tensor& points, const torch::Tensor& directions, bool skip_unseen,
                                        const torch::Tensor& active) {
  Projection projection;
  {
    ProfileScope scope(profile, "project");
    projection = ProjectToViews(s, points);
    if (active.defined()) projection.valid = projection.valid & active.unsqueeze(0);
  }
  const int64_t m = points.size(0);
  const torch::Tensor count = projection.valid.sum(0).to(points.dtype());  // [M]
  if (skip_unseen) {
    const torch::Tensor seen = count > 0;
    if (seen.sum().item<int64_t>() < m) {
      const torch::Tensor index = seen.nonzero().squeeze(1);
      Projection kept{projection.pixels.index_select(1, index), projection.valid.index_select(1, index)};
      SampleFeatures inner = FuseProjected(s, points.index_select(0, index), directions.index_select(0, index), kept);
      SampleFeatures out;
      out.fused = torch::zeros({m, inner.fused.size(1)}, inner.fused.options()).index_copy(0, index, inner.fused);
      out.rgb = torch::zeros({m, 3}, inner.rgb.options()).index_copy(0, index, inner.rgb);
      out.count = count;
      return out;
    }
  }
  return FuseProjected(s, points, directions, projection);
}

// What the views say about M samples, before any learned layer: each view's feature and colour and
// their statistics over the views that see the sample.
struct NetworkImpl::ViewStatistics {
  torch::Tensor f_rows;        // [M*V,d] each view's feature
  torch::Tensor colours;       // [M,V,3] each view's colour
  torch::Tensor mean_var;      // [M,2d]  eq. (2) over the valid views
  torch::Tensor colour_rows;   // [M*V,3] pixel_colours: each view's colour less the mean (0 where unseen)
  torch::Tensor colour_stats;  // [M,6]   pixel_colours: the colours' mean and spread
  torch::Tensor ignore_views;  // [M,V]   true where the view does not see the sample
  torch::Tensor seen;          // [M,1]   some view sees the sample
  torch::Tensor count;         // [M]     views that see it
  int64_t m = 0, v = 0;
};

NetworkImpl::ViewStatistics NetworkImpl::Statistics(const SourceViews& s, const Projection& projection) {
  const double width = static_cast<double>(s.images.size(3)), height = static_cast<double>(s.images.size(2));
  ViewStatistics st;
  torch::Tensor f;
  {
    ProfileScope scope(profile, "lookup");
    f = BilinearLookup(s.features, projection.pixels, projection.valid, width, height);          // [M,V,d]
    st.colours = BilinearLookup(s.images, projection.pixels, projection.valid, width, height);  // [M,V,3]
  }
  st.m = f.size(0), st.v = f.size(1);
  const torch::Tensor valid = projection.valid.transpose(0, 1);  // [M,V]
  const torch::Tensor mask = valid.unsqueeze(-1).to(f.dtype());
  const torch::Tensor count = mask.sum(1);  // [M,1]
  st.seen = count > 0;
  st.count = count.squeeze(-1);
  st.ignore_views = ~valid;
  st.f_rows = f.reshape({st.m * st.v, config.feature_dim});

  // eq. (2): mean and variance over the valid views only.
  const torch::Tensor denominator = count.clamp_min(1);
  const torch::Tensor mean = (f * mask).sum(1) / denominator;  // [M,d]
  const torch::Tensor var = ((f - mean.unsqueeze(1)).pow(2) * mask).sum(1) / denominator;
  st.mean_var = torch::cat({mean, var}, -1);
  // Colour deviations are a few hundredths to a few tenths: scaled by kColourSpread, so that their
  // zero-started weights change what a token gets at a pace like the features' (Adam moves each
  // weight by about the rate).
  if (config.pixel_colours) {
    constexpr double kColourSpread = 4;
    const torch::Tensor colour_mean = (st.colours * mask).sum(1) / denominator;      // [M,3]
    const torch::Tensor deviation = (st.colours - colour_mean.unsqueeze(1)) * mask;  // [M,V,3]
    const torch::Tensor spread = (deviation.pow(2).sum(1) / denominator).sqrt();     // [M,3]
    st.colour_rows = (kColourSpread * deviation).reshape({st.m * st.v, 3});
    st.colour_stats = torch::cat({colour_mean, kColourSpread * spread}, -1);
  }
  return st;
}

torch::Tensor NetworkImpl::FuseViews(const ViewStatistics& st, const SourceViews& s, const torch::Tensor& points,
                                     const torch::Tensor& directions) {
  ProfileScope scope(profile, "view_fusion");
  const int64_t m = st.m, v = st.v, d = config.feature_dim, dd = config.fusion_dim;
  if (FusedFusionApplies(st)) return FusedViewFusion(FusionWeightsForKernel(), {st.f_rows, st.mean_var, st.colour_rows, st.colour_stats, st.ignore_views});
  // eq. (3): Linear([f || mean || var]) = W_f f + (W_mv [mean || var] + b); the second term is
  // computed once per sample instead of once per view (docs/design.md §6). Per-view products are
  // formed on [M*V, .] matrices: at::matmul would run a 3-D non-contiguous operand as M tiny
  // batched products.
  const torch::Tensor w_in = fusion_in->weight;
  torch::Tensor per_view_in = F::linear(st.f_rows, w_in.narrow(1, 0, d));
  torch::Tensor per_sample_in = F::linear(st.mean_var, w_in.narrow(1, d, 2 * d), fusion_in->bias);
  if (config.pixel_colours) {
    per_view_in = per_view_in + F::linear(st.colour_rows, w_in.narrow(1, 3 * d, 3));
    per_sample_in = per_sample_in + F::linear(st.colour_stats, w_in.narrow(1, 3 * d + 3, 6));
  }
  torch::Tensor tokens = per_view_in.view({m, v, dd}) + per_sample_in.unsqueeze(1);  // [M,V,D]
  const int64_t layers = static_cast<int64_t>(fusion_layers->size());
  auto run_layer = [&](int64_t i, const torch::Tensor& x, const torch::Tensor& ignore) {
    const auto& layer = (*fusion_layers)[i];
    if (auto t = layer->as<TransformerLayer>()) return t->forward(x, ignore);
    return x + layer->as<SelfAttention>()->forward(x, ignore);
  };
  torch::Tensor fused;
  if (config.use_class_token) {
    tokens = torch::cat({class_token.expand({m, 1, dd}), tokens}, 1);  // [M,1+V,D]
    const torch::Tensor ignore = torch::cat({torch::zeros({m, 1}, st.ignore_views.options()), st.ignore_views}, 1);
    if (layers == 0) {
      fused = tokens.select(1, 0);
    } else {
      for (int64_t i = 0; i + 1 < layers; ++i) tokens = run_layer(i, tokens, ignore);
      // Only the class token's row of the last layer is used: compute that row alone.
      const auto& last = (*fusion_layers)[layers - 1];
      if (auto t = last->as<TransformerLayer>()) fused = t->forward_first(tokens, ignore);
      else fused = tokens.select(1, 0) + last->as<SelfAttention>()->forward_first(tokens, ignore);
    }
  } else {
    // Ablation: no class token; the token of the valid view whose direction to the sample is
    // closest to the target ray's is the fused one. A sample no view sees keeps ignore rows
    // all-true, which softmax cannot take: let those attend to everything (zeroed below).
    const torch::Tensor ignore = st.ignore_views & st.seen;
    for (int64_t i = 0; i < layers; ++i) tokens = run_layer(i, tokens, ignore);
    const torch::Tensor to_sample = UnitRows(points.unsqueeze(0) - s.centres.unsqueeze(1));  // [V,M,3]
    torch::Tensor cosine = (to_sample.transpose(0, 1) * UnitRows(directions).unsqueeze(1)).sum(-1);  // [M,V]
    cosine = cosine.masked_fill(st.ignore_views, -2);
    const torch::Tensor nearest = cosine.argmax(1);
    fused = tokens.gather(1, nearest.view({m, 1, 1}).expand({m, 1, dd})).squeeze(1);
  }
  return fused * st.seen.to(fused.dtype());
}

namespace {

// Whether a fused kernel may stand in for a part of the network: the kernels are switched on for
// this thread (FusedKernelScope), no autocast, the inputs (the first one) float on the CPU, and
// autograd records nothing on the inputs or on the part's parameters (inference, or a fine-tune
// that trains other parts).
bool KernelMayRun(std::initializer_list<torch::Tensor> inputs, std::initializer_list<std::shared_ptr<torch::nn::Module>> modules) {
  if (!FusedKernelsEnabled() || at::autocast::is_cpu_enabled()) return false;
  const torch::Tensor& first = *inputs.begin();
  if (first.scalar_type() != torch::kFloat || !first.device().is_cpu()) return false;
  if (!torch::GradMode::is_enabled()) return true;
  for (const torch::Tensor& t : inputs)
    if (t.defined() && t.requires_grad()) return false;
  for (const auto& module : modules)
    for (const torch::Tensor& p : module->parameters())
      if (p.requires_grad()) return false;
  return true;
}

}  // namespace

bool NetworkImpl::FusedFusionApplies(const ViewStatistics& st) const {
  return config.fusion == "vit" && config.use_class_token && config.fusion_dim == kFusedFusionDim && !fusion_layers->is_empty() && st.v <= kFusedMaxViews &&
         KernelMayRun({st.f_rows, st.mean_var, st.colour_rows, st.colour_stats, class_token}, {fusion_in.ptr(), fusion_layers.ptr()});
}

FusionWeights NetworkImpl::FusionWeightsForKernel() const {
  const int64_t d = config.feature_dim;
  const torch::Tensor& w = fusion_in->weight;
  FusionWeights out;
  out.in_view = w.narrow(1, 0, d);
  out.in_sample = w.narrow(1, d, 2 * d);
  out.in_bias = fusion_in->bias;
  if (config.pixel_colours) out.in_colour = w.narrow(1, 3 * d, 3), out.in_colour_stats = w.narrow(1, 3 * d + 3, 6);
  out.class_token = class_token.reshape({-1});
  out.heads = config.fusion_heads;
  for (const auto& module : *fusion_layers) {
    const auto* t = module->as<TransformerLayer>();
    FusionLayerWeights l;
    l.norm1_weight = t->norm1->weight, l.norm1_bias = t->norm1->bias, l.norm1_eps = t->norm1->options.eps();
    l.norm2_weight = t->norm2->weight, l.norm2_bias = t->norm2->bias, l.norm2_eps = t->norm2->options.eps();
    l.qkv_weight = t->attention->qkv->weight, l.qkv_bias = t->attention->qkv->bias;
    l.out_weight = t->attention->out->weight, l.out_bias = t->attention->out->bias;
    l.ffn1_weight = t->ffn1->weight, l.ffn1_bias = t->ffn1->bias, l.ffn2_weight = t->ffn2->weight, l.ffn2_bias = t->ffn2->bias;
    out.layers.push_back(l);
  }
  return out;
}

bool NetworkImpl::FusedDensityApplies(const torch::Tensor& tokens) const {
  return config.fusion_dim == kFusedFusionDim && FusedDensityHiddenFits(config.density_hidden) &&
         KernelMayRun({tokens}, {ray_attention.ptr(), ray_norm.ptr(), density_mlp.ptr()});
}

bool NetworkImpl::FusedColourApplies(const ViewStatistics& st) const {
  return FusedColourHiddenFits(config.color_hidden) && st.v <= kFusedMaxViews &&
         KernelMayRun({st.f_rows, st.mean_var, st.colour_rows, st.colour_stats, st.colours}, {color_in.ptr(), color_mlp.ptr()});
}

ColourWeights NetworkImpl::ColourWeightsForKernel() const {
  const int64_t d = config.feature_dim;
  const torch::Tensor& w = color_in->weight;
  ColourWeights out;
  out.in_view = w.narrow(1, 0, d), out.in_sample = w.narrow(1, d, 2 * d), out.in_delta = w.narrow(1, 3 * d, 4), out.in_bias = color_in->bias;
  if (config.pixel_colours) out.in_colour = w.narrow(1, 3 * d + 4, 3), out.in_colour_stats = w.narrow(1, 3 * d + 7, 6);
  std::vector<const torch::nn::LinearImpl*> linears;
  for (const auto& module : color_mlp->children())
    if (const auto* linear = module->as<torch::nn::LinearImpl>()) linears.push_back(linear);
  out.mid_weight = linears.at(0)->weight, out.mid_bias = linears.at(0)->bias;
  out.out_weight = linears.at(1)->weight, out.out_bias = linears.at(1)->bias;
  return out;
}

DensityWeights NetworkImpl::DensityWeightsForKernel() const {
  DensityWeights out;
  out.qkv_weight = ray_attention->qkv->weight, out.qkv_bias = ray_attention->qkv->bias;
  out.out_weight = ray_attention->out->weight, out.out_bias = ray_attention->out->bias;
  out.heads = ray_attention->heads;
  out.norm_weight = ray_norm->weight, out.norm_bias = ray_norm->bias, out.norm_eps = ray_norm->options.eps();
  for (const auto& module : density_mlp->children()) {
    if (const auto* linear = module->as<torch::nn::LinearImpl>()) {
      out.mlp_weights.push_back(linear->weight);
      out.mlp_biases.push_back(linear->bias);
    }
  }
  return out;
}

torch::Tensor NetworkImpl::BlendColours(const ViewStatistics& st, const SourceViews& s, const torch::Tensor& points,
                                        const torch::Tensor& directions) {
  // eqs. (6-7): blend weights from [fea || delta_d], softmax over the valid views.
  ProfileScope scope(profile, "colour_head");
  const int64_t m = st.m, v = st.v, d = config.feature_dim;
  if (FusedColourApplies(st))
    return FusedColourBlend(ColourWeightsForKernel(), {st.f_rows, st.mean_var, st.colour_rows, st.colour_stats, st.ignore_views}, st.colours,
                            points, directions, s.centres);
  const torch::Tensor target = UnitRows(directions).unsqueeze(1);                       // [M,1,3]
  const torch::Tensor source = UnitRows(points.unsqueeze(1) - s.centres.unsqueeze(0));  // [M,V,3]
  const torch::Tensor delta = torch::cat({target - source, (target * source).sum(-1, true)}, -1);  // [M,V,4]
  const torch::Tensor w_c = color_in->weight;
  torch::Tensor per_view = F::linear(st.f_rows, w_c.narrow(1, 0, d)) + F::linear(delta.reshape({m * v, 4}), w_c.narrow(1, 3 * d, 4));
  torch::Tensor per_sample = F::linear(st.mean_var, w_c.narrow(1, d, 2 * d), color_in->bias);
  if (config.pixel_colours) {
    per_view = per_view + F::linear(st.colour_rows, w_c.narrow(1, 3 * d + 4, 3));
    per_sample = per_sample + F::linear(st.colour_stats, w_c.narrow(1, 3 * d + 7, 6));
  }
  const torch::Tensor hidden = per_view.view({m, v, config.color_hidden}) + per_sample.unsqueeze(1);  // [M,V,hidden]
  torch::Tensor logits = color_mlp->forward(hidden).squeeze(-1);                                        // [M,V]
  logits = torch::where(st.ignore_views & st.seen, NegativeInfinity(logits), logits);
  const torch::Tensor blend = torch::softmax(logits, 1) * st.seen.to(logits.dtype());
  return (blend.unsqueeze(-1) * st.colours).sum(1);
}

SampleFeatures NetworkImpl::FuseProjected(const SourceViews& s, const torch::Tensor& points, const torch::Tensor& directions,
                                          const Projection& projection) {
  const ViewStatistics st = Statistics(s, projection);
  SampleFeatures out;
  out.count = st.count;
  out.fused = FuseViews(st, s, points, directions);
  out.rgb = BlendColours(st, s, points, directions);
  return out;
}

torch::Tensor RayPositionCode(const torch::Tensor& position, int frequencies) {
  const torch::Tensor scales =
      torch::pow(2.0, torch::arange(frequencies, position.options())) * 3.14159265358979323846;  // [F]
  const torch::Tensor angles = position.unsqueeze(-1) * scales;                                      // [R,N,F]
  return torch::cat({torch::sin(angles), torch::cos(angles)}, -1);
}

torch::Tensor NetworkImpl::Density(const torch::Tensor& fused, const torch::Tensor& count, const torch::Tensor& position) {
  ProfileScope scope(profile, "ray_attention_density");
  // eq. (4): attention along each ray over the samples some view sees.
  const torch::Tensor seen = count > 0;
  torch::Tensor ray_ignore = ~seen;
  ray_ignore = ray_ignore & ~ray_ignore.all(1, true);  // a ray no view sees: attend to all (zeroed anyway)
  torch::Tensor tokens = fused;
  if (config.ray_position_frequencies > 0) {
    if (!position.defined()) throw std::invalid_argument("Density: this network reads the samples' positions on their rays; none given");
    tokens = fused + ray_position(RayPositionCode(position.to(fused.dtype()), config.ray_position_frequencies));
  }
  if (FusedDensityApplies(tokens)) return FusedDensity(DensityWeightsForKernel(), tokens, seen);
  const torch::Tensor along_ray = ray_norm(tokens + ray_attention(tokens, ray_ignore));
  // eq. (5): density; a sample no source view sees has none.
  return F::softplus(density_mlp->forward(along_ray)).squeeze(-1) * seen.to(fused.dtype());
}

SampleOutput NetworkImpl::forward(const SourceViews& s, const torch::Tensor& points, const torch::Tensor& directions,
                                  const torch::Tensor& position) {
  const int64_t r = points.size(0), n = points.size(1);
  const SampleFeatures features = FuseSamples(s, points.reshape({r * n, 3}), directions.repeat_interleave(n, 0));
  SampleOutput out;
  out.view_count = features.count.view({r, n});
  out.sigma = Density(features.fused.view({r, n, config.fusion_dim}), out.view_count, position);
  out.rgb = features.rgb.view({r, n, 3});
  return out;
}

}  // namespace sparsenvs
