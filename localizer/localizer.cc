#include "localizer/localizer.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstring>
#include <map>
#include <mutex>
#include <numeric>
#include <opencv2/imgproc.hpp>
#include <random>

#include "base/logging.h"
#include "featuredb/package_reader.h"
#include "features/descriptor_codec.h"
#include "features/feature_config.h"
#include "features/feature_extractor.h"
#include "features/image_preprocessing.h"
#include "features/pq_search.h"

namespace helimap {
namespace localizer {
namespace {

double MsSince(std::chrono::steady_clock::time_point t0) {
  return std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
}

RigidTransform FromQt(const double q[4], const double t[3]) {
  RigidTransform r;
  r.rotation = Eigen::Quaterniond(q[0], q[1], q[2], q[3]).normalized().toRotationMatrix();
  r.translation = Eigen::Vector3d(t[0], t[1], t[2]);
  return r;
}

// Where the ray of pixel `px` (OpenCV convention) of a camera meets the plane z = ground_z.
bool RayToGround(const CameraIntrinsics& camera, const RigidTransform& cam_from_world,
                 const cv::Point2d& px, double ground_z, Eigen::Vector2d* out) {
  const Eigen::Vector3d ray_cam((px.x - camera.cx) / camera.fx, (px.y - camera.cy) / camera.fy,
                                1.0);
  const Eigen::Vector3d ray = cam_from_world.rotation.transpose() * ray_cam;
  const Eigen::Vector3d c = cam_from_world.Inverse().translation;
  if (std::abs(ray.z()) < 1e-9) return false;
  const double s = (ground_z - c.z()) / ray.z();
  if (s <= 0.0) return false;
  *out = (c + s * ray).head<2>();
  return true;
}

}  // namespace

Status QueryOptions::Check() const {
  if (!(local_contrast_sigma_px > 0.0)) {
    return Status::InvalidArgument("QueryOptions.local_contrast_sigma_px must be > 0");
  }
  if (!(hessian_threshold >= 0.0)) {
    return Status::InvalidArgument("QueryOptions.hessian_threshold must be >= 0 (0 = package's)");
  }
  if (max_features < -1) {
    return Status::InvalidArgument("QueryOptions.max_features must be >= -1 (-1 = package's)");
  }
  return Status::Ok();
}

// The query after QueryOptions::contrast (8-bit grey or as given for kNone).
static Expected<cv::Mat> ApplyQueryContrast(const cv::Mat& image, const QueryOptions& o) {
  if (o.contrast == QueryContrast::kNone) return image;
  HELIMAP_ASSIGN_OR_RETURN(cv::Mat grey, features::ToGray8(image));
  if (o.contrast == QueryContrast::kClahe) {
    return features::EqualizeImage(grey, features::Equalization::kClahe);
  }
  cv::Mat out;
  cv::Mat f, mean, d, var;
  grey.convertTo(f, CV_32F);
  cv::GaussianBlur(f, mean, cv::Size(0, 0), o.local_contrast_sigma_px);
  d = f - mean;
  cv::GaussianBlur(d.mul(d), var, cv::Size(0, 0), o.local_contrast_sigma_px);
  cv::sqrt(var + 4.0, var);  // eps: 2 grey levels, so flat areas stay flat.
  cv::Mat z = d / var;
  z.convertTo(out, CV_8U, 40.0, 128.0);
  // The bird's-eye warp's empty border stays empty (no texture edge against it).
  out.setTo(0, grey == 0);
  return out;
}

Status GroundRansacOptions::Check() const {
  if (max_iterations < 1) return Status::InvalidArgument("GroundRansacOptions.max_iterations >= 1");
  if (!(inlier_m > 0.0)) return Status::InvalidArgument("GroundRansacOptions.inlier_m > 0");
  if (min_inliers < 3) return Status::InvalidArgument("GroundRansacOptions.min_inliers >= 3");
  if (!(min_margin >= 1.0)) return Status::InvalidArgument("GroundRansacOptions.min_margin >= 1");
  if (!(min_separation_m > 0.0)) {
    return Status::InvalidArgument("GroundRansacOptions.min_separation_m > 0");
  }
  return Status::Ok();
}

namespace {

// world = R(theta) body + t.
struct Rigid2 {
  double theta = 0.0;
  Eigen::Vector2d t = Eigen::Vector2d::Zero();
  Eigen::Vector2d operator*(const Eigen::Vector2d& b) const {
    const double c = std::cos(theta), s = std::sin(theta);
    return Eigen::Vector2d(c * b.x() - s * b.y(), s * b.x() + c * b.y()) + t;
  }
};

// Least-squares 2-D rigid transform of body points onto world points (Umeyama without scale).
Rigid2 FitRigid2(const std::vector<Eigen::Vector2d>& body,
                 const std::vector<Eigen::Vector2d>& world, const std::vector<int>& idx) {
  Eigen::Vector2d mb = Eigen::Vector2d::Zero(), mw = Eigen::Vector2d::Zero();
  for (int i : idx) mb += body[i], mw += world[i];
  mb /= static_cast<double>(idx.size());
  mw /= static_cast<double>(idx.size());
  double sxx = 0.0, sxy = 0.0;
  for (int i : idx) {
    const Eigen::Vector2d a = body[i] - mb, b = world[i] - mw;
    sxx += a.dot(b);
    sxy += a.x() * b.y() - a.y() * b.x();
  }
  Rigid2 r;
  r.theta = std::atan2(sxy, sxx);
  r.t = mw - Rigid2{r.theta, Eigen::Vector2d::Zero()} * mb;
  return r;
}

// 2-point RANSAC of the rover pose over putative (body ground point, landmark xy) pairs; `query`
// groups the pairs of one query feature (counted once). Returns the inlier count (0: none).
int GroundRansac(const std::vector<Eigen::Vector2d>& body,
                 const std::vector<Eigen::Vector2d>& world, const std::vector<int>& query,
                 const GroundRansacOptions& o, Rigid2* pose) {
  const int n = static_cast<int>(body.size());
  if (n < o.min_inliers) return 0;
  std::mt19937_64 rng(12345);
  std::uniform_int_distribution<int> pick(0, n - 1);
  const double thr2 = o.inlier_m * o.inlier_m;
  auto count = [&](const Rigid2& r, std::vector<int>* inliers) {
    int c = 0, last_query = -1;
    for (int i = 0; i < n; ++i) {
      if ((r * body[i] - world[i]).squaredNorm() > thr2) continue;
      if (query[i] == last_query) continue;
      last_query = query[i];
      ++c;
      if (inliers) inliers->push_back(i);
    }
    return c;
  };
  struct Hyp {
    int inliers;
    Rigid2 pose;
  };
  std::vector<Hyp> best;  // Good hypotheses, for the margin test.
  int best_count = 0;
  Rigid2 best_pose;
  for (int it = 0; it < o.max_iterations; ++it) {
    const int a = pick(rng), b = pick(rng);
    if (query[a] == query[b]) continue;
    const Eigen::Vector2d db = body[b] - body[a], dw = world[b] - world[a];
    const double lb = db.norm(), lw = dw.norm();
    if (lb < 0.2 || std::abs(lb - lw) > 2.0 * o.inlier_m) continue;
    Rigid2 r;
    r.theta = std::atan2(dw.y(), dw.x()) - std::atan2(db.y(), db.x());
    r.t = world[a] - Rigid2{r.theta, Eigen::Vector2d::Zero()} * body[a];
    const int c = count(r, nullptr);
    if (c >= std::max(3, o.min_inliers / 2)) best.push_back({c, r});
    if (c > best_count) best_count = c, best_pose = r;
  }
  if (best_count < o.min_inliers) return 0;
  std::vector<int> inliers;
  count(best_pose, &inliers);
  Rigid2 refined = FitRigid2(body, world, inliers);
  inliers.clear();
  const int c = count(refined, &inliers);
  if (c < o.min_inliers) return 0;
  // The best rival pose far from this one.
  int rival = 0;
  for (const Hyp& h : best) {
    if ((h.pose.t - refined.t).norm() > o.min_separation_m) rival = std::max(rival, h.inliers);
  }
  if (static_cast<double>(c) < o.min_margin * rival) return 0;
  *pose = FitRigid2(body, world, inliers);
  return c;
}

}  // namespace

Status FastPassOptions::Check() const {
  if (max_features < 1) return Status::InvalidArgument("FastPassOptions.max_features >= 1");
  if (checks < 1) return Status::InvalidArgument("FastPassOptions.checks >= 1");
  if (accept_pnp_inliers < 1) {
    return Status::InvalidArgument("FastPassOptions.accept_pnp_inliers >= 1");
  }
  return Status::Ok();
}

Status LocalizerOptions::Check() const {
  HELIMAP_RETURN_IF_ERROR(matcher.Check());
  HELIMAP_RETURN_IF_ERROR(query.Check());
  HELIMAP_RETURN_IF_ERROR(ground_ransac.Check());
  HELIMAP_RETURN_IF_ERROR(fast_pass.Check());
  HELIMAP_RETURN_IF_ERROR(similarity.Check());
  HELIMAP_RETURN_IF_ERROR(pnp.Check());
  HELIMAP_RETURN_IF_ERROR(mount.Check());
  if (birds_eye && !birds_eye_auto) HELIMAP_RETURN_IF_ERROR(birds_eye_options.Check());
  if (matcher.cross_check) {
    return Status::InvalidArgument(
        "LocalizerOptions.matcher.cross_check is not supported: the localizer's ratio test runs "
        "across tiles, on merged neighbour lists");
  }
  if (max_candidates < 1) return Status::InvalidArgument("LocalizerOptions.max_candidates >= 1");
  if (!(heading_baseline_m > 0.0)) {
    return Status::InvalidArgument("LocalizerOptions.heading_baseline_m must be > 0");
  }
  if (!(look_max_range_m > 0.0)) {
    return Status::InvalidArgument("LocalizerOptions.look_max_range_m must be > 0");
  }
  return Status::Ok();
}

Status ObservationModelOptions::Check() const {
  if (!(sigma_m > 0.0)) return Status::InvalidArgument("ObservationModelOptions.sigma_m > 0");
  if (!(floor >= 0.0)) return Status::InvalidArgument("ObservationModelOptions.floor >= 0");
  if (!(pnp_weight >= 0.0))
    return Status::InvalidArgument("ObservationModelOptions.pnp_weight >= 0");
  if (!(pnp_min_sigma_m > 0.0) || !(pnp_min_sigma_rad > 0.0)) {
    return Status::InvalidArgument("ObservationModelOptions.pnp_min_sigma_* must be > 0");
  }
  if (!(pose_min_sigma_m > 0.0) || !(pose_min_sigma_rad > 0.0)) {
    return Status::InvalidArgument("ObservationModelOptions.pose_min_sigma_* must be > 0");
  }
  if (!(heading_sigma_rad >= 0.0)) {
    return Status::InvalidArgument("ObservationModelOptions.heading_sigma_rad >= 0");
  }
  if (max_candidate_hypotheses < 0) {
    return Status::InvalidArgument("ObservationModelOptions.max_candidate_hypotheses >= 0");
  }
  if (!(candidate_hypothesis_weight > 0.0)) {
    return Status::InvalidArgument("ObservationModelOptions.candidate_hypothesis_weight > 0");
  }
  return Status::Ok();
}

struct MapImageInfo {
  uint32_t image_id = 0;
  size_t index = 0;
  std::string name;
  RigidTransform cam_from_map;
  CameraIntrinsics camera;
};

// One tile's search data, prepared on first use. A tiled package stores per tile the encoded
// search descriptors (row i = landmark landmark_indices[i]), the codec's codebook and a prebuilt
// index over exactly those rows (docs/tiler.md); the query is encoded with the same codec, or, for
// product-quantized tiles, searched by asymmetric distance (features/pq_search.h). A package
// without search descriptors (straight from the map builder) is searched on its landmark
// descriptors with an index built here.
struct TileSearch {
  bool ready = false;
  Status status;
  std::vector<uint32_t> landmark_indices;
  cv::Mat descriptors;                             // Search rows (a copy or a mapped view).
  std::optional<features::DescriptorCodec> codec;  // Set for encodings other than raw.
  std::optional<features::Matcher> matcher;        // L2 / Hamming search.
  std::optional<features::PqSearcher> pq;          // ADC search over PQ codes.
  bool used_prebuilt_index = false;
  // Factor taking this tile's search distances to the units of the codec's projected values (the
  // u8 quantization step; 1 otherwise), so that distances from tiles with different codebooks
  // are compared on one scale by the cross-tile ratio test.
  float distance_scale = 1.0f;
  // PQ tiles: the codec's mean squared quantization error, for the distortion-corrected ratio test
  // of features/pq_search.h (0: no correction).
  float pq_distortion_sq = 0.0f;
};

// One candidate landmark of a query, from one tile's k-NN search, with its distance in common
// units and the two corrected estimates the ratio test compares (equal to `distance` except for
// PQ tiles; features/pq_search.h).
struct TileCandidate {
  uint32_t landmark = 0;
  float distance = 0.0f;
  float as_match = 0.0f;  // Corrected distance under "this is the match".
  float as_other = 0.0f;  // Corrected distance under "this is not the match".
  bool corrected = false;
};

namespace {

// Merges per-tile candidates and applies the ratio test across tiles (see LocalizeImage()).
std::vector<cv::DMatch> MergeAndFilter(std::vector<std::vector<TileCandidate>>* candidates,
                                       const features::MatcherOptions& options) {
  // Per query: nearest first (ties by landmark index, so the result does not depend on the tile
  // order), each landmark once, the two nearest kept.
  std::vector<std::vector<features::Neighbor>> knn(candidates->size());
  for (size_t q = 0; q < candidates->size(); ++q) {
    std::vector<TileCandidate>& c = (*candidates)[q];
    std::sort(c.begin(), c.end(), [](const TileCandidate& a, const TileCandidate& b) {
      return a.distance != b.distance ? a.distance < b.distance : a.landmark < b.landmark;
    });
    size_t kept = 0;
    for (size_t i = 0; i < c.size() && kept < 2; ++i) {
      bool seen = false;
      for (size_t j = 0; j < kept; ++j) seen = seen || c[j].landmark == c[i].landmark;
      if (seen) continue;
      c[kept++] = c[i];
    }
    c.resize(kept);
    for (const TileCandidate& t : c) {
      knn[q].push_back({static_cast<int>(t.landmark), t.distance});
    }
  }
  return features::FilterNeighbors(
      knn, options,
      [&](size_t q) {
        const TileCandidate& a = (*candidates)[q][0];
        const TileCandidate& b = (*candidates)[q][1];
        // As PqSearcher::PassesRatioTest: with the PQ correction a tie is ambiguous.
        if ((a.corrected || b.corrected) && !(a.distance < b.distance)) return false;
        return static_cast<double>(a.as_match) < options.ratio * static_cast<double>(b.as_other);
      },
      nullptr);
}

}  // namespace

// The `n` strongest of `f`'s points (by detector response; ties: the earlier point), in their
// original order, with their descriptor rows.
features::ImageFeatures StrongestFeatures(const features::ImageFeatures& f, int n) {
  std::vector<int> order(f.keypoints.size());
  std::iota(order.begin(), order.end(), 0);
  const auto stronger = [&](int a, int b) {
    const float ra = f.keypoints[static_cast<size_t>(a)].response;
    const float rb = f.keypoints[static_cast<size_t>(b)].response;
    return ra != rb ? ra > rb : a < b;
  };
  if (static_cast<size_t>(n) < order.size()) {
    std::nth_element(order.begin(), order.begin() + n, order.end(), stronger);
    order.resize(static_cast<size_t>(n));
  }
  std::sort(order.begin(), order.end());
  features::ImageFeatures out = f;
  out.keypoints.clear();
  out.descriptors =
      cv::Mat(static_cast<int>(order.size()), f.descriptors.cols, f.descriptors.type());
  for (size_t i = 0; i < order.size(); ++i) {
    out.keypoints.push_back(f.keypoints[static_cast<size_t>(order[i])]);
    f.descriptors.row(order[i]).copyTo(out.descriptors.row(static_cast<int>(i)));
  }
  return out;
}

struct Localizer::Impl {
  LocalizerOptions options;
  featuredb::PackageReader reader;
  features::FeatureExtractor::Options extractor_options;
  features::DescriptorType descriptor_type = features::DescriptorType::kFloat32;
  std::unique_ptr<features::FeatureExtractor> extractor;
  std::vector<MapImageInfo> images;
  std::map<uint32_t, size_t> image_by_id;
  featuredb::Span<featuredb::format::LandmarkRecord> landmarks;
  featuredb::DescriptorRows landmark_descriptors;
  std::optional<featuredb::ElevationModel> elevation;
  double median_ground_z = 0.0;
  double map_gsd_m = 0.0;
  // Concurrent LocalizeImage() calls (issue 14 item 5): each tile's search data is prepared once,
  // under its own std::once_flag, by the first query that needs it (the others wait for that tile
  // only) and is immutable afterwards; the searches themselves are const and thread-safe
  // (features::Matcher, PqSearcher, DescriptorCodec; the package reader locks internally). All
  // other per-query state lives on the caller's stack.
  struct TileSlot {
    std::once_flag once;
    TileSearch search;
  };
  size_t num_tiles = 0;
  std::unique_ptr<TileSlot[]> tiles;                                       // num_tiles slots.
  mutable std::mutex codecs_mutex;                                         // Guards shared_codecs.
  mutable std::map<std::string, features::DescriptorCodec> shared_codecs;  // By encoding.

