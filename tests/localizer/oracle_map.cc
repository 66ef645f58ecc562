#include "tests/localizer/oracle_map.h"

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <algorithm>
#include <chrono>
#include <cmath>
#include <fstream>
#include <map>
#include <numeric>
#include <opencv2/calib3d.hpp>
#include <opencv2/imgcodecs.hpp>
#include <sstream>
#include <unordered_map>

#include "base/file_util.h"
#include "base/logging.h"
#include "featuredb/package_writer.h"
#include "features/feature_config.h"
#include "localizer/geometry.h"
#include "localizer/io.h"

namespace helimap {
namespace localizer {
namespace testing {
namespace {

struct AerialPose {
  std::string name;
  RigidTransform cam_from_world;
};

// aerial/poses.csv: `name,time_s,qw,qx,qy,qz,tx,ty,tz`.
Expected<std::vector<AerialPose>> ReadPoses(const std::string& path) {
  std::ifstream in(path);
  if (!in) return Status::NotFound(path + ": cannot open");
  std::string line;
  if (!std::getline(in, line) || line.rfind("name,time_s,qw,qx,qy,qz,tx,ty,tz", 0) != 0) {
    return Status::InvalidArgument(path + ": expected header name,time_s,qw,qx,qy,qz,tx,ty,tz");
  }
  std::vector<AerialPose> out;
  int line_no = 1;
  while (std::getline(in, line)) {
    ++line_no;
    if (line.empty()) continue;
    std::stringstream ls(line);
    std::string cell;
    std::vector<std::string> cells;
    while (std::getline(ls, cell, ',')) cells.push_back(cell);
    if (cells.size() != 9) {
      return Status::InvalidArgument(path + ":" + std::to_string(line_no) + ": expected 9 fields");
    }
    double v[8];
    for (int k = 0; k < 8; ++k) {
      char* end = nullptr;
      v[k] = std::strtod(cells[k + 1].c_str(), &end);
      if (end == cells[k + 1].c_str() || !std::isfinite(v[k])) {
        return Status::InvalidArgument(path + ":" + std::to_string(line_no) + ": bad number '" +
                                       cells[k + 1] + "'");
      }
    }
    AerialPose p;
    p.name = cells[0];
    p.cam_from_world.rotation =
        Eigen::Quaterniond(v[1], v[2], v[3], v[4]).normalized().toRotationMatrix();
    p.cam_from_world.translation = Eigen::Vector3d(v[5], v[6], v[7]);
    out.push_back(std::move(p));
  }
  if (out.empty()) return Status::InvalidArgument(path + ": no poses");
  return out;
}

// The true DEM: vertex heights with x = x0 + c * cell, y = y0 - r * cell (row 0 = north).
struct Dem {
  cv::Mat heights;  // CV_32F.
  double x0 = 0, y0 = 0, cell = 0.01;
  float z_max = 0;

  // Bilinear height; the plane z = 0 outside the grid (docs/simulator.md).
  double Height(double x, double y) const {
    const double c = (x - x0) / cell, r = (y0 - y) / cell;
    if (c < 0 || r < 0 || c > heights.cols - 1 || r > heights.rows - 1) return 0.0;
    const int c0 = std::min(static_cast<int>(c), heights.cols - 2);
    const int r0 = std::min(static_cast<int>(r), heights.rows - 2);
    const double fc = c - c0, fr = r - r0;
    const float* a = heights.ptr<float>(r0);
    const float* b = heights.ptr<float>(r0 + 1);
    return (1 - fr) * ((1 - fc) * a[c0] + fc * a[c0 + 1]) +
           fr * ((1 - fc) * b[c0] + fc * b[c0 + 1]);
  }

