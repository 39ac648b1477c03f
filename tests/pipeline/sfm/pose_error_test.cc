// pose-error: a known similarity is undone and what is left is measured; the CSV of a workspace
// against its own reference poses is all zeros, one line per view.
#include "pipeline/sfm/pose_error.h"

#include <gtest/gtest.h>

#include <sstream>
#include <Eigen/Geometry>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include "io/atomic_file.h"
#include "io/camera.h"
#include "io/check.h"
#include "io/colmap_model.h"
#include "io/image_io.h"
#include "io/llff.h"
#include "io/scene.h"
#include "io/workspace.h"
#include "pipeline/sfm/import.h"
#include "pipeline/sfm/pose_error.h"
#include "tests/test_support.h"

namespace sparsenvs {
namespace {
namespace fs = std::filesystem;

// Reference cameras moved by a known similarity: ComparePoses must see through it, and see a
// rotation error of exactly the amount added to one camera.
TEST(PoseErrorTest, UndoesASimilarityAndMeasuresWhatIsLeft) {
  testing::TempDir dir;
  testing::WriteSyntheticLlffScene(dir / "scene", 5, 64, 48, 1);
  const Scene reference = LoadLlffScene(dir / "scene", 1);
  Scene moved = reference;
  const Eigen::Matrix3d a = Eigen::AngleAxisd(0.7, Eigen::Vector3d(1, 2, 3).normalized()).toRotationMatrix();
  const double s = 3.5;
  const Eigen::Vector3d t(4, -2, 9);
  for (SceneView& v : moved.views) {
    v.cam_from_world.centre = s * a * v.cam_from_world.centre + t;
    v.cam_from_world.rotation = v.cam_from_world.rotation * a.transpose();
  }
  moved.views[2].cam_from_world.rotation = Eigen::AngleAxisd(M_PI / 180, Eigen::Vector3d::UnitY()).toRotationMatrix() * moved.views[2].cam_from_world.rotation;
  moved.views[3].camera.fx *= 1.01;
  for (const PoseError& e : ComparePoses(moved, reference)) {
    EXPECT_NEAR(e.rotation_deg, e.name == "img_002.png" ? 1.0 : 0.0, 1e-6) << e.name;
    EXPECT_NEAR(e.centre_percent, 0, 1e-6) << e.name;
    EXPECT_NEAR(e.focal_percent, e.name == "img_003.png" ? 1.0 : 0.0, 1e-9) << e.name;
  }
}

TEST(PoseErrorTest, AWorkspaceAgainstItsOwnReferencePosesIsExactAndNamesEveryView) {
  testing::TempDir dir;
  testing::WriteSyntheticLlffScene(dir / "scene", 5, 64, 48, 1);
  ImportLlffOptions import;
  import.scene = (dir / "scene").string();
  import.workspace = (dir / "ws").string();
  import.factor = 1;
  ImportLlff(import);
  // The import recentres nothing (its normalization is the identity), and pose-error aligns by a
  // similarity anyway: every error is zero.
  PoseErrorOptions o;
  o.workspace = import.workspace;
  o.reference = (dir / "scene" / "poses_bounds.npy").string();
  const std::string csv = PoseErrorCsv(o);
  std::istringstream in(csv);
  std::string line;
  std::getline(in, line);
  EXPECT_EQ(line, "view,rotation_deg,centre_percent,focal_percent,relative_rotation_deg");
  int rows = 0;
  while (std::getline(in, line)) {
    EXPECT_EQ(line.rfind("img_00" + std::to_string(rows) + ".png,", 0), 0u) << line;
    EXPECT_NE(line.find(",0.0000,0.0000,0.0000,0.0000"), std::string::npos) << line;
    ++rows;
  }
  EXPECT_EQ(rows, 5);
  // A names file of the wrong length is refused, naming the reference.
  WriteFileAtomic(dir / "names.txt", "img_000.png\nimg_001.png\n");
  o.names = (dir / "names.txt").string();
  testing::ExpectError([&] { PoseErrorCsv(o); }, "poses_bounds.npy: has 5 rows but 2 names");
  PoseErrorOptions missing;
  missing.workspace = o.workspace;
  EXPECT_THROW(missing.Check(), Error);
}

}  // namespace
}  // namespace sparsenvs