  Status MatchScoreAndPose(const features::ImageFeatures& qf, int checks,
                           const CameraIntrinsics& camera, const CameraIntrinsics& pnp_camera,
                           const std::optional<BirdsEyeView>& bev, const PriorRegion* prior,
                           LocalizationResult* out) const;

  // Tile t's search data, prepared on first use (thread-safe; see TileSlot).
  Status PrepareTile(size_t t) const {
    TileSlot& slot = tiles[t];
    std::call_once(slot.once, [&] {
      TileSearch& ts = slot.search;
      ts.status = PrepareTileUncached(t, &ts);
      if (!ts.status.ok()) {
        ts.status = ts.status.WithContext(reader.path() + ": tile " + std::to_string(t));
      }
      ts.ready = true;
    });
    return slot.search.status;
  }

  Status PrepareTileUncached(size_t t, TileSearch* ts) const {
    HELIMAP_ASSIGN_OR_RETURN(featuredb::TileView view, reader.Tile(t));
    ts->landmark_indices.assign(view.landmark_indices.begin(), view.landmark_indices.end());
    const size_t rows = ts->landmark_indices.size();
    if (rows == 0) return Status::Ok();
    const std::string encoding(view.descriptor_encoding);
    const bool has_search = !view.search_descriptors.empty();
    const size_t row_bytes = landmark_descriptors.row_bytes;
    features::DescriptorType type = descriptor_type;
    uint8_t* search_bytes = const_cast<uint8_t*>(view.search_descriptors.data());
    if (has_search && !encoding.empty() && encoding != "raw") {
      HELIMAP_ASSIGN_OR_RETURN(features::DescriptorCodec codec, TileCodec(t, view));
      if (descriptor_type != features::DescriptorType::kFloat32 ||
          static_cast<size_t>(codec.input_dim()) * 4 != row_bytes) {
        return Status::Corruption("codec " + encoding + " expects " +
                                  std::to_string(codec.input_dim()) +
                                  "-dimensional float descriptors, the package's are not");
      }
      if (view.search_descriptors.size() != rows * codec.EncodedRowBytes()) {
        return Status::Corruption(std::to_string(view.search_descriptors.size()) +
                                  " search descriptor bytes for " + std::to_string(rows) +
                                  " landmarks of " + std::to_string(codec.EncodedRowBytes()) +
                                  " bytes (" + encoding + ")");
      }
      if (codec.product_quantized()) {
        HELIMAP_ASSIGN_OR_RETURN(features::PqSearcher pq,
                                 features::PqSearcher::Create(codec, view.search_descriptors.data(),
                                                              view.search_descriptors.size()));
        ts->pq = std::move(pq);
        ts->pq_distortion_sq = codec.pq_mean_distortion_sq();
        ts->codec = std::move(codec);
        return Status::Ok();
      }
      if (codec.quantized()) {
        // The u8 step: one code unit in every dimension (docs: y = round((x - offset) / step)).
        cv::Mat unit = cv::Mat::zeros(2, codec.output_dim(), CV_8U);
        unit.at<uint8_t>(1, 0) = 1;
        HELIMAP_ASSIGN_OR_RETURN(cv::Mat decoded, codec.Decode(unit));
        ts->distance_scale = decoded.at<float>(1, 0) - decoded.at<float>(0, 0);
        if (!(ts->distance_scale > 0.0f) || !std::isfinite(ts->distance_scale)) {
          return Status::Corruption("codec " + encoding + " has a non-positive quantization step");
        }
      }
      type =
          codec.quantized() ? features::DescriptorType::kUint8 : features::DescriptorType::kFloat32;
      ts->descriptors = cv::Mat(static_cast<int>(rows), codec.output_dim(),
                                codec.quantized() ? CV_8U : CV_32F, search_bytes);
      ts->codec = std::move(codec);
    } else {
      const int mat_type = features::DescriptorMatType(descriptor_type);
      const int cols = static_cast<int>(mat_type == CV_32F ? row_bytes / 4 : row_bytes);
      if (has_search) {
        if (view.search_descriptors.size() != rows * row_bytes) {
          return Status::Corruption(std::to_string(view.search_descriptors.size()) +
                                    " raw search descriptor bytes for " + std::to_string(rows) +
                                    " landmarks of " + std::to_string(row_bytes) + " bytes");
        }
        ts->descriptors = cv::Mat(static_cast<int>(rows), cols, mat_type, search_bytes);
      } else {
        ts->descriptors.create(static_cast<int>(rows), cols, mat_type);
        for (size_t i = 0; i < rows; ++i) {
          std::memcpy(ts->descriptors.ptr(static_cast<int>(i)),
                      landmark_descriptors.Row(ts->landmark_indices[i]), row_bytes);
        }
      }
    }
    // Mapped float rows are 4-byte aligned in a package written by featuredb; copy otherwise.
    if (ts->descriptors.type() == CV_32F &&
        reinterpret_cast<uintptr_t>(ts->descriptors.data) % alignof(float) != 0) {
      ts->descriptors = ts->descriptors.clone();
    }
    if (!view.index_kind.empty() && !view.index_blob.empty()) {
      features::MatcherOptions mo = options.matcher;
      auto algo = features::MatchAlgorithmFromName(std::string(view.index_kind));
      if (algo.ok()) {
        mo.algorithm = *algo;
        auto m = features::Matcher::Load(view.index_blob.data(), view.index_blob.size(),
                                         ts->descriptors, type, mo);
        if (m.ok()) {
          ts->matcher = std::move(m).value();
          ts->used_prebuilt_index = true;
          return Status::Ok();
        }
        HLOG(WARNING) << reader.path() << ": tile " << t << ": index blob unusable ("
                      << m.status().ToString() << "), rebuilding";
      }
    }
    features::MatcherOptions mo = options.matcher;
    if (type == features::DescriptorType::kBinary &&
        mo.algorithm == features::MatchAlgorithm::kFlannKdTree) {
      mo.algorithm = features::MatchAlgorithm::kFlannHierarchical;
    }
    HELIMAP_ASSIGN_OR_RETURN(features::Matcher m,
                             features::Matcher::Build(ts->descriptors, type, mo));
    ts->matcher = std::move(m);
    return Status::Ok();
  }

