#pragma once
// The flags several commands share, each declared once (name, help, default) and bound to the
// field of whichever options struct takes it. A command that renders, encodes or fine-tunes binds
// the group, so that `--feature-scale` means the same, with the same help, wherever it appears.
// The flags are named as the options' fields and the manifest's params are (render_scale ->
// --render-scale).
#include <boost/program_options.hpp>
#include <iomanip>
#include <sstream>
#include <string>
#include <type_traits>
#include <vector>

#include "pipeline/stages/eval_stage.h"
#include "pipeline/stages/infer.h"
#include "pipeline/stages/render_stage.h"
#include "pipeline/sfm/sfm.h"

namespace sparsenvs::cli {

namespace po = boost::program_options;

// A command's flags as a table, one row per flag bound to its options field:
//   Flags(d).Required("images", &o->images, "folder of photos").Value("steps", &o->steps, "total steps");
// Value shows the field's initial value as the default; Optional leaves an unset field as it is;
// Many takes several values after one flag, Repeated one value per repetition of the flag.
class Flags {
 public:
  explicit Flags(po::options_description& d) : d_(d) {}
  template <typename T>
  Flags& Value(const char* flag, T* field, const char* help) {
    if constexpr (std::is_floating_point_v<T>) {
      // As written, not to 17 digits: (=0.0005), not (=0.00050000000000000001).
      std::ostringstream shown;
      shown << std::setprecision(6) << *field;
      d_.add_options()(flag, po::value(field)->default_value(*field, shown.str()), help);
    } else {
      d_.add_options()(flag, po::value(field)->default_value(*field), help);
    }
    return *this;
  }
  template <typename T>
  Flags& Optional(const char* flag, T* field, const char* help) {
    d_.add_options()(flag, po::value(field), help);
    return *this;
  }
  template <typename T>
  Flags& Required(const char* flag, T* field, const char* help) {
    d_.add_options()(flag, po::value(field)->required(), help);
    return *this;
  }
  Flags& Switch(const char* flag, bool* field, const char* help) {
    d_.add_options()(flag, po::bool_switch(field), help);
    return *this;
  }
  template <typename T>
  Flags& Many(const char* flag, std::vector<T>* field, const char* help) {
    d_.add_options()(flag, po::value(field)->multitoken(), help);
    return *this;
  }
  template <typename T>
  Flags& RequiredMany(const char* flag, std::vector<T>* field, const char* help) {
    d_.add_options()(flag, po::value(field)->multitoken()->required(), help);
    return *this;
  }
  template <typename T>
  Flags& Repeated(const char* flag, std::vector<T>* field, const char* help) {
    d_.add_options()(flag, po::value(field)->composing(), help);
    return *this;
  }
  // Any other program_options semantic.
  Flags& Add(const char* flag, const po::value_semantic* semantic, const char* help) {
    d_.add_options()(flag, semantic, help);
    return *this;
  }

 private:
  po::options_description& d_;
};

// --workspace (required); `what` says which state the command expects it in.
void AddWorkspace(po::options_description& d, std::string* workspace, const char* what);
// --checkpoint, shown with its default (the default weights).
void AddCheckpoint(po::options_description& d, std::string* checkpoint);
// --resolution, --feature-scale, --feature-source: how the sources are encoded (infer, run).
// *resolution_given is set when --resolution is on the command line (the default is a limit, a given
// value must fit the photos).
void AddEncoding(po::options_description& d, int* resolution, bool* resolution_given, double* feature_scale, std::string* feature_source);
// --feature-scale alone (the evaluation protocol, where the resolution is the protocol's).
void AddFeatureScale(po::options_description& d, double* feature_scale);
// --coarse-samples, --fine-samples: 0 / -1 mean the weights' own counts.
void AddSamples(po::options_description& d, int* coarse, int* fine);
// --surface-samples, --surface-context, --surface-scale: sampling where the surface is (0 samples: off).
void AddSurfaceSampling(po::options_description& d, int* samples, int* context, double* scale);
// --render-scale, --mirror-average, --chunk-rays: how rays are cast (nullptr leaves one out).
void AddRays(po::options_description& d, double* render_scale, bool* mirror_average, int* chunk_rays);
// --path-frames, --path-size, --path, --orbit-radius, --video: the camera-path video.
void AddCameraPath(po::options_description& d, int* frames, int* size, std::string* video, std::string* kind, double* orbit_radius);
// --camera-model, --focal-px, --max-image-size, --max-num-features: how COLMAP reads the photos
// (sfm, prepare, run).
void AddColmapPhotos(po::options_description& d, std::string* camera_model, double* focal_px, int* max_image_size, int* max_num_features);

// Each stage's flag group: what its command and `run` both bind, so that a flag means the same
// option, with the same default, in both (the commands add their own flags beside it).
// sfm: the COLMAP photo options, --refine-focal, the initial pair's thresholds and --mapper.
void AddSfmGroup(po::options_description& d, SfmOptions* o);
// infer: --checkpoint and the encoding.
void AddInferGroup(po::options_description& d, InferOptions* o);
// render: how rays are cast and sampled, the camera path, depth as data.
void AddRenderGroup(po::options_description& d, RenderStageOptions* o);
// eval: --lpips.
void AddEvalGroup(po::options_description& d, EvalStageOptions* o);

// --step-threads: threads a training or fine-tune step's rays are spread over.
void AddStepThreads(po::options_description& d, int* step_threads);
// --flag and its other spelling --alias, both setting `value` (program_options keeps one per name).
void AddSwitchWithAlias(po::options_description& d, const char* flag, const char* alias, bool* value, const char* help);
void AddIntWithAlias(po::options_description& d, const char* flag, const char* alias, int* value, const char* help);

}  // namespace sparsenvs::cli
