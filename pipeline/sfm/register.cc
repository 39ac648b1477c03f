#include "pipeline/sfm/register.h"

#include <algorithm>
#include <nlohmann/json.hpp>
#include <set>

#include "io/atomic_file.h"
#include "io/check.h"
#include "io/colmap_model.h"
#include "io/image_io.h"
#include "pipeline/common/colmap_runner.h"
#include "pipeline/common/photos.h"
#include "pipeline/common/stage.h"
#include "pipeline/sfm/sfm.h"

namespace sparsenvs {
namespace fs = std::filesystem;
using nlohmann::json;

void RegisterOptions::Check() const {
  if (workspace.empty()) throw Error("missing --workspace");
  if (images.empty()) throw Error("missing --images");
}

std::vector<std::string> RegisterPhotos(const RegisterOptions& o) {
  const StageTimer timer;
  const Workspace ws(o.workspace);
  const auto sfm = ws.ReadStage(StageName::kSfm);
  if (!sfm || sfm->status != "done" || !fs::exists(ws.SparseDir() / "cameras.bin"))
    throw Error(Msg() << o.workspace << ": no sfm model to register into; run `sparsenvs sfm` first");
  const ColmapModel before = ReadColmapModel(ws.SparseDir());
  const ColmapCamera& camera = before.cameras.begin()->second;
  std::set<std::string> existing;
  for (const auto& [id, image] : before.images) existing.insert(image.name);
  const std::vector<fs::path> photos = ListImages(o.images);
  for (const fs::path& p : photos)
    if (existing.count(p.filename().string()))
      throw Error(Msg() << p.string() << ": a photo of this name is already in the model; rename it");
  const std::map<std::string, std::string> inputs = PhotoDigests(photos);
  // The new photos at the size the model's camera has, EXIF kept, and COLMAP's work on a copy of the
  // database, all staged: a photo that cannot be registered leaves the workspace as it was. Only
  // once every photo is registered do the photos, the database and the model move in.
  std::vector<std::string> names;
  const StagedDirectory staged(ws.ImagesDir());
  DownscaleOptions downscale;
  downscale.images = o.images;
  downscale.out = staged.path().string();
  downscale.max_size = ReadRecord<SfmRecord>(sfm->params, ws.ManifestPath().string() + ": sfm").max_image_size;
  for (const fs::path& p : DownscalePhotos(downscale)) {
    const cv::Size s = ReadImageSize(p);
    if (static_cast<uint64_t>(s.width) != camera.width || static_cast<uint64_t>(s.height) != camera.height)
      throw Error(Msg() << p.filename().string() << ": is " << s.width << "x" << s.height << " as used, but the model's camera is "
                        << camera.width << "x" << camera.height << "; register photos from the same camera");
    names.push_back(p.filename().string());
  }
  std::string list;
  for (const std::string& name : names) list += name + "\n";
  const StagedDirectory work(colmap_layout::Registered(ws.ColmapDir()));
  const fs::path list_path = work / "register_list.txt", db_path = work / "database.db", registered = work / "model";
  WriteFileAtomic(list_path, list);
  fs::copy_file(ws.ColmapDatabasePath(), db_path);
  fs::create_directories(registered);

  const std::string db = db_path.string(), threads = std::to_string(std::max(1u, std::thread::hardware_concurrency()));
  RunColmap("feature_extractor", {"--database_path", db, "--image_path", staged.path().string(), "--image_list_path", list_path.string(),
                                  "--ImageReader.existing_camera_id", std::to_string(camera.camera_id), "--SiftExtraction.use_gpu", "0",
                                  "--SiftExtraction.num_threads", threads},
            ws.ColmapLogPath("register_feature_extractor"));
  RunColmap("exhaustive_matcher", {"--database_path", db, "--SiftMatching.use_gpu", "0", "--SiftMatching.num_threads", threads,
                                   "--SiftMatching.guided_matching", "1"},
            ws.ColmapLogPath("register_exhaustive_matcher"));
  RunColmap("image_registrator", {"--database_path", db, "--input_path", ws.SparseDir().string(), "--output_path", registered.string(),
                                  "--Mapper.abs_pose_min_num_inliers", "15", "--Mapper.num_threads", threads},
            ws.ColmapLogPath("image_registrator"));
  const ColmapModel after = ReadColmapModel(registered);
  std::set<std::string> registered_names;
  for (const auto& [id, image] : after.images) registered_names.insert(image.name);
  for (const std::string& name : names)
    if (!registered_names.count(name))
      throw Error(Msg() << name << ": colmap image_registrator could not register it; see " << ws.ColmapLogPath("image_registrator").string());
  // The registrator moves nothing that was there; the registered model replaces the sfm one.
  for (const std::string& name : names) fs::rename(staged / name, ws.ImagePath(name));
  fs::rename(db_path, ws.ColmapDatabasePath());
  WriteFileAtomic(colmap_layout::RegisterList(ws.ColmapDir()), list);
  ReplaceDirectory(registered, ws.SparseDir());
  StageRecord record = DoneRecord(ws, json::object(), inputs, {ws.ImagesDir(), ws.SparseDir()}, timer);
  record.message = "registered as test views: " + list;
  record.params["names"] = names;
  ws.WriteStage(StageName::kRegister, record);
  return names;
}

}  // namespace sparsenvs
