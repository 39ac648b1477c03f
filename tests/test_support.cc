#include "tests/test_support.h"

#include <fcntl.h>
#include <sys/wait.h>
#include <unistd.h>

#include <atomic>
#include <cstdlib>
#include <fstream>

#include "io/atomic_file.h"
#include "io/check.h"
#include "io/digest.h"

namespace sparsenvs::testing {
namespace fs = std::filesystem;

fs::path DataDir() {
  if (const char* env = std::getenv("SPARSENVS_DATA")) return env;
  return SPARSENVS_DATA_DIR;
}

bool HaveData(const std::string& relative, std::string* why) {
  const fs::path p = DataDir() / relative;
  if (fs::exists(p)) return true;
  *why = "needs " + p.string() + " (set SPARSENVS_DATA to the shared data folder); skipped";
  return false;
}

TempDir::TempDir() {
  static std::atomic<int> counter{0};
  path_ = fs::temp_directory_path() / ("sparsenvs-test-" + std::to_string(::getpid()) + "-" + std::to_string(counter++));
  fs::remove_all(path_);
  fs::create_directories(path_);
}

TempDir::~TempDir() {
  std::error_code ec;
  fs::remove_all(path_, ec);
}

std::string Quote(const std::string& s) {
  std::string q = "'";
  for (char c : s) q += c == '\'' ? std::string("'\\''") : std::string(1, c);
  return q + "'";
}

CliResult RunShell(const std::string& command) {
  TempDir capture;
  const std::string redirected = command + " >" + Quote((capture / "out").string()) + " 2>" + Quote((capture / "err").string());
  const int raw = std::system(redirected.c_str());
  CliResult result;
  result.status = WIFEXITED(raw) ? WEXITSTATUS(raw) : 128 + WTERMSIG(raw);
  result.out = ReadFile(capture / "out");
  result.err = ReadFile(capture / "err");
  return result;
}

CliResult RunCli(const std::vector<std::string>& args) {
  std::string command = Quote(SPARSENVS_BINARY);
  for (const std::string& a : args) command += " " + Quote(a);
  return RunShell(command);
}

pid_t SpawnCli(const std::vector<std::string>& args, const fs::path& log, const std::map<std::string, std::string>& env,
               bool own_process_group) {
  // The log exists when this returns, so that a caller may read it before the child has run.
  const int created = ::open(log.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
  if (created >= 0) ::close(created);
  const pid_t pid = ::fork();
  if (pid == 0) {
    if (own_process_group) ::setpgid(0, 0);
    const int fd = ::open(log.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
    ::dup2(fd, STDOUT_FILENO);
    ::dup2(fd, STDERR_FILENO);
    for (const auto& [name, value] : env) ::setenv(name.c_str(), value.c_str(), 1);
    std::vector<char*> argv = {const_cast<char*>(SPARSENVS_BINARY)};
    for (const std::string& a : args) argv.push_back(const_cast<char*>(a.c_str()));
    argv.push_back(nullptr);
    ::execv(SPARSENVS_BINARY, argv.data());
    ::_exit(127);
  }
  if (own_process_group) ::setpgid(pid, pid);  // also from here, so that it holds before the caller signals
  return pid;
}

bool HaveProgram(const std::string& name) {
  return std::system(("command -v " + Quote(name) + " >/dev/null 2>&1").c_str()) == 0;
}

bool HaveInstalledProgram(const std::string& name) {
  if (HaveProgram(name)) return true;
  if (std::getenv("SPARSENVS_REQUIRE_DATA")) ADD_FAILURE() << name << " is not installed (bash scripts/setup.sh)";
  return false;
}

void ExpectError(const std::function<void()>& f, const std::string& must_mention) {
  try {
    f();
    ADD_FAILURE() << "no error; expected one mentioning " << must_mention;
  } catch (const Error& e) {
    const std::string message = e.what();
    EXPECT_NE(message.find(must_mention), std::string::npos) << message;
    EXPECT_EQ(message.find('\n'), std::string::npos) << "one line: " << message;
  }
}

std::map<std::string, std::string> Snapshot(const fs::path& dir) {
  std::map<std::string, std::string> files;
  if (!fs::exists(dir)) return files;
  for (const auto& entry : fs::recursive_directory_iterator(dir))
    files[fs::relative(entry.path(), dir).generic_string()] = entry.is_regular_file() ? DigestFile(entry.path()) : "dir";
  return files;
}

void WriteBytes(const fs::path& path, const std::string& bytes) {
  fs::create_directories(path.parent_path());
  std::ofstream(path, std::ios::binary) << bytes;
}

}  // namespace sparsenvs::testing

#include <Eigen/Geometry>
#include <opencv2/imgcodecs.hpp>
#include <random>

#include "io/camera.h"
#include "io/image_io.h"
#include "io/llff.h"
#include <opencv2/imgproc.hpp>

namespace sparsenvs::testing {

std::vector<std::vector<double>> WriteSyntheticLlffScene(const fs::path& dir, int n, int width, int height, int factor,
                                                         unsigned seed) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> jitter(-0.05, 0.05);
  std::vector<LlffRow> rows;
  const fs::path images = dir / (factor == 1 ? "images" : "images_" + std::to_string(factor));
  fs::create_directories(images);
  for (int i = 0; i < n; ++i) {
    // OpenCV axes of a camera looking down -z with y up: right +x, down -y, forward -z; then jitter.
    Eigen::Matrix3d cam_to_world;
    cam_to_world.col(0) = Eigen::Vector3d(1, 0, 0);
    cam_to_world.col(1) = Eigen::Vector3d(0, -1, 0);
    cam_to_world.col(2) = Eigen::Vector3d(0, 0, -1);
    cam_to_world = Eigen::AngleAxisd(jitter(rng), Eigen::Vector3d::UnitY()).toRotationMatrix() *
                   Eigen::AngleAxisd(jitter(rng), Eigen::Vector3d::UnitX()).toRotationMatrix() * cam_to_world;
    LlffRow row;
    row.block.col(0) = cam_to_world.col(1);   // down
    row.block.col(1) = cam_to_world.col(0);   // right
    row.block.col(2) = -cam_to_world.col(2);  // backwards
    row.block.col(3) = Eigen::Vector3d(0.1 * i + jitter(rng), jitter(rng), jitter(rng));
    row.block.col(4) = Eigen::Vector3d(height, width, 0.9 * width);
    row.near = 1.5 + jitter(rng);
    row.far = 20 + jitter(rng);
    rows.push_back(row);
    cv::Mat image(height / factor, width / factor, CV_8UC3);
    cv::randu(image, 0, 255);
    char name[32];
    std::snprintf(name, sizeof(name), "img_%03d.png", i);
    cv::imwrite((images / name).string(), image);
  }
  WritePosesBounds(rows, dir / "poses_bounds.npy");
  const NpyArray array = NpyFromPosesBounds(rows);
  std::vector<std::vector<double>> out;
  for (int i = 0; i < n; ++i) out.emplace_back(array.data.begin() + 17 * i, array.data.begin() + 17 * (i + 1));
  return out;
}

namespace {

struct TexturedRect {
  Eigen::Vector3d origin, u, v;  // points origin + a u + b v, a in [0, width], b in [0, height]; u, v orthonormal
  double width, height;
  cv::Mat texture;               // CV_32FC3, spanning the rectangle
};

cv::Mat NoiseTexture(uint64_t seed) {
  cv::RNG rng(seed);
  cv::Mat sum(384, 384, CV_32FC3, cv::Scalar::all(0));
  for (double sigma : {1.0, 3.0, 9.0}) {
    cv::Mat octave(384, 384, CV_32FC3);
    rng.fill(octave, cv::RNG::UNIFORM, 0.0, 1.0);
    cv::GaussianBlur(octave, octave, cv::Size(0, 0), sigma);
    cv::normalize(octave, octave, 0, 1, cv::NORM_MINMAX);
    sum += octave / 3;
  }
  return sum;
}

cv::Vec3f Bilinear(const cv::Mat& texture, double x, double y) {
  const int x0 = std::min(static_cast<int>(x), texture.cols - 2), y0 = std::min(static_cast<int>(y), texture.rows - 2);
  const float fx = static_cast<float>(x - x0), fy = static_cast<float>(y - y0);
  auto at = [&](int dy, int dx) { return texture.at<cv::Vec3f>(y0 + dy, x0 + dx); };
  return (1 - fy) * ((1 - fx) * at(0, 0) + fx * at(0, 1)) + fy * ((1 - fx) * at(1, 0) + fx * at(1, 1));
}

std::vector<TexturedRect> RoomCorner() {
  using V = Eigen::Vector3d;
  std::vector<TexturedRect> rects = {
      {V(-5, -4, 9), V(1, 0, 0), V(0, 1, 0), 10, 7, {}},   // back wall, z = 9
      {V(-5, 3, 2), V(1, 0, 0), V(0, 0, 1), 10, 7, {}},    // floor, y = 3 (y points down)
      {V(-3, -4, 2), V(0, 0, 1), V(0, 1, 0), 7, 7, {}},    // left wall, x = -3
      {V(0, 1.2, 5), V(1, 0, 0), V(0, 1, 0), 1.8, 1.8, {}},  // box front, z = 5
      {V(0, 1.2, 5), V(0, 0, 1), V(1, 0, 0), 1.8, 1.8, {}},  // box top, y = 1.2
      {V(1.8, 1.2, 5), V(0, 0, 1), V(0, 1, 0), 1.8, 1.8, {}},  // box side, x = 1.8
  };
  for (size_t i = 0; i < rects.size(); ++i) rects[i].texture = NoiseTexture(100 + i);
  return rects;
}

cv::Mat RenderRects(const std::vector<TexturedRect>& rects, const Camera& camera, const Rigid3& pose) {
  cv::Mat image(camera.height, camera.width, CV_32FC3);
  const Eigen::Matrix3d world_from_cam = pose.rotation.transpose();
  for (int y = 0; y < camera.height; ++y)
    for (int x = 0; x < camera.width; ++x) {
      cv::Vec3f sum(0, 0, 0);
      for (double dy : {0.25, 0.75})
        for (double dx : {0.25, 0.75}) {
          const Eigen::Vector3d d = world_from_cam * camera.Unproject({x + dx, y + dy});
          double best = INFINITY;
          cv::Vec3f colour(0.5f, 0.5f, 0.5f);
          for (const TexturedRect& r : rects) {
            const Eigen::Vector3d n = r.u.cross(r.v);
            const double t = n.dot(r.origin - pose.centre) / n.dot(d);
            if (!(t > 0 && t < best)) continue;
            const Eigen::Vector3d local = pose.centre + t * d - r.origin;
            const double a = local.dot(r.u) / r.width, b = local.dot(r.v) / r.height;
            if (a < 0 || a > 1 || b < 0 || b > 1) continue;
            best = t;
            colour = Bilinear(r.texture, a * (r.texture.cols - 1), b * (r.texture.rows - 1));
          }
          sum += colour / 4;
        }
      image.at<cv::Vec3f>(y, x) = sum;
    }
  return image;
}

}  // namespace

Scene WriteRoomCornerPhotos(const fs::path& dir, int count) {
  const std::vector<TexturedRect> rects = RoomCorner();
  Camera camera;
  camera.width = 640, camera.height = 480;
  camera.fx = camera.fy = 560, camera.cx = 320, camera.cy = 240;
  std::vector<Eigen::Vector3d> centres = {{-0.7, 0, 0}, {0.6, 0.15, 0.2}, {0.1, -0.6, -0.3}};
  std::vector<Eigen::Vector3d> targets = {{0.3, 0.5, 6}, {-0.2, 0.4, 6.5}, {0, 0.9, 6}};
  for (int i = 3; i < count; ++i) {  // more photos: on a ring around the first three
    const double a = 2 * M_PI * i / count;
    centres.emplace_back(0.8 * std::cos(a), 0.5 * std::sin(a), 0.15 * (i % 3 - 1));
    targets.emplace_back(0.2 * std::sin(3.0 * i), 0.5 + 0.2 * std::cos(2.0 * i), 6);
  }
  Scene scene;
  fs::create_directories(dir);
  for (int i = 0; i < count; ++i) {
    SceneView v;
    v.name = "corner_" + std::to_string(i) + ".png";
    v.camera = v.source_camera = camera;
    v.cam_from_world = LookAt(centres[i], targets[i], Eigen::Vector3d(0.05 * i, -1, 0).normalized());
    SaveImageRgb(dir / v.name, RenderRects(rects, camera, v.cam_from_world));
    scene.views.push_back(v);
  }
  return scene;
}

}  // namespace sparsenvs::testing
