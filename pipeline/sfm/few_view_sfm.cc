#include "pipeline/sfm/few_view_sfm.h"

#include <ceres/ceres.h>
#include <ceres/rotation.h>
#include <sqlite3.h>

#include <Eigen/Geometry>
#include <Eigen/SVD>
#include <algorithm>
#include <cmath>
#include <cstring>
#include <numeric>
#include <opencv2/calib3d.hpp>
#include <opencv2/core/eigen.hpp>
#include <set>
#include <thread>

#include "io/check.h"

namespace sparsenvs {
namespace fs = std::filesystem;
namespace {

constexpr uint64_t kMaxImageId = 2147483647;  // COLMAP's pair id = id1 * kMaxImageId + id2, id1 < id2

// ---- database

class Database {
 public:
  explicit Database(const fs::path& path, int flags = SQLITE_OPEN_READONLY) : path_(path) {
    if (!fs::is_regular_file(path)) throw Error(Msg() << path.string() << ": no COLMAP database here; run `sparsenvs sfm` first");
    if (sqlite3_open_v2(path.c_str(), &db_, flags, nullptr) != SQLITE_OK) {
      const std::string why = db_ ? sqlite3_errmsg(db_) : "out of memory";
      sqlite3_close(db_);
      throw Error(Msg() << path.string() << ": cannot open as SQLite (" << why << ")");
    }
  }
  ~Database() { sqlite3_close(db_); }
  Database(const Database&) = delete;
  Database& operator=(const Database&) = delete;

  // Calls row(statement) for each result row of `sql`.
  template <typename Row>
  void Query(const char* sql, Row row) const {
    sqlite3_stmt* statement = nullptr;
    if (sqlite3_prepare_v2(db_, sql, -1, &statement, nullptr) != SQLITE_OK)
      throw Error(Msg() << path_.string() << ": not a COLMAP database (" << sqlite3_errmsg(db_) << ")");
    int status;
    while ((status = sqlite3_step(statement)) == SQLITE_ROW) row(statement);
    sqlite3_finalize(statement);
    if (status != SQLITE_DONE) throw Error(Msg() << path_.string() << ": read failed (" << sqlite3_errmsg(db_) << ")");
  }

  // Runs `sql` once with a blob bound to its first parameter and an integer to its second.
  void Update(const char* sql, const void* blob, int bytes, int64_t id) const {
    sqlite3_stmt* statement = nullptr;
    if (sqlite3_prepare_v2(db_, sql, -1, &statement, nullptr) != SQLITE_OK)
      throw Error(Msg() << path_.string() << ": not a COLMAP database (" << sqlite3_errmsg(db_) << ")");
    sqlite3_bind_blob(statement, 1, blob, bytes, SQLITE_TRANSIENT);
    sqlite3_bind_int64(statement, 2, id);
    const int status = sqlite3_step(statement);
    sqlite3_finalize(statement);
    if (status != SQLITE_DONE) throw Error(Msg() << path_.string() << ": write failed (" << sqlite3_errmsg(db_) << ")");
  }

  // A blob of rows x cols values of type T, its size checked against the row's shape.
  template <typename T>
  std::vector<T> Blob(sqlite3_stmt* statement, int column, int64_t rows, int64_t cols, const char* what) const {
    const int bytes = sqlite3_column_bytes(statement, column);
    if (rows < 0 || cols < 0 || static_cast<int64_t>(bytes) != rows * cols * static_cast<int64_t>(sizeof(T)))
      throw Error(Msg() << path_.string() << ": " << what << " blob holds " << bytes << " bytes for " << rows << "x" << cols << " values");
    std::vector<T> values(rows * cols);
    if (bytes > 0) std::memcpy(values.data(), sqlite3_column_blob(statement, column), bytes);
    return values;
  }