  // First intersection of the ray c + t d (t > 0) with the terrain.
  bool Cast(const Eigen::Vector3d& c, const Eigen::Vector3d& d, Eigen::Vector3d* hit) const {
    if (d.z() >= -1e-6) return false;
    const double top = std::max<double>(z_max, 0.0) + 0.01;
    double t = c.z() > top ? (c.z() - top) / -d.z() : 0.0;
    const double dt = 0.25 * cell;
    double prev_t = t;
    for (int i = 0; i < 200000; ++i) {
      const Eigen::Vector3d p = c + t * d;
      if (p.z() <= Height(p.x(), p.y())) {
        double lo = prev_t, hi = t;
        for (int k = 0; k < 20; ++k) {
          const double mid = 0.5 * (lo + hi);
          const Eigen::Vector3d q = c + mid * d;
          (q.z() <= Height(q.x(), q.y()) ? hi : lo) = mid;
        }
        *hit = c + hi * d;
        return true;
      }
      if (p.z() < -10.0) return false;
      prev_t = t;
      t += dt;
    }
    return false;
  }
};

Expected<Dem> ReadDem(const std::string& scene_dir) {
  const std::string json_path = scene_dir + "/truth/dem.json";
  const std::string tiff_path = scene_dir + "/truth/dem.tiff";
  HELIMAP_ASSIGN_OR_RETURN(std::string text, ReadFileToString(json_path));
  Dem dem;
  // The georef is six numbers after "world_from_pixel"; parse them without a JSON dependency on
  // the tests' side (the localizer_io library has nlohmann, but keep this reader self-contained).
  const size_t k = text.find("\"world_from_pixel\"");
  if (k == std::string::npos) return Status::InvalidArgument(json_path + ": no world_from_pixel");
  const size_t open = text.find('[', k);
  const size_t close = text.find(']', open);
  if (open == std::string::npos || close == std::string::npos) {
    return Status::InvalidArgument(json_path + ": malformed world_from_pixel");
  }
  std::stringstream ss(text.substr(open + 1, close - open - 1));
  std::vector<double> g;
  std::string cell;
  while (std::getline(ss, cell, ',')) g.push_back(std::strtod(cell.c_str(), nullptr));
  if (g.size() != 6 || !(g[0] > 0) || g[1] != 0 || g[3] != 0 || !(g[4] < 0)) {
    return Status::InvalidArgument(json_path + ": expected an axis-aligned north-up georef");
  }
  dem.cell = g[0];
  // Pixel (u, v) in COLMAP convention; vertex (c, r) is the pixel centre (c + 0.5, r + 0.5).
  dem.x0 = g[0] * 0.5 + g[2];
  dem.y0 = g[4] * 0.5 + g[5];
  dem.heights = cv::imread(tiff_path, cv::IMREAD_UNCHANGED);
  if (dem.heights.empty() || dem.heights.type() != CV_32F || dem.heights.cols < 2 ||
      dem.heights.rows < 2) {
    return Status::InvalidArgument(tiff_path + ": not a float32 height grid");
  }
  double mx = 0;
  cv::minMaxLoc(dem.heights, nullptr, &mx);
  dem.z_max = static_cast<float>(mx);
  return dem;
}

struct Projector {
  CameraIntrinsics camera;
  RigidTransform cam_from_world;
  Eigen::Vector3d center;

  // Undistorted viewing ray (world frame, unit) of an OpenCV-convention pixel.
  Eigen::Vector3d Ray(const cv::Point2f& px) const {
    cv::Point2d n((px.x - camera.cx) / camera.fx, (px.y - camera.cy) / camera.fy);
    if (camera.HasDistortion()) {
      std::vector<cv::Point2f> in{px}, out;
      cv::undistortPoints(in, out, cv::Mat(camera.K()), cv::Mat(camera.distortion));
      n = out[0];
    }
    return (cam_from_world.rotation.transpose() * Eigen::Vector3d(n.x, n.y, 1.0)).normalized();
  }