  // The codec of tile `t`: its own codebook, or, for a package tiled with a shared codebook (the
  // tiler's --shared-codebook; metadata tiler.codebook = shared), the codebook of the first tile
  // with the same encoding that has one (docs/tiler.md).
  Expected<features::DescriptorCodec> TileCodec(size_t t, const featuredb::TileView& view) const {
    const std::string encoding(view.descriptor_encoding);
    if (!view.codebook.empty()) {
      return features::DescriptorCodec::Load(encoding, view.codebook.data(), view.codebook.size());
    }
    {
      std::lock_guard<std::mutex> lock(codecs_mutex);
      const auto cached = shared_codecs.find(encoding);
      if (cached != shared_codecs.end()) return cached->second;
    }
    for (size_t u = 0; u < num_tiles; ++u) {
      if (u == t) continue;
      HELIMAP_ASSIGN_OR_RETURN(featuredb::TileView other, reader.Tile(u));
      if (other.descriptor_encoding != view.descriptor_encoding || other.codebook.empty()) continue;
      HELIMAP_ASSIGN_OR_RETURN(
          features::DescriptorCodec codec,
          features::DescriptorCodec::Load(encoding, other.codebook.data(), other.codebook.size()));
      std::lock_guard<std::mutex> lock(codecs_mutex);
      shared_codecs.emplace(encoding, codec);
      return codec;
    }
    return Status::Corruption("encoding " + encoding +
                              " needs a codebook, and no tile of the package has one");
  }