 private:
  fs::path path_;
  sqlite3* db_ = nullptr;
};

// ---- geometry

struct Pose {
  Eigen::Quaterniond rotation = Eigen::Quaterniond::Identity();  // cam_from_world
  Eigen::Vector3d translation = Eigen::Vector3d::Zero();
  Eigen::Matrix<double, 3, 4> Matrix() const {
    Eigen::Matrix<double, 3, 4> P;
    P << rotation.toRotationMatrix(), translation;
    return P;
  }
  Eigen::Vector3d Centre() const { return -(rotation.conjugate() * translation); }
};

// Pixel of a world point through pose and camera (focal scaled by `focal_scale`); T for Ceres.
template <typename T>
void ProjectPoint(const Camera& camera, const T* q_wxyz, const T* t, const T* point, const T* focal_scale, T* pixel) {
  T p[3];
  ceres::UnitQuaternionRotatePoint(q_wxyz, point, p);
  p[0] += t[0], p[1] += t[1], p[2] += t[2];
  const T x = p[0] / p[2], y = p[1] / p[2];
  const auto [k1, k2, p1, p2] = camera.distortion;
  const T r2 = x * x + y * y, radial = 1.0 + k1 * r2 + k2 * r2 * r2;
  const T xd = x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x);
  const T yd = y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y;
  pixel[0] = focal_scale[0] * camera.fx * xd + camera.cx;
  pixel[1] = focal_scale[0] * camera.fy * yd + camera.cy;
}

// One observation of one point: pixel residual of the projection.
struct ReprojectionError {
  ReprojectionError(const Camera& camera, const Eigen::Vector2d& observed) : camera(camera), observed(observed) {}
  template <typename T>
  bool operator()(const T* q, const T* t, const T* point, const T* focal_scale, T* residual) const {
    T pixel[2];
    ProjectPoint(camera, q, t, point, focal_scale, pixel);
    residual[0] = pixel[0] - observed.x();
    residual[1] = pixel[1] - observed.y();
    return true;
  }
  static ceres::CostFunction* Create(const Camera& camera, const Eigen::Vector2d& observed) {
    return new ceres::AutoDiffCostFunction<ReprojectionError, 2, 4, 3, 3, 1>(new ReprojectionError(camera, observed));
  }
  Camera camera;
  Eigen::Vector2d observed;
};

// The EXIF (or user) focal as a soft prior: (scale - 1) / relative sigma.
struct FocalPrior {
  explicit FocalPrior(double sigma) : sigma(sigma) {}
  template <typename T>
  bool operator()(const T* focal_scale, T* residual) const {
    residual[0] = (focal_scale[0] - 1.0) / sigma;
    return true;
  }
  static ceres::CostFunction* Create(double sigma) { return new ceres::AutoDiffCostFunction<FocalPrior, 1, 1>(new FocalPrior(sigma)); }
  double sigma;
};

// Linear triangulation from normalised image coordinates (x = P X up to scale), all views at once.
Eigen::Vector3d TriangulateDlt(const std::vector<Eigen::Matrix<double, 3, 4>>& poses, const std::vector<Eigen::Vector2d>& normalised) {
  Eigen::MatrixXd A(2 * poses.size(), 4);
  for (size_t i = 0; i < poses.size(); ++i) {
    A.row(2 * i) = normalised[i].x() * poses[i].row(2) - poses[i].row(0);
    A.row(2 * i + 1) = normalised[i].y() * poses[i].row(2) - poses[i].row(1);
  }
  const Eigen::Vector4d X = Eigen::JacobiSVD<Eigen::MatrixXd>(A, Eigen::ComputeFullV).matrixV().col(3);
  return X.head<3>() / X(3);
}

// Union-find over (image, keypoint) nodes: pairwise matches become multi-view tracks.
class Tracks {
 public:
  using Node = std::pair<uint32_t, uint32_t>;
  void Join(const Node& a, const Node& b) {
    const int ra = Root(Id(a)), rb = Root(Id(b));
    if (ra != rb) parent_[ra] = rb;
  }
  // Tracks that hold at most one keypoint per image (others are inconsistent matches and dropped).
  std::vector<std::vector<Node>> Consistent() {
    std::map<int, std::vector<Node>> by_root;
    for (const auto& [node, id] : ids_) by_root[Root(id)].push_back(node);
    std::vector<std::vector<Node>> tracks;
    for (auto& [root, nodes] : by_root) {
      std::set<uint32_t> images;
      for (const Node& n : nodes) images.insert(n.first);
      if (images.size() == nodes.size() && nodes.size() >= 2) tracks.push_back(std::move(nodes));
    }
    return tracks;
  }

