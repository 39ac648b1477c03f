#include "tests/test_support.h"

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

namespace {
std::string Quote(const std::string& s) {
  std::string q = "'";
  for (char c : s) q += c == '\'' ? std::string("'\\''") : std::string(1, c);
  return q + "'";
}
}  // namespace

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

bool HaveProgram(const std::string& name) {
  return std::system(("command -v " + Quote(name) + " >/dev/null 2>&1").c_str()) == 0;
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

#include "io/llff.h"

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

}  // namespace sparsenvs::testing