  // The k nearest landmarks of every query row in one prepared tile (encoding the queries with
  // the tile's codec), appended to `out[q]` as package landmark indices with common-unit
  // distances.
  Status SearchTile(const TileSearch& ts, const cv::Mat& query, int k, int checks,
                    std::vector<std::vector<TileCandidate>>* out) const {
    std::vector<std::vector<features::Neighbor>> knn;
    if (!ts.codec) {
      HELIMAP_ASSIGN_OR_RETURN(knn, ts.matcher->KnnSearch(query, k, checks));
    } else {
      cv::Mat q = query;
      if (q.type() != CV_32F) q.convertTo(q, CV_32F);
      if (ts.pq) {
        HELIMAP_ASSIGN_OR_RETURN(knn, ts.pq->KnnSearch(q, k));
      } else {
        HELIMAP_ASSIGN_OR_RETURN(cv::Mat encoded, ts.codec->Encode(q));
        HELIMAP_ASSIGN_OR_RETURN(knn, ts.matcher->KnnSearch(encoded, k, checks));
      }
    }
    const double xi = ts.pq_distortion_sq;
    for (size_t q = 0; q < knn.size() && q < out->size(); ++q) {
      for (const features::Neighbor& n : knn[q]) {
        if (n.train_index < 0 || static_cast<size_t>(n.train_index) >= ts.landmark_indices.size())
          continue;
        TileCandidate c;
        c.landmark = ts.landmark_indices[n.train_index];
        c.distance = n.distance * ts.distance_scale;
        c.as_match = c.as_other = c.distance;
        if (xi > 0.0) {
          const double d2 = static_cast<double>(c.distance) * c.distance;
          c.as_match = static_cast<float>(std::sqrt(std::max(d2 - xi, 0.0)));
          c.as_other = static_cast<float>(std::sqrt(d2 + xi));
          c.corrected = true;
        }
        (*out)[q].push_back(c);
      }
    }
    return Status::Ok();
  }