 private:
  int Id(const Node& n) {
    const auto [it, inserted] = ids_.emplace(n, static_cast<int>(parent_.size()));
    if (inserted) parent_.push_back(it->second);
    return it->second;
  }
  int Root(int i) {
    while (parent_[i] != i) i = parent_[i] = parent_[parent_[i]];
    return i;
  }
  std::map<Node, int> ids_;
  std::vector<int> parent_;
};

class Solver {
 public:
  Solver(const MatchDatabase& db, const FewViewSfmOptions& o) : db_(db), o_(o) {
    for (const auto& [id, image] : db.images) {
      if (!db.cameras.count(image.camera_id)) throw Error(Msg() << "database: image " << image.name << " has no camera " << image.camera_id);
      cameras_[id] = CameraFromColmap(db.cameras.at(image.camera_id));
      focal_scale_.emplace(image.camera_id, 1.0);
      // Normalised, undistorted coordinates for the essential matrix, PnP and triangulation.
      std::vector<cv::Point2d> pixels, undistorted;
      for (const Eigen::Vector2d& k : image.keypoints) pixels.emplace_back(k.x(), k.y());
      cv::Mat K, distortion;
      cv::eigen2cv(cameras_[id].K(), K);
      distortion = (cv::Mat_<double>(1, 4) << cameras_[id].distortion[0], cameras_[id].distortion[1], cameras_[id].distortion[2],
                    cameras_[id].distortion[3]);
      if (!pixels.empty()) cv::undistortPoints(pixels, undistorted, K, distortion);
      auto& n = normalised_[id];
      for (const cv::Point2d& p : undistorted) n.emplace_back(p.x, p.y);
    }
    Tracks joiner;
    for (const auto& [pair, matches] : db.matches)
      for (const auto& [a, b] : matches) joiner.Join({pair.first, a}, {pair.second, b});
    for (auto& nodes : joiner.Consistent()) tracks_.push_back({std::move(nodes), Eigen::Vector3d::Zero(), false, {}});
  }

  FewViewSfmResult Run() {
    FewViewSfmResult result;
    cv::theRNG().state = o_.seed + 1;
    if (!Initialise(&result)) return result;
    Triangulate();
    Adjust();
    // Further photos, the best-connected first.
    std::vector<uint32_t> rest;
    for (const auto& [id, image] : db_.images)
      if (!poses_.count(id)) rest.push_back(id);
    while (!rest.empty()) {
      std::sort(rest.begin(), rest.end(), [&](uint32_t a, uint32_t b) { return SeenPoints(a) > SeenPoints(b); });
      const uint32_t id = rest.front();
      rest.erase(rest.begin());
      std::string why;
      if (!AddByPnp(id, &why)) {
        result.unregistered.push_back(db_.images.at(id).name + " (" + why + ")");
        continue;
      }
      Triangulate();
      Adjust();
    }
    for (int pass = 0; pass < 2; ++pass) {
      FilterObservations();
      Triangulate();
      Adjust();
    }
    FilterObservations();
    result.model = Model(&result.mean_reprojection_px);
    return result;
  }

 private:
  struct Track {
    std::vector<Tracks::Node> nodes;
    Eigen::Vector3d xyz;
    bool has_point = false;
    std::set<Tracks::Node> dropped;  // observations the filter removed
  };

  const Camera& CameraOf(uint32_t image_id) const { return cameras_.at(image_id); }
  double& FocalScaleOf(uint32_t image_id) { return focal_scale_.at(db_.images.at(image_id).camera_id); }
  double Threshold(uint32_t image_id) const { return o_.max_reprojection_px / CameraOf(image_id).fx; }

  struct PairGeometry {
    std::pair<uint32_t, uint32_t> images;
    Pose second;  // cam_from_world of the pair's second photo, the first at the origin
    int inliers = 0;
    double median_angle_deg = 0;
  };