  bool Project(const Eigen::Vector3d& x, cv::Point2d* px) const {
    const Eigen::Vector3d c = cam_from_world * x;
    if (c.z() <= 1e-6) return false;
    double u = c.x() / c.z(), v = c.y() / c.z();
    if (camera.HasDistortion()) {
      const auto& d = camera.distortion;
      const double r2 = u * u + v * v, radial = 1 + d[0] * r2 + d[1] * r2 * r2;
      const double du = 2 * d[2] * u * v + d[3] * (r2 + 2 * u * u);
      const double dv = d[2] * (r2 + 2 * v * v) + 2 * d[3] * u * v;
      u = u * radial + du;
      v = v * radial + dv;
    }
    *px = cv::Point2d(camera.fx * u + camera.cx, camera.fy * v + camera.cy);
    return px->x >= -0.5 && px->y >= -0.5 && px->x < camera.width - 0.5 &&
           px->y < camera.height - 0.5;
  }
};

struct ImageData {
  std::string name;
  Projector proj;
  features::ImageFeatures feats;
  std::vector<Eigen::Vector3d> points;  // Ray-cast point per keypoint.
  std::vector<char> has_point;
  cv::Mat bgr;
  // Keypoints bucketed in 4-px cells for the reprojection search.
  std::unordered_map<int64_t, std::vector<int>> grid;
  static int64_t Key(int cx, int cy) {
    return (static_cast<int64_t>(cx) << 32) ^ (cy & 0xffffffff);
  }
};

struct UnionFind {
  std::vector<int> parent;
  explicit UnionFind(size_t n) : parent(n) { std::iota(parent.begin(), parent.end(), 0); }
  int Find(int a) {
    while (parent[a] != a) a = parent[a] = parent[parent[a]];
    return a;
  }
  void Join(int a, int b) { parent[Find(a)] = Find(b); }
};

}  // namespace

features::FeatureExtractor::Options OracleMapOptions::DefaultFeatures() {
  features::FeatureExtractor::Options o;
  o.surf.hessian_threshold = 1000.0;
  o.max_features = 6000;
  return o;
}

Status OracleMapOptions::Check() const {
  HELIMAP_RETURN_IF_ERROR(features.Check());
  if (image_stride < 1) return Status::InvalidArgument("OracleMapOptions.image_stride >= 1");
  if (min_track_length < 1)
    return Status::InvalidArgument("OracleMapOptions.min_track_length >= 1");
  if (!(track_radius_px > 0))
    return Status::InvalidArgument("OracleMapOptions.track_radius_px > 0");
  if (!(max_point_gap_m > 0))
    return Status::InvalidArgument("OracleMapOptions.max_point_gap_m > 0");
  if (!(max_scale_ratio >= 1))
    return Status::InvalidArgument("OracleMapOptions.max_scale_ratio >= 1");
  if (!(max_descriptor_distance >= 0)) {
    return Status::InvalidArgument("OracleMapOptions.max_descriptor_distance >= 0");
  }
  if (!(elevation_cell_m >= 0)) {
    return Status::InvalidArgument("OracleMapOptions.elevation_cell_m >= 0");
  }
  return Status::Ok();
}

Expected<OracleMapSummary> BuildOracleMap(const std::string& scene_dir,
                                          const std::string& package_path,
                                          const OracleMapOptions& options) {
  const auto t0 = std::chrono::steady_clock::now();
  HELIMAP_RETURN_IF_ERROR(options.Check());
  HELIMAP_ASSIGN_OR_RETURN(CameraIntrinsics camera,
                           ReadCameraJson(scene_dir + "/aerial/cameras.json"));
  HELIMAP_ASSIGN_OR_RETURN(std::vector<AerialPose> poses,
                           ReadPoses(scene_dir + "/aerial/poses.csv"));
  HELIMAP_ASSIGN_OR_RETURN(Dem dem, ReadDem(scene_dir));
  const features::FeatureExtractor extractor(options.features);
  // Binary descriptors (ORB, AKAZE) compare by Hamming distance, the others by L2.
  const int norm_type = features::ToFeatureConfig(options.features).descriptor_type ==
                                featuredb::DescriptorType::kBinary
                            ? cv::NORM_HAMMING
                            : cv::NORM_L2;
  const auto DescriptorDistance = [norm_type](const cv::Mat& a, const cv::Mat& b) {
    return cv::norm(a, b, norm_type);
  };

  std::vector<ImageData> images;
  for (size_t i = 0; i < poses.size(); i += options.image_stride) {
    ImageData d;
    d.name = poses[i].name;
    d.proj.camera = camera;
    d.proj.cam_from_world = poses[i].cam_from_world;
    d.proj.center = poses[i].cam_from_world.Inverse().translation;
    HELIMAP_ASSIGN_OR_RETURN(d.bgr, ReadImage(scene_dir + "/aerial/images/" + d.name));
    if (d.bgr.cols != camera.width || d.bgr.rows != camera.height) {
      return Status::InvalidArgument(scene_dir + "/aerial/images/" + d.name +
                                     ": size differs from aerial/cameras.json");
    }
    auto f = extractor.Extract(d.bgr);
    if (!f.ok()) return f.status().WithContext(scene_dir + "/aerial/images/" + d.name);
    d.feats = std::move(f).value();
    const size_t n = d.feats.keypoints.size();
    d.points.resize(n);
    d.has_point.assign(n, 0);
    for (size_t k = 0; k < n; ++k) {
      const cv::Point2f& p = d.feats.keypoints[k].pt;
      d.has_point[k] = dem.Cast(d.proj.center, d.proj.Ray(p), &d.points[k]) ? 1 : 0;
      d.grid[ImageData::Key(static_cast<int>(p.x / 4), static_cast<int>(p.y / 4))].push_back(
          static_cast<int>(k));
    }
    images.push_back(std::move(d));
  }

  // Global keypoint numbering for the union-find.
  std::vector<int> offset(images.size() + 1, 0);
  for (size_t i = 0; i < images.size(); ++i)
    offset[i + 1] = offset[i] + static_cast<int>(images[i].feats.keypoints.size());
  UnionFind uf(offset.back());
  const double footprint_m =
      2.0 * std::hypot(camera.width / camera.fx, camera.height / camera.fy) *
      std::max(1.0, images.empty() ? 1.0 : images[0].proj.center.z() - dem.z_max);
  for (size_t a = 0; a < images.size(); ++a) {
    for (size_t b = 0; b < images.size(); ++b) {
      if (a == b) continue;
      const ImageData& A = images[a];
      const ImageData& B = images[b];
      if ((A.proj.center - B.proj.center).head<2>().norm() > footprint_m) continue;
      const double scale_ab = (A.proj.center.z() - dem.z_max) / (B.proj.center.z() - dem.z_max);
      for (size_t i = 0; i < A.feats.keypoints.size(); ++i) {
        if (!A.has_point[i]) continue;
        cv::Point2d px;
        if (!B.proj.Project(A.points[i], &px)) continue;
        int best = -1;
        double best_d = INFINITY;
        const int gx = static_cast<int>(px.x / 4), gy = static_cast<int>(px.y / 4);
        for (int dy = -1; dy <= 1; ++dy) {
          for (int dx = -1; dx <= 1; ++dx) {
            const auto it = B.grid.find(ImageData::Key(gx + dx, gy + dy));
            if (it == B.grid.end()) continue;
            for (int k : it->second) {
              const cv::KeyPoint& kb = B.feats.keypoints[k];
              if (std::hypot(kb.pt.x - px.x, kb.pt.y - px.y) > options.track_radius_px) continue;
              if (!B.has_point[k] || (B.points[k] - A.points[i]).norm() > options.max_point_gap_m)
                continue;
              const double ratio = A.feats.keypoints[i].size * scale_ab / kb.size;
              if (ratio > options.max_scale_ratio || ratio < 1.0 / options.max_scale_ratio)
                continue;
              const double dd = DescriptorDistance(A.feats.descriptors.row(static_cast<int>(i)),
                                                   B.feats.descriptors.row(k));
              if (options.max_descriptor_distance > 0 && dd > options.max_descriptor_distance)
                continue;
              if (dd < best_d) {
                best_d = dd;
                best = k;
              }
            }
          }
        }
        if (best >= 0) uf.Join(offset[a] + static_cast<int>(i), offset[b] + best);
      }
    }
  }

  featuredb::MapPackage pkg;
  pkg.feature_config = features::ToFeatureConfig(options.features);
  pkg.metadata.producer = "helimap localizer oracle map (tests/localizer/oracle_map.cc)";
  pkg.metadata.dataset_name = scene_dir;
  pkg.metadata.source_image_count = static_cast<uint32_t>(poses.size());
  featuredb::Camera c;
  c.camera_id = 1;
  c.model = featuredb::CameraModel::kOpenCV;
  c.width = static_cast<uint32_t>(camera.width);
  c.height = static_cast<uint32_t>(camera.height);
  c.params = {camera.fx,
              camera.fy,
              camera.cx + 0.5,
              camera.cy + 0.5,
              camera.distortion[0],
              camera.distortion[1],
              camera.distortion[2],
              camera.distortion[3]};
  pkg.cameras.push_back(c);

  // Components -> landmarks (one keypoint per image per landmark).
  std::map<int, std::vector<std::pair<int, int>>> components;  // root -> (image, keypoint).
  for (size_t i = 0; i < images.size(); ++i) {
    for (size_t k = 0; k < images[i].feats.keypoints.size(); ++k) {
      if (!images[i].has_point[k]) continue;
      components[uf.Find(offset[i] + static_cast<int>(k))].emplace_back(static_cast<int>(i),
                                                                        static_cast<int>(k));
    }
  }
  std::vector<std::vector<uint64_t>> landmark_of(images.size());
  for (size_t i = 0; i < images.size(); ++i)
    landmark_of[i].assign(images[i].feats.keypoints.size(), featuredb::kNoLandmark);
  OracleMapSummary summary;
  size_t track_total = 0;
  const size_t row_bytes = pkg.feature_config.DescriptorBytes();
  for (auto& [root, members] : components) {
    std::vector<std::pair<int, int>> track;
    std::vector<char> seen(images.size(), 0);
    for (const auto& m : members) {
      if (seen[m.first]) continue;
      seen[m.first] = 1;
      track.push_back(m);
    }
    if (static_cast<int>(track.size()) < options.min_track_length) continue;
    featuredb::Landmark l;
    l.landmark_id = pkg.landmarks.size() + 1;
    Eigen::Vector3d mean = Eigen::Vector3d::Zero();
    for (const auto& [i, k] : track) mean += images[i].points[k];
    mean /= static_cast<double>(track.size());
    l.position = {mean.x(), mean.y(), mean.z()};
    // Medoid descriptor of the track.
    size_t medoid = 0;
    double best_sum = INFINITY;
    for (size_t p = 0; p < track.size(); ++p) {
      double s = 0;
      for (size_t q = 0; q < track.size(); ++q) {
        s += DescriptorDistance(images[track[p].first].feats.descriptors.row(track[p].second),
                                images[track[q].first].feats.descriptors.row(track[q].second));
      }
      if (s < best_sum) {
        best_sum = s;
        medoid = p;
      }
    }
    const cv::Mat& md = images[track[medoid].first].feats.descriptors;
    const uint8_t* row = md.ptr(track[medoid].second);
    l.descriptor.assign(row, row + row_bytes);
    double err = 0;
    for (const auto& [i, k] : track) {
      l.track.push_back({static_cast<uint32_t>(i + 1), static_cast<uint32_t>(k)});
      landmark_of[i][k] = l.landmark_id;
      cv::Point2d px;
      if (images[i].proj.Project(mean, &px)) {
        err += std::hypot(px.x - images[i].feats.keypoints[k].pt.x,
                          px.y - images[i].feats.keypoints[k].pt.y);
      }
    }
    l.mean_reprojection_error_px = static_cast<float>(err / track.size());
    const cv::Point2f& p0 = images[track[0].first].feats.keypoints[track[0].second].pt;
    const cv::Vec3b bgr = images[track[0].first].bgr.at<cv::Vec3b>(
        std::clamp(static_cast<int>(p0.y), 0, camera.height - 1),
        std::clamp(static_cast<int>(p0.x), 0, camera.width - 1));
    l.color = {bgr[2], bgr[1], bgr[0]};
    track_total += track.size();
    pkg.landmarks.push_back(std::move(l));
  }

  for (size_t i = 0; i < images.size(); ++i) {
    const ImageData& d = images[i];
    featuredb::MapImage img;
    img.image_id = static_cast<uint32_t>(i + 1);
    img.name = d.name;
    img.camera_id = 1;
    const Eigen::Quaterniond q(d.proj.cam_from_world.rotation);
    img.cam_from_map_q = {q.w(), q.x(), q.y(), q.z()};
    if (img.cam_from_map_q[0] < 0) {
      for (double& v : img.cam_from_map_q) v = -v;
    }
    const Eigen::Vector3d& t = d.proj.cam_from_world.translation;
    img.cam_from_map_t = {t.x(), t.y(), t.z()};
    for (size_t k = 0; k < d.feats.keypoints.size(); ++k) {
      const cv::KeyPoint& kp = d.feats.keypoints[k];
      featuredb::Keypoint fk;
      fk.x = kp.pt.x + 0.5f;  // In-memory -> file pixel convention.
      fk.y = kp.pt.y + 0.5f;
      fk.scale = kp.size;
      fk.orientation_deg = kp.angle;
      fk.response = kp.response;
      fk.octave = static_cast<int16_t>(kp.octave);
      fk.class_id = static_cast<int16_t>(kp.class_id);
      fk.landmark_id = landmark_of[i][k];
      img.keypoints.push_back(fk);
      const uint8_t* row = d.feats.descriptors.ptr(static_cast<int>(k));
      img.descriptors.insert(img.descriptors.end(), row, row + row_bytes);
    }
    summary.keypoints += static_cast<int>(d.feats.keypoints.size());
    pkg.images.push_back(std::move(img));
  }

  if (options.elevation_cell_m > 0) {
    featuredb::ElevationModel e;
    const double x_max = dem.x0 + (dem.heights.cols - 1) * dem.cell;
    const double y_min = dem.y0 - (dem.heights.rows - 1) * dem.cell;
    e.origin_x_m = dem.x0;
    e.origin_y_m = y_min;
    e.cell_size_m = options.elevation_cell_m;
    e.num_cols = static_cast<uint32_t>(std::floor((x_max - dem.x0) / e.cell_size_m)) + 1;
    e.num_rows = static_cast<uint32_t>(std::floor((dem.y0 - y_min) / e.cell_size_m)) + 1;
    e.heights_m.resize(static_cast<size_t>(e.num_cols) * e.num_rows);
    for (uint32_t r = 0; r < e.num_rows; ++r) {
      for (uint32_t col = 0; col < e.num_cols; ++col) {
        e.heights_m[r * e.num_cols + col] = static_cast<float>(
            dem.Height(e.origin_x_m + col * e.cell_size_m, e.origin_y_m + r * e.cell_size_m));
      }
    }
    pkg.elevation = std::move(e);
  }

  summary.images = static_cast<int>(images.size());
  summary.landmarks = static_cast<int>(pkg.landmarks.size());
  summary.mean_track_length =
      pkg.landmarks.empty() ? 0.0 : static_cast<double>(track_total) / pkg.landmarks.size();
  HELIMAP_RETURN_IF_ERROR(featuredb::WritePackage(pkg, package_path).status());
  summary.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  HLOG(INFO) << package_path << ": oracle map of " << summary.images << " images, "
             << summary.keypoints << " keypoints, " << summary.landmarks
             << " landmarks (mean track " << summary.mean_track_length << ")";
  return summary;
}

}  // namespace testing
}  // namespace localizer
}  // namespace helimap