  double GroundZ(double x, double y) const {
    if (elevation && elevation->num_cols > 0 && elevation->num_rows > 0) {
      const double c = (x - elevation->origin_x_m) / elevation->cell_size_m;
      const double r = (y - elevation->origin_y_m) / elevation->cell_size_m;
      const long ci = std::clamp<long>(std::lround(c), 0, elevation->num_cols - 1);
      const long ri = std::clamp<long>(std::lround(r), 0, elevation->num_rows - 1);
      const float z = elevation->heights_m[ri * elevation->num_cols + ci];
      if (std::isfinite(z)) return z;
    }
    return median_ground_z;
  }
};

Localizer::Localizer(std::unique_ptr<Impl> impl) : impl_(std::move(impl)) {}
Localizer::Localizer(Localizer&&) noexcept = default;
Localizer& Localizer::operator=(Localizer&&) noexcept = default;
Localizer::~Localizer() = default;

Expected<Localizer> Localizer::Open(const std::string& package_path,
                                    const LocalizerOptions& options) {
  HELIMAP_RETURN_IF_ERROR(options.Check());
  auto impl = std::make_unique<Impl>();
  impl->options = options;
  HELIMAP_ASSIGN_OR_RETURN(impl->reader, featuredb::PackageReader::Open(package_path));
  const featuredb::PackageReader& reader = impl->reader;
  auto eo = features::FromFeatureConfig(reader.feature_config());
  if (!eo.ok()) return eo.status().WithContext(package_path + ": feature configuration");
  impl->extractor_options = *eo;
  impl->descriptor_type =
      features::FromPackageDescriptorType(reader.feature_config().descriptor_type);
  // The query's detector: the package's configuration with the rover-side overrides (the
  // descriptor is untouched, so query and map descriptors stay comparable).
  features::FeatureExtractor::Options query_eo = impl->extractor_options;
  if (options.query.hessian_threshold > 0.0) {
    query_eo.surf.hessian_threshold = options.query.hessian_threshold;
  }
  if (options.query.max_features >= 0) query_eo.max_features = options.query.max_features;
  HELIMAP_RETURN_IF_ERROR(query_eo.Check());
  impl->extractor = std::make_unique<features::FeatureExtractor>(query_eo);
  std::map<uint32_t, CameraIntrinsics> cameras;
  for (const featuredb::Camera& c : reader.cameras()) {
    auto ci =
        CameraIntrinsics::FromColmap(featuredb::CameraModelName(c.model), static_cast<int>(c.width),
                                     static_cast<int>(c.height), c.params);
    if (!ci.ok()) {
      return ci.status().WithContext(package_path + ": camera " + std::to_string(c.camera_id));
    }
    cameras[c.camera_id] = *ci;
  }
  for (size_t i = 0; i < reader.num_images(); ++i) {
    HELIMAP_ASSIGN_OR_RETURN(featuredb::ImageView v, reader.Image(i));
    MapImageInfo info;
    info.image_id = v.record->image_id;
    info.index = i;
    info.name = std::string(v.name);
    info.cam_from_map = FromQt(v.record->cam_from_map_q, v.record->cam_from_map_t);
    const auto cam = cameras.find(v.record->camera_id);
    if (cam == cameras.end()) {
      return Status::Corruption(package_path + ": image " + info.name + " references camera " +
                                std::to_string(v.record->camera_id) + " that does not exist");
    }
    info.camera = cam->second;
    impl->image_by_id[info.image_id] = impl->images.size();
    impl->images.push_back(std::move(info));
  }
  HELIMAP_ASSIGN_OR_RETURN(impl->landmarks, reader.Landmarks());
  HELIMAP_ASSIGN_OR_RETURN(impl->landmark_descriptors, reader.LandmarkDescriptors());
  if (impl->landmarks.empty()) {
    return Status::FailedPrecondition(package_path + ": the package has no landmarks to match");
  }
  if (reader.has_elevation()) {
    HELIMAP_ASSIGN_OR_RETURN(auto dem, reader.Elevation());
    impl->elevation = std::move(dem);
  }
  std::vector<double> zs;
  zs.reserve(impl->landmarks.size());
  for (const auto& l : impl->landmarks) zs.push_back(l.position[2]);
  std::nth_element(zs.begin(), zs.begin() + zs.size() / 2, zs.end());
  impl->median_ground_z = zs[zs.size() / 2];
  std::vector<double> gsds;
  for (const MapImageInfo& info : impl->images) {
    const Eigen::Vector3d c = info.cam_from_map.Inverse().translation;
    const double h = c.z() - impl->GroundZ(c.x(), c.y());
    if (h > 0.0) gsds.push_back(h / info.camera.fx);
  }
  if (!gsds.empty()) {
    std::nth_element(gsds.begin(), gsds.begin() + gsds.size() / 2, gsds.end());
    impl->map_gsd_m = gsds[gsds.size() / 2];
  }
  impl->num_tiles = reader.num_tiles();
  impl->tiles = std::make_unique<Impl::TileSlot[]>(impl->num_tiles);
  HLOG(DEBUG) << package_path << ": " << impl->images.size() << " images, "
              << impl->landmarks.size() << " landmarks, " << impl->num_tiles << " tiles";
  return Localizer(std::move(impl));
}

const LocalizerOptions& Localizer::options() const { return impl_->options; }

MapBounds Localizer::bounds() const {
  const featuredb::Extent& e = impl_->reader.extent();
  MapBounds b{e.min_m[0], e.min_m[1], e.max_m[0], e.max_m[1]};
  if (b.Width() <= 0.0) b.max_x_m = b.min_x_m + 1.0;
  if (b.Height() <= 0.0) b.max_y_m = b.min_y_m + 1.0;
  return b;
}

double Localizer::GroundHeight(double x_m, double y_m) const { return impl_->GroundZ(x_m, y_m); }

double Localizer::map_gsd_m_per_px() const { return impl_->map_gsd_m; }

Expected<BirdsEyeView> Localizer::BirdsEyeFor(const CameraIntrinsics& camera) const {
  const LocalizerOptions& o = impl_->options;
  if (!o.birds_eye_auto) return ComputeBirdsEyeView(camera, o.mount, o.birds_eye_options);
  BirdsEyeOptions b = o.birds_eye_options;
  b.near_m = 0.0;
  // The top image row's ray, angle below the horizontal (the camera is level across).
  const double top = o.mount.pitch_down_rad - std::atan((camera.cy + 0.5) / camera.fy);
  const double h = o.mount.height_m;
  double far = o.look_max_range_m;
  if (top > 0.02) far = std::min(far, o.mount.forward_m + h / std::tan(top));
  const double slant = std::hypot(far - o.mount.forward_m, h);
  b.far_m = far;
  b.half_width_m = std::min(far, slant * (camera.cx + 0.5) / camera.fx);
  // Match the map's scale, but never much coarser than the rover's own resolution mid-range.
  const double rover_gsd = std::hypot(0.5 * far, h) / camera.fx;
  b.gsd_m_per_px = impl_->map_gsd_m > 0.0 ? std::min(impl_->map_gsd_m, 4.0 * rover_gsd) : rover_gsd;
  return ComputeBirdsEyeView(camera, o.mount, b);
}

std::vector<Eigen::Vector3d> Localizer::LandmarkPositions() const {
  std::vector<Eigen::Vector3d> out;
  for (const auto& l : impl_->landmarks)
    out.emplace_back(l.position[0], l.position[1], l.position[2]);
  return out;
}

// Steps 1 and 3-8 for the query features `qf` (of `image`, or of its bird's-eye view `bev`),
// searching with `checks`; fills `r` (its timings are added to) except the extraction fields.
Status Localizer::Impl::MatchScoreAndPose(const features::ImageFeatures& qf, int checks,
                                          const CameraIntrinsics& camera,
                                          const CameraIntrinsics& pnp_camera,
                                          const std::optional<BirdsEyeView>& bev,
                                          const PriorRegion* prior, LocalizationResult* out) const {
  const Impl& m = *this;
  const LocalizerOptions& o = m.options;
  LocalizationResult& r = *out;
  // Steps 1 and 3: tiles, nearest neighbours, ratio test. Each tile gives its k = 2 nearest
  // landmarks per query; the lists are merged over all searched tiles (a landmark in several
  // overlapping tiles counts once) and the ratio test compares the two nearest distinct landmarks
  // of the whole search, so a query whose best and second-best landmarks sit in different tiles
  // is as ambiguous as when they share one.
  auto t0 = std::chrono::steady_clock::now();
  const featuredb::TileGrid& grid = m.reader.tile_grid();
  const int k_per_tile = o.matcher.ratio_test ? 2 : 1;
  std::vector<std::vector<TileCandidate>> cands(qf.keypoints.size());
  {
    for (size_t t = 0; t < m.num_tiles; ++t) {
      if (prior != nullptr && grid.num_cols > 0) {
        auto view = m.reader.Tile(t);
        if (!view.ok()) return view.status();
        const double x0 = grid.origin_x_m + view->col * grid.tile_size_x_m;
        const double y0 = grid.origin_y_m + view->row * grid.tile_size_y_m;
        const double dx = std::max({x0 - prior->x_m, 0.0, prior->x_m - (x0 + grid.tile_size_x_m)});
        const double dy = std::max({y0 - prior->y_m, 0.0, prior->y_m - (y0 + grid.tile_size_y_m)});
        if (std::hypot(dx, dy) > prior->radius_m) continue;
      }
      HELIMAP_RETURN_IF_ERROR(m.PrepareTile(t));
      const TileSearch& ts = m.tiles[t].search;
      if (!ts.matcher && !ts.pq) continue;
      ++r.num_tiles_searched;
      if (ts.used_prebuilt_index || ts.pq) ++r.num_tiles_prebuilt_index;
      if (ts.codec) ++r.num_tiles_compressed;
      HELIMAP_RETURN_IF_ERROR(m.SearchTile(ts, qf.descriptors, k_per_tile, checks, &cands));
    }
  }
  std::vector<std::pair<float, uint32_t>> best(qf.keypoints.size(), {INFINITY, 0});
  for (const cv::DMatch& d : MergeAndFilter(&cands, o.matcher)) {
    best[d.queryIdx] = {d.distance, static_cast<uint32_t>(d.trainIdx)};
  }
  // Step 4: expand matched landmarks to their observations in map images.
  std::vector<Correspondence> corr;
  std::vector<int> matched_queries;
  std::map<size_t, featuredb::ImageView> views;
  for (size_t q = 0; q < best.size(); ++q) {
    if (!std::isfinite(best[q].first)) continue;
    matched_queries.push_back(static_cast<int>(q));
    r.matches.push_back({qf.keypoints[q].pt, best[q].second, best[q].first});
    const uint32_t li = best[q].second;
    HELIMAP_ASSIGN_OR_RETURN(auto track, m.reader.LandmarkTrack(li));
    for (const featuredb::TrackElement& te : track) {
      const auto it = m.image_by_id.find(te.image_id);
      if (it == m.image_by_id.end()) continue;
      auto vit = views.find(it->second);
      if (vit == views.end()) {
        HELIMAP_ASSIGN_OR_RETURN(featuredb::ImageView v,
                                 m.reader.Image(m.images[it->second].index));
        vit = views.emplace(it->second, v).first;
      }
      if (te.keypoint_index >= vit->second.keypoints.size()) continue;
      const featuredb::Keypoint& kp = vit->second.keypoints[te.keypoint_index];
      Correspondence c;
      c.query_px = qf.keypoints[q].pt;
      c.map_px = cv::Point2f(kp.x - 0.5f, kp.y - 0.5f);  // File -> in-memory pixel convention.
      c.map_image_id = te.image_id;
      c.landmark_id = li;
      c.query_index = static_cast<int>(q);
      corr.push_back(c);
    }
  }
  r.num_matches = static_cast<int>(matched_queries.size());
  r.timings.match_ms += MsSince(t0);

  // Steps 5-7.
  t0 = std::chrono::steady_clock::now();
  ImageSimilarityScorer::Options so = o.similarity;
  if (bev) so.model = ImageSimilarityScorer::TransformModel::kAffine;
  const SimilarityResult sim = ImageSimilarityScorer(so).Score(corr);
  // The query pixel of the look point, to carry through each image's transform.
  const Eigen::Vector2d look = LookPointInBody(camera, o.mount, o.look_max_range_m);
  const auto query_pixel_of_ground = [&](double x, double y) {
    if (bev) return bev->PixelOfGround(x, y);
    const cv::Vec3d p = ImageFromGround(camera, o.mount) * cv::Vec3d(x, y, 1.0);
    return cv::Point2d(p[0] / p[2], p[1] / p[2]);
  };
  const cv::Point2d look_px = query_pixel_of_ground(look.x(), look.y());
  const cv::Point2d ahead_px = query_pixel_of_ground(look.x() + o.heading_baseline_m, look.y());
  for (const ImageScore& s : sim.images) {
    if (s.weak || static_cast<int>(r.candidates.size()) >= o.max_candidates) continue;
    const MapImageInfo& info = m.images[m.image_by_id.at(s.map_image_id)];
    CandidateLocation c;
    c.image_id = s.map_image_id;
    c.image_name = info.name;
    c.probability = s.probability;
    c.num_inliers = s.num_inliers;
    c.hausdorff_avg_px = s.hausdorff_avg_px;
    c.camera_center_m = info.cam_from_map.Inverse().translation;
    const double gz = m.GroundZ(c.camera_center_m.x(), c.camera_center_m.y());
    if (!RayToGround(info.camera, info.cam_from_map, {info.camera.cx, info.camera.cy}, gz,
                     &c.footprint_center_m)) {
      c.footprint_center_m = c.camera_center_m.head<2>();
    }
    c.observed_look_point_m = c.footprint_center_m;
    const cv::Matx33d map_from_query = s.query_from_map.inv();
    const cv::Vec3d mp = map_from_query * cv::Vec3d(look_px.x, look_px.y, 1.0);
    Eigen::Vector2d g;
    if (std::abs(mp[2]) > 1e-12 &&
        RayToGround(info.camera, info.cam_from_map, {mp[0] / mp[2], mp[1] / mp[2]}, gz, &g)) {
      c.observed_look_point_m = g;
      // The heading: where the query's forward axis lies in the map.
      const cv::Vec3d ap = map_from_query * cv::Vec3d(ahead_px.x, ahead_px.y, 1.0);
      Eigen::Vector2d g_ahead;
      if (std::abs(ap[2]) > 1e-12 &&
          RayToGround(info.camera, info.cam_from_map, {ap[0] / ap[2], ap[1] / ap[2]}, gz,
                      &g_ahead) &&
          (g_ahead - g).norm() > 1e-6) {
        c.has_heading = true;
        c.observed_heading_rad = std::atan2(g_ahead.y() - g.y(), g_ahead.x() - g.x());
      }
    }
    r.candidates.push_back(c);
  }
  r.localized = sim.localized();
  if (!r.localized) {
    r.message = corr.empty() ? "no query feature matched a landmark"
                             : "no map image passed weak-match rejection (" +
                                   std::to_string(sim.images.size()) + " candidates)";
  }
  r.timings.score_ms += MsSince(t0);

  // Step 8.
  t0 = std::chrono::steady_clock::now();
  // PnP runs on the matches that survived some strong image's RANSAC: the 2-D check has already
  // removed most of the wrong data associations that repetitive terrain produces.
  std::vector<int> pnp_queries;
  {
    std::vector<char> keep(qf.keypoints.size(), 0);
    for (const ImageScore& s : sim.images) {
      if (s.weak) continue;
      for (int i : s.inlier_indices) keep[corr[i].query_index] = 1;
    }
    for (int q : matched_queries) {
      if (keep[q]) pnp_queries.push_back(q);
    }
  }
  if (o.estimate_pose && static_cast<int>(pnp_queries.size()) >= o.pnp.min_inliers) {
    std::vector<Eigen::Vector3d> pts;
    std::vector<cv::Point2f> px;
    for (int q : pnp_queries) {
      const auto& l = m.landmarks[best[q].second];
      pts.emplace_back(l.position[0], l.position[1], l.position[2]);
      cv::Point2f p = qf.keypoints[q].pt;
      if (bev) {
        const cv::Vec3d ip = bev->image_from_bev * cv::Vec3d(p.x, p.y, 1.0);
        p = cv::Point2f(static_cast<float>(ip[0] / ip[2]), static_cast<float>(ip[1] / ip[2]));
      }
      px.push_back(p);
    }
    HELIMAP_ASSIGN_OR_RETURN(PnpResult pnp, EstimatePosePnp(pts, px, pnp_camera, o.pnp));
    r.pnp_points_m = std::move(pts);
    r.pnp_pixels = std::move(px);
    if (!pnp.success) {
      HLOG(DEBUG) << "no PnP pose: " << pnp.message;
    }
    if (pnp.success) {
      Pose2 pose;
      RoverPoseWithCovariance(pnp.cam_from_world, pnp.covariance, o.mount, &pose,
                              &r.rover_pose_covariance);
      r.rover_pose = pose;
      r.pnp = std::move(pnp);
    }
  }
  // The ratio-free ground-plane fallback, when PnP gave nothing.
  if (o.ground_ransac.enabled && bev && !r.rover_pose) {
    std::vector<Eigen::Vector2d> body, world;
    std::vector<int> owner;
    for (size_t q = 0; q < cands.size(); ++q) {
      const cv::Point2f p = qf.keypoints[q].pt;
      const Eigen::Vector2d g = bev->GroundOfPixel(p.x, p.y);
      for (const TileCandidate& c : cands[q]) {
        const auto& l = m.landmarks[c.landmark];
        body.push_back(g);
        world.emplace_back(l.position[0], l.position[1]);
        owner.push_back(static_cast<int>(q));
      }
    }
    Rigid2 pose;
    const int inliers = GroundRansac(body, world, owner, o.ground_ransac, &pose);
    if (inliers > 0) {
      r.ground_ransac_inliers = inliers;
      r.rover_pose = Pose2{pose.t.x(), pose.t.y(), WrapAngle(pose.theta)};
      // About inlier_m / sqrt(n) in position and inlier_m / (sqrt(n) * 1 m) in heading.
      const double sp = o.ground_ransac.inlier_m / std::sqrt(static_cast<double>(inliers));
      r.rover_pose_covariance = Eigen::Vector3d(sp * sp, sp * sp, sp * sp).asDiagonal();
    }
  }
  r.timings.pnp_ms += MsSince(t0);
  return Status::Ok();
}

Expected<LocalizationResult> Localizer::LocalizeImage(const cv::Mat& image,
                                                      const CameraIntrinsics& camera,
                                                      const PriorRegion* prior) const {
  const auto t_start = std::chrono::steady_clock::now();
  const Impl& m = *impl_;
  const LocalizerOptions& o = m.options;
  if (image.empty()) return Status::InvalidArgument("LocalizeImage: empty image");
  HELIMAP_RETURN_IF_ERROR(camera.Check());
  if (image.cols != camera.width || image.rows != camera.height) {
    return Status::InvalidArgument(
        "LocalizeImage: image is " + std::to_string(image.cols) + "x" + std::to_string(image.rows) +
        " but the camera is " + std::to_string(camera.width) + "x" + std::to_string(camera.height));
  }
  LocalizationResult result;

  // Step 2: the query features, on the bird's-eye view when asked. `to_image` maps a query pixel
  // back to an (undistorted, then) rover image pixel for PnP.
  cv::Mat query = image;
  CameraIntrinsics pnp_camera = camera;
  std::optional<BirdsEyeView> bev;
  if (o.birds_eye) {
    HELIMAP_ASSIGN_OR_RETURN(BirdsEyeView v, BirdsEyeFor(camera));
    HELIMAP_ASSIGN_OR_RETURN(query, WarpToBirdsEye(image, camera, v));
    pnp_camera.distortion = {0, 0, 0, 0};
    bev = v;
  }
  auto t0 = std::chrono::steady_clock::now();
  HELIMAP_ASSIGN_OR_RETURN(query, ApplyQueryContrast(query, o.query));
  HELIMAP_ASSIGN_OR_RETURN(features::ImageFeatures qf, m.extractor->Extract(query));
  result.timings.extract_ms = MsSince(t0);
  result.num_query_features = static_cast<int>(qf.keypoints.size());
  if (qf.keypoints.empty()) {
    result.message = "no features in the query image";
    result.timings.total_ms = MsSince(t_start);
    return result;
  }
  const auto run = [&](const features::ImageFeatures& f, int checks, LocalizationResult* r) {
    return m.MatchScoreAndPose(f, checks, camera, pnp_camera, bev, prior, r);
  };
  // The fast first pass (FastPassOptions): the strongest points with a lighter search, kept when
  // its pose is unambiguous; otherwise the full search below.
  const FastPassOptions& fp = o.fast_pass;
  if (fp.enabled && o.estimate_pose && static_cast<int>(qf.keypoints.size()) > fp.max_features) {
    LocalizationResult fast = result;
    HELIMAP_RETURN_IF_ERROR(run(StrongestFeatures(qf, fp.max_features), fp.checks, &fast));
    if (fast.pnp && fast.pnp->num_inliers >= fp.accept_pnp_inliers) {
      fast.fast_pass = true;
      fast.timings.total_ms = MsSince(t_start);
      return fast;
    }
    // Keep the first pass's cost in the timings of the full one.
    result.timings.match_ms = fast.timings.match_ms;
    result.timings.score_ms = fast.timings.score_ms;
    result.timings.pnp_ms = fast.timings.pnp_ms;
  }
  HELIMAP_RETURN_IF_ERROR(run(qf, o.matcher.checks, &result));
  result.timings.total_ms = MsSince(t_start);
  return result;
}

LikelihoodFunction MakeLikelihood(const LocalizationResult& result,
                                  const Eigen::Vector2d& look_point_in_body,
                                  const ObservationModelOptions& options) {
  struct Term {
    double x, y, p;
    bool has_heading;
    double heading;
  };
  std::vector<Term> terms;
  const bool use_heading = options.heading_sigma_rad > 0.0;
  for (const CandidateLocation& c : result.candidates) {
    terms.push_back({c.observed_look_point_m.x(), c.observed_look_point_m.y(), c.probability,
                     use_heading && c.has_heading, c.observed_heading_rad});
  }
  const double inv_h2 =
      use_heading ? 1.0 / (options.heading_sigma_rad * options.heading_sigma_rad) : 0.0;
  const double inv2s2 = 0.5 / (options.sigma_m * options.sigma_m);
  const double floor = options.floor;
  const double lx = look_point_in_body.x(), ly = look_point_in_body.y();
  const bool has_pnp = result.rover_pose.has_value() && options.pnp_weight > 0.0 &&
                       options.pose_fusion == PoseFusion::kLikelihoodTerm;
  Pose2 pnp_pose;
  Eigen::Matrix3d info = Eigen::Matrix3d::Zero();
  if (has_pnp) {
    pnp_pose = *result.rover_pose;
    Eigen::Matrix3d cov = result.rover_pose_covariance;
    cov(0, 0) += options.pnp_min_sigma_m * options.pnp_min_sigma_m;
    cov(1, 1) += options.pnp_min_sigma_m * options.pnp_min_sigma_m;
    cov(2, 2) += options.pnp_min_sigma_rad * options.pnp_min_sigma_rad;
    info = cov.inverse();
  }
  const double pnp_weight = options.pnp_weight;
  return [=](const Pose2& x) {
    const double c = std::cos(x.heading_rad), s = std::sin(x.heading_rad);
    const double ax = x.x_m + c * lx - s * ly;
    const double ay = x.y_m + s * lx + c * ly;
    double l = floor;
    for (const Term& t : terms) {
      const double d2 = (ax - t.x) * (ax - t.x) + (ay - t.y) * (ay - t.y);
      double e = -d2 * inv2s2;
      if (t.has_heading) e += (std::cos(x.heading_rad - t.heading) - 1.0) * inv_h2;
      l += t.p * std::exp(e);
    }
    if (has_pnp) {
      const Eigen::Vector3d d(x.x_m - pnp_pose.x_m, x.y_m - pnp_pose.y_m,
                              WrapAngle(x.heading_rad - pnp_pose.heading_rad));
      l += pnp_weight * std::exp(-0.5 * d.dot(info * d));
    }
    return l;
  };
}

std::optional<PoseMeasurement> MakePoseMeasurement(const LocalizationResult& result,
                                                   const ObservationModelOptions& options) {
  if (!result.rover_pose || options.pose_fusion != PoseFusion::kMeasurement) return std::nullopt;
  PoseMeasurement m;
  m.pose = *result.rover_pose;
  m.covariance = result.rover_pose_covariance;
  const double sm2 = options.pose_min_sigma_m * options.pose_min_sigma_m;
  m.covariance(0, 0) += sm2;
  m.covariance(1, 1) += sm2;
  m.covariance(2, 2) += options.pose_min_sigma_rad * options.pose_min_sigma_rad;
  m.covariance = 0.5 * (m.covariance + m.covariance.transpose()).eval();
  if (!m.covariance.allFinite()) return std::nullopt;
  return m;
}

std::vector<PoseHypothesis> MakeHypotheses(const LocalizationResult& result,
                                           const Eigen::Vector2d& look_point_in_body,
                                           const ObservationModelOptions& options,
                                           bool include_pose) {
  std::vector<PoseHypothesis> out;
  int offered = 0;
  for (const CandidateLocation& c : result.candidates) {
    if (offered >= options.max_candidate_hypotheses) break;
    if (!c.has_heading) continue;
    ++offered;
    PoseHypothesis h;
    const double ch = std::cos(c.observed_heading_rad), sh = std::sin(c.observed_heading_rad);
    h.mean.heading_rad = c.observed_heading_rad;
    h.mean.x_m =
        c.observed_look_point_m.x() - (ch * look_point_in_body.x() - sh * look_point_in_body.y());
    h.mean.y_m =
        c.observed_look_point_m.y() - (sh * look_point_in_body.x() + ch * look_point_in_body.y());
    const double sr = options.heading_sigma_rad > 0.0 ? options.heading_sigma_rad : 0.5;
    // The look point is known to sigma_m; the heading error moves the rover by range * dtheta.
    const double sp2 =
        options.sigma_m * options.sigma_m + look_point_in_body.squaredNorm() * sr * sr;
    h.covariance = Eigen::Vector3d(sp2, sp2, sr * sr).asDiagonal();
    h.weight = options.candidate_hypothesis_weight * std::max(c.probability, 1e-3);
    out.push_back(h);
  }
  if (result.rover_pose && include_pose) {
    PoseHypothesis h;
    h.mean = *result.rover_pose;
    h.covariance = result.rover_pose_covariance;
    h.covariance(0, 0) += options.pnp_min_sigma_m * options.pnp_min_sigma_m;
    h.covariance(1, 1) += options.pnp_min_sigma_m * options.pnp_min_sigma_m;
    h.covariance(2, 2) += options.pnp_min_sigma_rad * options.pnp_min_sigma_rad;
    out.push_back(h);
  }
  return out;
}

}  // namespace localizer
}  // namespace helimap