  // Relative pose of one pair from its essential matrix, with the median triangulation angle of
  // its inliers (the parallax that decides how well the pair fixes depth).
  PairGeometry PairPose(const std::pair<uint32_t, uint32_t>& pair, const std::vector<std::pair<uint32_t, uint32_t>>& matches) {
    const auto [a, b] = pair;
    PairGeometry g{pair, {}, 0, 0};
    std::vector<cv::Point2d> pa, pb;
    for (const auto& [ka, kb] : matches) {
      pa.emplace_back(normalised_[a][ka].x(), normalised_[a][ka].y());
      pb.emplace_back(normalised_[b][kb].x(), normalised_[b][kb].y());
    }
    if (static_cast<int>(pa.size()) < o_.min_pair_inliers) return g;
    cv::Mat mask;
    const double threshold = std::min(Threshold(a), Threshold(b)) / 2;
    const cv::Mat E = cv::findEssentialMat(pa, pb, 1.0, cv::Point2d(0, 0), cv::RANSAC, 0.9999, threshold, mask);
    if (E.rows != 3 || E.cols != 3) return g;
    cv::Mat R, t;
    g.inliers = cv::recoverPose(E, pa, pb, R, t, 1.0, cv::Point2d(0, 0), mask);
    Eigen::Matrix3d rotation;
    Eigen::Vector3d translation;
    cv::cv2eigen(R, rotation);
    cv::cv2eigen(t, translation);
    g.second = Pose{Eigen::Quaterniond(rotation), translation.normalized()};
    std::vector<double> angles;
    const Pose first;
    for (size_t i = 0; i < pa.size(); ++i) {
      if (!mask.at<uint8_t>(static_cast<int>(i))) continue;
      const Eigen::Vector3d X = TriangulateDlt({first.Matrix(), g.second.Matrix()}, {Eigen::Vector2d(pa[i].x, pa[i].y), Eigen::Vector2d(pb[i].x, pb[i].y)});
      const Eigen::Vector3d ra = X - first.Centre(), rb = X - g.second.Centre();
      if (X.allFinite()) angles.push_back(std::acos(std::clamp(ra.normalized().dot(rb.normalized()), -1.0, 1.0)) * 180 / M_PI);
    }
    if (!angles.empty()) {
      std::nth_element(angles.begin(), angles.begin() + angles.size() / 2, angles.end());
      g.median_angle_deg = angles[angles.size() / 2];
    }
    return g;
  }

  // The first pair: many inliers and enough parallax (inliers x parallax, the parallax capped at
  // 4 degrees, past which more of it no longer helps).
  bool Initialise(FewViewSfmResult* result) {
    PairGeometry best;
    double best_score = 0;
    for (const auto& [pair, matches] : db_.matches) {
      const PairGeometry g = PairPose(pair, matches);
      const double score = g.inliers * std::min(g.median_angle_deg, 4.0);
      if (g.inliers >= o_.min_pair_inliers && score > best_score) best = g, best_score = score;
    }
    if (best_score <= 0) {
      for (const auto& [id, image] : db_.images)
        result->unregistered.push_back(image.name + " (no pair of photos has " + std::to_string(o_.min_pair_inliers) +
                                       " essential-matrix inliers with parallax)");
      return false;
    }
    poses_[best.images.first] = Pose{};
    poses_[best.images.second] = best.second;
    first_ = best.images.first, second_ = best.images.second;
    return true;
  }

  int SeenPoints(uint32_t image_id) const {
    int n = 0;
    for (const Track& t : tracks_)
      for (const auto& node : t.nodes) n += t.has_point && node.first == image_id;
    return n;
  }

  bool AddByPnp(uint32_t id, std::string* why) {
    std::vector<cv::Point3d> object;
    std::vector<cv::Point2d> image;
    for (const Track& t : tracks_)
      if (t.has_point)
        for (const auto& [image_id, k] : t.nodes)
          if (image_id == id) {
            object.emplace_back(t.xyz.x(), t.xyz.y(), t.xyz.z());
            image.emplace_back(normalised_[id][k].x(), normalised_[id][k].y());
          }
    if (static_cast<int>(object.size()) < o_.min_pnp_inliers) {
      *why = "sees " + std::to_string(object.size()) + " reconstructed points";
      return false;
    }
    cv::Mat rvec, tvec, inliers;
    const bool ok = cv::solvePnPRansac(object, image, cv::Mat::eye(3, 3, CV_64F), cv::noArray(), rvec, tvec, false, 1000, Threshold(id), 0.9999,
                                       inliers, cv::SOLVEPNP_EPNP);
    if (!ok || inliers.rows < o_.min_pnp_inliers) {
      *why = "PnP found " + std::to_string(inliers.rows) + " inliers among " + std::to_string(object.size()) + " points";
      return false;
    }
    cv::Mat R;
    cv::Rodrigues(rvec, R);
    Eigen::Matrix3d rotation;
    Eigen::Vector3d translation;
    cv::cv2eigen(R, rotation);
    cv::cv2eigen(tvec, translation);
    poses_[id] = Pose{Eigen::Quaterniond(rotation), translation};
    return true;
  }

