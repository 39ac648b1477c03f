#include "pipeline/datagen/furniture.h"

#include <assimp/postprocess.h>
#include <assimp/scene.h>
#include <stdlib.h>
#include <zip.h>

#include <algorithm>
#include <assimp/Importer.hpp>
#include <atomic>
#include <chrono>
#include <cmath>
#include <fstream>
#include <iomanip>
#include <iostream>
#include <map>
#include <mutex>
#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <random>
#include <set>
#include <sstream>
#include <thread>

#include "io/atomic_file.h"
#include "io/check.h"
#include "io/json_file.h"
#include "pipeline/datagen/furniture_archive.h"
#include "pipeline/datagen/synth.h"

namespace sparsenvs {
namespace fs = std::filesystem;
using Eigen::Vector3d;
using Eigen::Vector3f;
using nlohmann::json;
using namespace furniture_internal;
namespace {

// ---- scene generation ---------------------------------------------------------------------------

class Rng {
 public:
  Rng(int seed, int index, int stream) {
    std::seed_seq seq{seed, index, stream};
    engine_.seed(seq);
  }
  double Uniform(double a, double b) { return std::uniform_real_distribution<double>(a, b)(engine_); }
  int Int(int a, int b) { return std::uniform_int_distribution<int>(a, b)(engine_); }
  std::mt19937& engine() { return engine_; }