  double PixelError(const Tracks::Node& node, const Eigen::Vector3d& xyz) {
    const Pose& pose = poses_.at(node.first);
    const Eigen::Vector3d in_camera = pose.rotation * xyz + pose.translation;
    if (in_camera.z() <= 0) return INFINITY;
    const double q[4] = {pose.rotation.w(), pose.rotation.x(), pose.rotation.y(), pose.rotation.z()};
    double pixel[2];
    ProjectPoint(CameraOf(node.first), q, pose.translation.data(), xyz.data(), &FocalScaleOf(node.first), pixel);
    return (Eigen::Vector2d(pixel[0], pixel[1]) - db_.images.at(node.first).keypoints[node.second]).norm();
  }

  // (Re)triangulates every track seen by two or more placed photos; keeps points in front of
  // every camera, within the reprojection bound and with enough parallax.
  void Triangulate() {
    for (Track& t : tracks_) {
      std::vector<Eigen::Matrix<double, 3, 4>> poses;
      std::vector<Eigen::Vector2d> points;
      std::vector<Tracks::Node> used;
      for (const auto& node : t.nodes)
        if (poses_.count(node.first) && !t.dropped.count(node)) {
          poses.push_back(poses_[node.first].Matrix());
          points.push_back(normalised_[node.first][node.second]);
          used.push_back(node);
        }
      t.has_point = false;
      if (used.size() < 2) continue;
      const Eigen::Vector3d xyz = TriangulateDlt(poses, points);
      if (!xyz.allFinite()) continue;
      double max_angle = 0;
      bool ok = true;
      for (size_t i = 0; i < used.size() && ok; ++i) {
        ok = PixelError(used[i], xyz) <= o_.max_reprojection_px;
        for (size_t j = 0; j < i; ++j) {
          const Eigen::Vector3d ri = xyz - poses_[used[i].first].Centre(), rj = xyz - poses_[used[j].first].Centre();
          max_angle = std::max(max_angle, std::acos(std::clamp(ri.normalized().dot(rj.normalized()), -1.0, 1.0)));
        }
      }
      if (ok && max_angle * 180 / M_PI >= o_.min_triangulation_angle_deg) t.xyz = xyz, t.has_point = true;
    }
  }

  void Adjust() {
    ceres::Problem problem;
    std::map<uint32_t, std::array<double, 4>> q;
    for (auto& [id, pose] : poses_) q[id] = {pose.rotation.w(), pose.rotation.x(), pose.rotation.y(), pose.rotation.z()};
    int residuals = 0;
    for (Track& t : tracks_) {
      if (!t.has_point) continue;
      for (const auto& node : t.nodes) {
        if (!poses_.count(node.first) || t.dropped.count(node)) continue;
        problem.AddResidualBlock(ReprojectionError::Create(CameraOf(node.first), db_.images.at(node.first).keypoints[node.second]),
                                 new ceres::HuberLoss(1.0), q[node.first].data(), poses_[node.first].translation.data(), t.xyz.data(),
                                 &FocalScaleOf(node.first));
        ++residuals;
      }
    }
    if (residuals == 0) return;
    for (auto& [id, pose] : poses_) problem.SetManifold(q[id].data(), new ceres::QuaternionManifold);
    // Gauge: the first camera fixed, and the second's largest translation component (the scale).
    problem.SetParameterBlockConstant(q[first_].data());
    problem.SetParameterBlockConstant(poses_[first_].translation.data());
    int largest;
    poses_[second_].translation.cwiseAbs().maxCoeff(&largest);
    problem.SetManifold(poses_[second_].translation.data(), new ceres::SubsetManifold(3, {largest}));
    for (auto& [camera_id, scale] : focal_scale_) {
      if (!problem.HasParameterBlock(&scale)) continue;
      if (o_.refine_focal) problem.AddResidualBlock(FocalPrior::Create(o_.focal_prior_sigma), nullptr, &scale);
      else problem.SetParameterBlockConstant(&scale);
    }
    ceres::Solver::Options options;
    options.linear_solver_type = ceres::DENSE_SCHUR;
    options.max_num_iterations = 100;
    options.function_tolerance = 1e-10;
    options.num_threads = static_cast<int>(std::max(1u, std::thread::hardware_concurrency()));
    ceres::Solver::Summary summary;
    ceres::Solve(options, &problem, &summary);
    for (auto& [id, pose] : poses_) pose.rotation = Eigen::Quaterniond(q[id][0], q[id][1], q[id][2], q[id][3]).normalized();
  }

  void FilterObservations() {
    for (Track& t : tracks_) {
      if (!t.has_point) continue;
      int kept = 0;
      for (const auto& node : t.nodes)
        if (poses_.count(node.first) && !t.dropped.count(node)) {
          if (PixelError(node, t.xyz) > o_.max_reprojection_px) t.dropped.insert(node);
          else ++kept;
        }
      if (kept < 2) t.has_point = false;
    }
  }

  ColmapModel Model(double* mean_error) {
    ColmapModel model;
    for (const auto& [id, pose] : poses_) {
      const MatchDatabase::Image& source = db_.images.at(id);
      if (!model.cameras.count(source.camera_id)) {
        ColmapCamera camera = db_.cameras.at(source.camera_id);
        const int focal_params = camera.model_id == 1 || camera.model_id == 4 ? 2 : 1;  // fx, fy or f
        for (int i = 0; i < focal_params; ++i) camera.params[i] *= focal_scale_.at(source.camera_id);
        model.cameras[source.camera_id] = camera;
      }
      ColmapImage image;
      image.image_id = id;
      image.camera_id = source.camera_id;
      image.name = source.name;
      image.qvec = Eigen::Vector4d(pose.rotation.w(), pose.rotation.x(), pose.rotation.y(), pose.rotation.z());
      if (image.qvec(0) < 0) image.qvec = -image.qvec;
      image.tvec = pose.translation;
      image.points2d = source.keypoints;
      image.point3d_ids.assign(source.keypoints.size(), kInvalidPoint3DId);
      model.images[id] = image;
    }
    double error_sum = 0;
    int observations = 0;
    uint64_t next_id = 1;
    for (const Track& t : tracks_) {
      if (!t.has_point) continue;
      ColmapPoint3D point;
      point.point3d_id = next_id;
      point.xyz = t.xyz;
      point.rgb = {128, 128, 128};
      for (const auto& node : t.nodes)
        if (poses_.count(node.first) && !t.dropped.count(node)) {
          point.track.push_back({node.first, node.second});
          const double e = PixelError(node, t.xyz);
          point.error += e;
          error_sum += e;
          ++observations;
          model.images[node.first].point3d_ids[node.second] = next_id;
        }
      point.error /= point.track.size();
      model.points3d[next_id++] = point;
    }
    *mean_error = observations ? error_sum / observations : 0;
    return model;
  }

  const MatchDatabase& db_;
  const FewViewSfmOptions o_;
  std::map<uint32_t, Camera> cameras_;
  std::map<uint32_t, double> focal_scale_;  // by camera id
  std::map<uint32_t, std::vector<Eigen::Vector2d>> normalised_;
  std::vector<Track> tracks_;
  std::map<uint32_t, Pose> poses_;
  uint32_t first_ = 0, second_ = 0;
};

}  // namespace