 private:
  std::mt19937 engine_;
};

RasterOptions RandomLighting(Rng& rng, const Vector3d& up) {
  RasterOptions o;
  o.ambient = static_cast<float>(rng.Uniform(0.25, 0.45));
  const int n = rng.Int(1, 3);
  const double total = rng.Uniform(0.6, 0.9);
  for (int k = 0; k < n; ++k) {
    // Directions from the upper half (relative to `up`), so that tops are lit more than bottoms.
    const double azimuth = rng.Uniform(0, 2 * M_PI), z = rng.Uniform(0.2, 1.0), r = std::sqrt(1 - z * z);
    const Vector3d side = up.unitOrthogonal(), side2 = up.cross(side);
    const Vector3d d = z * up + r * std::cos(azimuth) * side + r * std::sin(azimuth) * side2;
    o.lights.push_back({d.cast<float>(), static_cast<float>(total / n)});
  }
  return o;
}

struct TextureRef {
  fs::path archive;
  std::string entry;
};

// Model textures (not the catalogue's icons, which sit one level up), for floors and walls.
std::vector<TextureRef> ListTextures(const std::vector<fs::path>& archives) {
  std::vector<TextureRef> refs;
  for (const fs::path& archive : archives) {
    ZipReader zip(archive);
    for (const std::string& name : zip.Names())
      if (IsImageName(name) && std::count(name.begin(), name.end(), '/') >= 2) refs.push_back({archive, name});
  }
  return refs;
}

Material LoadSurfaceMaterial(const std::vector<TextureRef>& textures, Rng& rng, json* record) {
  Material m;
  m.diffuse = Vector3d(rng.Uniform(0.2, 0.9), rng.Uniform(0.2, 0.9), rng.Uniform(0.2, 0.9)).cast<float>();
  // A few tries: some entries are tiny or undecodable.
  for (int attempt = 0; attempt < 8 && !textures.empty(); ++attempt) {
    const TextureRef& ref = textures[static_cast<size_t>(rng.Int(0, static_cast<int>(textures.size()) - 1))];
    const std::string bytes = ZipReader(ref.archive).Read(ref.entry);
    cv::Mat texture = DecodeTexture(cv::imdecode(cv::Mat(1, static_cast<int>(bytes.size()), CV_8U, const_cast<char*>(bytes.data())), cv::IMREAD_UNCHANGED));
    if (texture.cols < 32 || texture.rows < 32) continue;
    m.texture = texture;
    *record = {{"archive", ref.archive.filename().string()}, {"entry", ref.entry}};
    return m;
  }
  *record = {{"colour", {m.diffuse.x(), m.diffuse.y(), m.diffuse.z()}}};
  return m;
}

json ModelRecord(const FurnitureModel& m) {
  return {{"id", m.id}, {"name", m.name}, {"creator", m.creator}, {"catalogue", m.catalogue}, {"licence", m.licence}, {"archive", m.archive.filename().string()}, {"entry", m.entry}};
}

// OBJ's y-up frame to the Blender scenes' z-up world: a rotation of +90 degrees about x.
Eigen::Matrix3f YUpToZUp() {
  Eigen::Matrix3f m;
  m << 1, 0, 0, 0, 0, -1, 0, 1, 0;
  return m;
}

// One model on its own, views around it.
void RenderObjectScene(const FurnitureOptions& o, const FurnitureModel& model, Rng& rng, const fs::path& staged, json* record) {
  Mesh mesh = LoadFurnitureModel(model);
  mesh.Transform(Eigen::Affine3f(Eigen::AngleAxisf(static_cast<float>(rng.Uniform(0, 2 * M_PI)), Vector3f::UnitZ()) * YUpToZUp()));
  mesh.NormalizeToUnitSphere();
  const int n = o.views > 0 ? o.views : 50;
  const int width = o.width > 0 ? o.width : 400, height = o.height > 0 ? o.height : 400;
  // NeRF-synthetic: camera_angle_x 0.69, radius 4.03 for objects of radius ~1.3-1.5, i.e. the
  // object's bounding sphere spans about the frame's half-width.
  const double fov_x = rng.Uniform(0.6, 0.8);
  const double radius = 1 / std::sin(rng.Uniform(0.8, 1.05) * 0.5 * fov_x);
  const bool full_sphere = rng.Uniform(0, 1) < 0.3;
  const RasterOptions lighting = RandomLighting(rng, Vector3d::UnitZ());
  const bool random_background = o.background == "random";
  const Vector3f background = random_background ? Vector3d(rng.Uniform(0, 1), rng.Uniform(0, 1), rng.Uniform(0, 1)).cast<float>().eval() : Vector3f::Ones().eval();
  const Camera camera = CameraFromFieldOfView(width, height, fov_x);
  GeneratedSceneWriter writer(staged, false, camera, fov_x);
  for (int i = 0; i < n; ++i) {
    const double azimuth = rng.Uniform(0, 2 * M_PI), elevation = std::asin(rng.Uniform(full_sphere ? -0.95 : 0.05, 0.95));
    const Vector3d c = radius * Vector3d(std::cos(elevation) * std::cos(azimuth), std::cos(elevation) * std::sin(azimuth), std::sin(elevation));
    const Rigid3 pose = LookAt(c, Vector3d::Zero(), Vector3d(0, 0, 1));
    RasterImage image = Rasterize(mesh, camera, pose, lighting);
    if (random_background) {
      // Composite: the scene is opaque.
      image.rgb.forEach<cv::Vec3f>([&](cv::Vec3f& p, const int* pos) {
        const float a = image.alpha.at<float>(pos[0], pos[1]);
        for (int k = 0; k < 3; ++k) p[k] = p[k] * a + background[k] * (1 - a);
      });
      writer.Add(image.rgb, cv::Mat(), image.depth, pose);
    } else {
      writer.Add(image.rgb, image.alpha, image.depth, pose);
    }
  }
  writer.Finish();
  *record = {{"kind", "object"}, {"views", n}, {"width", width}, {"height", height}, {"camera_angle_x", fov_x}, {"radius", radius},
             {"full_sphere", full_sphere}, {"background", {background.x(), background.y(), background.z()}}, {"models", json::array({ModelRecord(model)})}};
}

// Several models on a floor before a wall, a grid of forward-looking cameras (LLFF axes: the
// cameras look along +z, y down).
void RenderForwardScene(const FurnitureOptions& o, const std::vector<FurnitureModel>& models, const std::vector<TextureRef>& textures, Rng& rng,
                        const fs::path& staged, json* record) {
  const double depth = rng.Uniform(3, 5), floor_y = rng.Uniform(0.9, 1.5), wall_z = depth + rng.Uniform(1.5, 3);
  const int wanted = rng.Int(3, 6);
  Mesh scene;
  json used = json::array(), skipped = json::array();
  // y-up model frame to the y-down world: 180 degrees about x.
  const Eigen::Matrix3f flip = Eigen::AngleAxisf(static_cast<float>(M_PI), Vector3f::UnitX()).toRotationMatrix();
  const double spread = 3.2 / wanted;
  for (int k = 0, tries = 0; k < wanted && tries < 4 * wanted; ++tries) {
    const FurnitureModel& model = models[static_cast<size_t>(rng.Int(0, static_cast<int>(models.size()) - 1))];
    if (IsEvaluationModel(model)) continue;
    const double yaw = rng.Uniform(0, 2 * M_PI), size = rng.Uniform(0.45, 0.9);
    const double x = (k - 0.5 * (wanted - 1)) * spread + rng.Uniform(-0.2, 0.2) * spread, z = depth + rng.Uniform(-0.8, 0.8);
    Mesh mesh;
    try {
      mesh = LoadFurnitureModel(model);
    } catch (const Error& e) {
      skipped.push_back({{"id", model.id}, {"reason", e.what()}});
      continue;
    }
    mesh.Transform(Eigen::Affine3f(Eigen::AngleAxisf(static_cast<float>(yaw), Vector3f::UnitY()) * flip));
    mesh.NormalizeToUnitSphere();
    mesh.Transform(Eigen::Affine3f(Eigen::Scaling(static_cast<float>(size))));
    // Stand it on the floor: its lowest point (largest y) at floor_y.
    const float lowest = mesh.Bounds().max().y();
    mesh.Transform(Eigen::Affine3f(Eigen::Translation3f(static_cast<float>(x), static_cast<float>(floor_y) - lowest, static_cast<float>(z))));
    scene.Append(mesh);
    used.push_back(ModelRecord(model));
    ++k;
  }
  if (used.empty()) throw Error("no model of the scene could be loaded");
  json floor_record, wall_record;
  const Material floor_material = LoadSurfaceMaterial(textures, rng, &floor_record);
  const Material wall_material = LoadSurfaceMaterial(textures, rng, &wall_record);
  const float floor_tile = static_cast<float>(rng.Uniform(0.5, 1.5)), wall_tile = static_cast<float>(rng.Uniform(0.7, 2.0));
  const float half = 25;
  scene.Append(MakeQuad(Vector3f(0, static_cast<float>(floor_y), static_cast<float>(depth)), Vector3f::UnitX(), Vector3f::UnitZ(), half, half,
                        floor_material, 2 * half / floor_tile, 2 * half / floor_tile));
  scene.Append(MakeQuad(Vector3f(0, 0, static_cast<float>(wall_z)), Vector3f::UnitX(), -Vector3f::UnitY(), half, half, wall_material,
                        2 * half / wall_tile, 2 * half / wall_tile));
  scene.Check();

  const int n = o.views > 0 ? o.views : 30;
  const int width = o.width > 0 ? o.width : 400, height = o.height > 0 ? o.height : 300;
  const double fov_x = rng.Uniform(0.9, 1.2);  // fern's photos: 1.1 rad
  const Camera camera = CameraFromFieldOfView(width, height, fov_x);
  const RasterOptions lighting = RandomLighting(rng, Vector3d(0, -1, -0.3).normalized());
  const int columns = static_cast<int>(std::ceil(std::sqrt(n * 4.0 / 3)));
  const double spacing = rng.Uniform(0.08, 0.15) * depth / 4;
  GeneratedSceneWriter writer(staged, true, camera, fov_x);
  for (int i = 0; i < n; ++i) {
    const Vector3d c((i % columns - 0.5 * (columns - 1)) * spacing + rng.Uniform(-0.2, 0.2) * spacing,
                     (i / columns - 0.5 * (n / columns)) * spacing + rng.Uniform(-0.2, 0.2) * spacing, rng.Uniform(-0.1, 0.1) * spacing);
    const Rigid3 pose = LookAt(c, Vector3d(rng.Uniform(-0.05, 0.05), rng.Uniform(-0.05, 0.05) + 0.15, 1) * depth, Vector3d(0, -1, 0));
    const RasterImage image = Rasterize(scene, camera, pose, lighting);
    writer.Add(image.rgb, cv::Mat(), image.depth, pose);
  }
  writer.Finish();
  *record = {{"kind", "forward"}, {"views", n}, {"width", width}, {"height", height}, {"camera_angle_x", fov_x}, {"models", used},
             {"floor", floor_record}, {"wall", wall_record}};
  if (!skipped.empty()) (*record)["skipped_models"] = skipped;
}

}  // namespace

void FurnitureOptions::Check() const {
  if (kind != "object" && kind != "forward") throw Error(Msg() << "--kind must be object or forward, got '" << kind << "'");
  if (out.empty()) throw Error("missing --out");
  if (count < 1) throw Error("--count must be at least 1");
  if (first < 0) throw Error("--first must be >= 0");
  if (views < 0 || (views > 0 && views < 3)) throw Error("--views must be at least 3 (or 0 for the default)");
  if (width < 0 || height < 0 || (width > 0 && width < 16) || (height > 0 && height < 16)) throw Error("--width/--height must be >= 16");
  if (background != "white" && background != "random") throw Error(Msg() << "--background must be white or random, got '" << background << "'");
  if (jobs < 0) throw Error("--jobs must be >= 0");
}

namespace {

// Renders scene `i` into `dir` (staged, then renamed): object scenes show `object_model`, forward
// scenes draw theirs. Returns why the scene was skipped (a model that cannot be read or drawn), or
// "" when it was written; any other error (the disk, memory) is rethrown.
std::string RenderScene(const FurnitureOptions& o, int i, const FurnitureModel& object_model, const std::vector<FurnitureModel>& models,
                        const std::vector<TextureRef>& textures, const fs::path& dir, json* record) {
  StagedDirectory staged(dir);
  try {
    Rng rng(o.seed, i, o.kind == "object" ? 1 : 2);
    if (o.kind == "object") {
      if (IsEvaluationModel(object_model)) throw Error("excluded: a NeRF-synthetic evaluation scene is made from this model");
      RenderObjectScene(o, object_model, rng, staged.path(), record);
    } else {
      RenderForwardScene(o, models, textures, rng, staged.path(), record);
    }
    (*record)["seed"] = o.seed;
    (*record)["index"] = i;
    WriteFileAtomic(staged / "scene.json", record->dump(2));
    staged.Commit();
    return "";
  } catch (const Error& e) {
    return e.what();
  } catch (const cv::Exception& e) {
    return e.what();
  }
}

// The manifest covers every scene in the folder (this run's and earlier ones', either kind): each
// scene's models, and every model once with its creator and licence.
json FurnitureManifest(const std::string& source, const fs::path& out, const json& skipped) {
  json scenes = json::array(), used = json::object();
  std::vector<fs::path> dirs;
  for (const auto& entry : fs::directory_iterator(out))
    if (entry.is_directory() && fs::exists(entry.path() / "scene.json")) dirs.push_back(entry.path());
  std::sort(dirs.begin(), dirs.end());
  std::map<std::string, int> per_licence;
  for (const fs::path& dir : dirs) {
    const json record = ReadJsonFile(dir / "scene.json");
    json ids = json::array();
    for (const json& m : record.value("models", json::array())) {
      ids.push_back(m.value("id", ""));
      if (!used.contains(m.value("id", ""))) {
        used[m.value("id", "")] = m;
        ++per_licence[m.value("licence", "")];
      }
    }
    scenes.push_back({{"scene", dir.filename().string()}, {"kind", record.value("kind", "")}, {"models", ids}});
  }
  return {{"source", source},
          {"attribution",
           "3-D models from the Sweet Home 3D furniture catalogues (Debian package sweethome3d-furniture); each model's creator and "
           "licence are listed under \"models\"; the package's copyright file holds the full licence texts"},
          {"scenes", scenes},
          {"distinct_models", used.size()},
          {"models_per_licence", per_licence},
          {"models", used},
          {"skipped", skipped}};
}

}  // namespace

FurnitureReport SynthesizeFurniture(const FurnitureOptions& o) {
  o.Check();
  const auto start = std::chrono::steady_clock::now();
  const std::vector<FurnitureModel> models = ReadFurnitureCatalogues(o.source);
  if (models.empty()) throw Error(Msg() << o.source << ": the catalogues list no models");
  const fs::path out = o.out;
  fs::create_directories(out);
  const fs::path manifest_path = out / "manifest.json";
  const json manifest = fs::exists(manifest_path) ? ReadJsonFile(manifest_path) : json::object();
  if (!manifest.is_object()) throw Error(Msg() << manifest_path.string() << ": not a JSON object");
  json skipped = manifest.value("skipped", json::object());
  if (!skipped.is_object()) skipped = json::object();
  // Leftovers of an interrupted run: staged scenes that were never renamed.
  for (const auto& entry : fs::directory_iterator(out))
    if (entry.is_directory() && entry.path().filename().string().find(".tmp-") != std::string::npos) fs::remove_all(entry.path());

  // Object scene i shows model order[i % M]: every model once before any repeats.
  std::vector<int> order(models.size());
  for (size_t i = 0; i < order.size(); ++i) order[i] = static_cast<int>(i);
  std::mt19937 shuffle_engine(static_cast<unsigned>(o.seed));
  std::shuffle(order.begin(), order.end(), shuffle_engine);
  const std::vector<TextureRef> textures = o.kind == "forward" ? [&] {
    std::set<fs::path> archives;
    for (const FurnitureModel& m : models) archives.insert(m.archive);
    return ListTextures({archives.begin(), archives.end()});
  }() : std::vector<TextureRef>{};

  FurnitureReport report;
  std::mutex mutex;
  std::atomic<int> next{0};
  std::exception_ptr failure;
  auto worker = [&] {
    for (int i = o.first + next++; i < o.first + o.count; i = o.first + next++) {
      char name_buffer[32];
      std::snprintf(name_buffer, sizeof(name_buffer), "%s_%04d", o.kind.c_str(), i);
      const std::string name = name_buffer;
      {
        std::lock_guard<std::mutex> lock(mutex);
        if (failure) return;
        if (fs::exists(out / name / "scene.json") || skipped.contains(name)) {
          ++report.already_there;
          continue;
        }
      }
      const auto scene_start = std::chrono::steady_clock::now();
      const FurnitureModel& object_model = models[static_cast<size_t>(order[static_cast<size_t>(i) % order.size()])];
      json record;
      std::string reason;
      try {
        reason = RenderScene(o, i, object_model, models, textures, out / name, &record);
      } catch (...) {
        std::lock_guard<std::mutex> lock(mutex);
        if (!failure) failure = std::current_exception();
        return;
      }
      const double seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - scene_start).count();
      std::lock_guard<std::mutex> lock(mutex);
      if (reason.empty()) {
        ++report.written;
        std::cout << "synth: " << name << " (" << record["models"][0]["id"].get<std::string>() << (record["models"].size() > 1 ? ", ..." : "") << ", "
                  << record["views"].get<int>() << " views) " << std::fixed << std::setprecision(1) << seconds << " s ["
                  << report.written + report.already_there + report.skipped << "/" << o.count << "]" << std::endl;
      } else {
        ++report.skipped;
        skipped[name] = o.kind == "object" ? json{{"id", object_model.id}, {"reason", reason}} : json{{"reason", reason}};
        std::cout << "synth: " << name << " skipped: " << reason << " [" << report.written + report.already_there + report.skipped << "/" << o.count << "]"
                  << std::endl;
      }
    }
  };
  const int jobs = o.jobs > 0 ? o.jobs : std::max(1, static_cast<int>(std::thread::hardware_concurrency()));
  std::vector<std::thread> threads;
  for (int k = 0; k < jobs; ++k) threads.emplace_back(worker);
  for (std::thread& t : threads) t.join();
  WriteFileAtomic(manifest_path, FurnitureManifest(o.source, out, skipped).dump(2));
  if (failure) std::rethrow_exception(failure);
  report.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  return report;
}

}  // namespace sparsenvs