MatchDatabase ReadMatchDatabase(const fs::path& path) {
  const Database db(path);
  MatchDatabase out;
  db.Query("SELECT camera_id, model, width, height, params FROM cameras", [&](sqlite3_stmt* s) {
    ColmapCamera c;
    c.camera_id = static_cast<uint32_t>(sqlite3_column_int64(s, 0));
    c.model_id = sqlite3_column_int(s, 1);
    c.width = sqlite3_column_int64(s, 2);
    c.height = sqlite3_column_int64(s, 3);
    const int n = ColmapModelNumParams(c.model_id);
    if (n < 0) throw Error(Msg() << path.string() << ": camera " << c.camera_id << " has unknown model " << c.model_id);
    c.params = db.Blob<double>(s, 4, n, 1, "camera params");
    out.cameras[c.camera_id] = c;
  });
  db.Query("SELECT image_id, name, camera_id FROM images", [&](sqlite3_stmt* s) {
    MatchDatabase::Image image;
    image.image_id = static_cast<uint32_t>(sqlite3_column_int64(s, 0));
    const unsigned char* name = sqlite3_column_text(s, 1);
    image.name = name ? reinterpret_cast<const char*>(name) : "";
    image.camera_id = static_cast<uint32_t>(sqlite3_column_int64(s, 2));
    out.images[image.image_id] = image;
  });
  db.Query("SELECT image_id, rows, cols, data FROM keypoints", [&](sqlite3_stmt* s) {
    const uint32_t id = static_cast<uint32_t>(sqlite3_column_int64(s, 0));
    const int64_t rows = sqlite3_column_int64(s, 1), cols = sqlite3_column_int64(s, 2);
    if (!out.images.count(id)) throw Error(Msg() << path.string() << ": keypoints of unknown image " << id);
    if (rows > 0 && cols < 2) throw Error(Msg() << path.string() << ": keypoints of image " << id << " have " << cols << " columns");
    const std::vector<float> data = db.Blob<float>(s, 3, rows, cols, "keypoints");
    auto& keypoints = out.images[id].keypoints;
    for (int64_t r = 0; r < rows; ++r) keypoints.emplace_back(data[r * cols], data[r * cols + 1]);
  });
  auto read_pairs = [&](const char* sql, const char* what) {
    std::map<std::pair<uint32_t, uint32_t>, std::vector<std::pair<uint32_t, uint32_t>>> pairs;
    db.Query(sql, [&](sqlite3_stmt* s) {
      const uint64_t pair_id = static_cast<uint64_t>(sqlite3_column_int64(s, 0));
      const uint32_t b = static_cast<uint32_t>(pair_id % kMaxImageId), a = static_cast<uint32_t>(pair_id / kMaxImageId);
      const int64_t rows = sqlite3_column_int64(s, 1), cols = sqlite3_column_int64(s, 2);
      if (rows == 0) return;
      if (!out.images.count(a) || !out.images.count(b) || cols != 2)
        throw Error(Msg() << path.string() << ": " << what << " of pair " << pair_id << " name unknown images or have " << cols << " columns");
      const std::vector<uint32_t> data = db.Blob<uint32_t>(s, 3, rows, cols, what);
      auto& list = pairs[{a, b}];
      for (int64_t r = 0; r < rows; ++r) {
        if (data[2 * r] >= out.images[a].keypoints.size() || data[2 * r + 1] >= out.images[b].keypoints.size())
          throw Error(Msg() << path.string() << ": " << what << " of pair " << pair_id << " index a keypoint that does not exist");
        list.emplace_back(data[2 * r], data[2 * r + 1]);
      }
    });
    return pairs;
  };
  out.matches = read_pairs("SELECT pair_id, rows, cols, data FROM two_view_geometries", "verified matches");
  for (auto& [pair, list] : read_pairs("SELECT pair_id, rows, cols, data FROM matches", "matches"))
    if (!out.matches.count(pair)) out.matches[pair] = std::move(list);
  return out;
}

void SetDatabaseFocal(const fs::path& path, double focal_px) {
  const Database db(path, SQLITE_OPEN_READWRITE);
  std::vector<std::pair<int64_t, std::vector<double>>> cameras;
  db.Query("SELECT camera_id, model, params FROM cameras", [&](sqlite3_stmt* s) {
    const int model = sqlite3_column_int(s, 1), n = ColmapModelNumParams(model);
    if (n < 0 || model > 4) throw Error(Msg() << path.string() << ": camera model " << model << " is not one sfm starts a focal for");
    std::vector<double> params = db.Blob<double>(s, 2, n, 1, "camera params");
    params[0] = focal_px;
    if (model == 1 || model == 4) params[1] = focal_px;  // fx, fy
    cameras.emplace_back(sqlite3_column_int64(s, 0), std::move(params));
  });
  for (const auto& [id, params] : cameras)
    db.Update("UPDATE cameras SET params = ? WHERE camera_id = ?", params.data(), static_cast<int>(params.size() * sizeof(double)), id);
}

FewViewSfmResult SolveFewViews(const MatchDatabase& database, const FewViewSfmOptions& options) {
  return Solver(database, options).Run();
}

}  // namespace sparsenvs
