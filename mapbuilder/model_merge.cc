#include "mapbuilder/model_merge.h"

#include <Eigen/Geometry>
#include <algorithm>
#include <map>
#include <optional>
#include <set>

namespace helimap {
namespace mapbuilder {

namespace {

Eigen::Vector3d Centre(const colmap::Image& im) {
  const auto c = colmap::ImageCentre(im);
  return {c[0], c[1], c[2]};
}

}  // namespace

Expected<geo::Sim3RobustResult> FitModelToGps(const colmap::Reconstruction& model,
                                              const GpsLookup& gps_enu,
                                              const geo::Sim3RobustOptions& options,
                                              int min_gps_images) {
  std::vector<Eigen::Vector3d> centres, targets, axes, points;
  for (const auto& [id, im] : model.images) {
    const auto r = colmap::RotationMatrixFromQuaternion(im.qvec);
    axes.push_back(Eigen::Vector3d(r[6], r[7], r[8]));  // Third row of R: optical axis in world.
    if (auto g = gps_enu(id)) {
      centres.push_back(Centre(im));
      targets.push_back(*g);
    }
  }
  if (static_cast<int>(centres.size()) < min_gps_images) {
    return Status::FailedPrecondition(
        std::to_string(centres.size()) + " of " + std::to_string(model.images.size()) +
        " images with GPS (need " + std::to_string(min_gps_images) + ")");
  }
  for (const auto& [pid, p] : model.points3d) points.push_back({p.xyz[0], p.xyz[1], p.xyz[2]});
  const Eigen::Vector3d up = geo::EstimateUpDirection(axes, points);
  return geo::EstimateSim3Robust(centres, targets, options,
                                 options.vertical_weight < 1.0 ? &up : nullptr);
}

void TransformReconstruction(const geo::Sim3& t, colmap::Reconstruction* model) {
  for (auto& [id, im] : model->images) {
    Eigen::Quaterniond q(im.qvec[0], im.qvec[1], im.qvec[2], im.qvec[3]);
    Eigen::Vector3d tv(im.tvec[0], im.tvec[1], im.tvec[2]);
    t.TransformPose(&q, &tv);
    im.qvec = {q.w(), q.x(), q.y(), q.z()};
    im.tvec = {tv.x(), tv.y(), tv.z()};
  }
  for (auto& [pid, p] : model->points3d) {
    const Eigen::Vector3d x = t.Apply({p.xyz[0], p.xyz[1], p.xyz[2]});
    p.xyz = {x.x(), x.y(), x.z()};
  }
}

namespace {

// Adds `placed` (already in the united frame) to `out`: images not yet there, their landmarks
// renumbered from *next_point, tracks restricted to the images taken.
void Unite(colmap::Reconstruction placed, colmap::Reconstruction* out, int64_t* next_point) {
  for (const auto& [cid, c] : placed.cameras) out->cameras.emplace(cid, c);
  std::map<int64_t, int64_t> new_id;
  std::set<uint32_t> taken;  // Images merged from this model.
  for (auto& [id, im] : placed.images) {
    if (out->images.count(id)) continue;
    taken.insert(id);
    for (auto& p2 : im.points2d) {
      if (!p2.has_point3d()) continue;
      auto it = new_id.find(p2.point3d_id);
      if (it == new_id.end()) it = new_id.emplace(p2.point3d_id, (*next_point)++).first;
      p2.point3d_id = it->second;
    }
    out->images.emplace(id, std::move(im));
  }
  for (auto& [pid, p] : placed.points3d) {
    auto it = new_id.find(pid);
    if (it == new_id.end()) continue;
    colmap::Point3D q = std::move(p);
    q.point3d_id = it->second;
    std::vector<colmap::TrackElement> track;
    for (const auto& te : q.track) {
      if (taken.count(te.image_id)) track.push_back(te);
    }
    q.track = std::move(track);
    if (q.track.size() < 2) continue;  // Left with one observation: no longer a landmark.
    out->points3d.emplace(q.point3d_id, std::move(q));
  }
}

// Observations whose landmark was dropped point nowhere.
void DropDanglingObservations(colmap::Reconstruction* r) {
  for (auto& [id, im] : r->images) {
    for (auto& p2 : im.points2d) {
      if (p2.has_point3d() && !r->points3d.count(p2.point3d_id)) {
        p2.point3d_id = colmap::kInvalidPoint3DId;
      }
    }
  }
}

double MedianCameraSpacing(const colmap::Reconstruction& a) {
  std::vector<Eigen::Vector3d> c;
  for (const auto& [id, im] : a.images) c.push_back(Centre(im));
  std::vector<double> nearest;
  for (size_t i = 0; i < c.size(); ++i) {
    double best = 1e300;
    for (size_t j = 0; j < c.size(); ++j) {
      if (i != j) best = std::min(best, (c[i] - c[j]).norm());
    }
    if (best < 1e300) nearest.push_back(best);
  }
  if (nearest.empty()) return 1.0;
  std::nth_element(nearest.begin(), nearest.begin() + static_cast<long>(nearest.size() / 2),
                   nearest.end());
  return nearest[nearest.size() / 2];
}

}  // namespace

Expected<BridgeCorrespondences> FindBridges(const colmap::Database& db,
                                            const colmap::Reconstruction& a,
                                            const colmap::Reconstruction& b) {
  HELIMAP_ASSIGN_OR_RETURN(const auto verified, db.ReadVerifiedPairs());
  std::map<std::pair<int64_t, int64_t>, int> votes;
  for (const auto& p : verified) {
    uint32_t ia = p.image_id1, ib = p.image_id2;
    if (!a.images.count(ia) || !b.images.count(ib)) std::swap(ia, ib);
    if (!a.images.count(ia) || !b.images.count(ib)) continue;
    HELIMAP_ASSIGN_OR_RETURN(const colmap::TwoViewGeometry g, db.ReadTwoViewGeometry(ia, ib));
    const auto& pa = a.images.at(ia).points2d;
    const auto& pb = b.images.at(ib).points2d;
    for (const auto& m : g.inlier_matches) {
      if (m.point2d_idx1 >= pa.size() || m.point2d_idx2 >= pb.size()) continue;
      const int64_t la = pa[m.point2d_idx1].point3d_id, lb = pb[m.point2d_idx2].point3d_id;
      if (la >= 0 && lb >= 0 && a.points3d.count(la) && b.points3d.count(lb)) ++votes[{la, lb}];
    }
  }
  BridgeCorrespondences out;
  for (const auto& [ab, n] : votes) {
    const auto& xa = a.points3d.at(ab.first).xyz;
    const auto& xb = b.points3d.at(ab.second).xyz;
    out.in_a.push_back({xa[0], xa[1], xa[2]});
    out.in_b.push_back({xb[0], xb[1], xb[2]});
    out.votes.push_back(n);
  }
  return out;
}

Expected<geo::Sim3RobustResult> AlignByBridges(const BridgeCorrespondences& bridges,
                                               const colmap::Reconstruction& a,
                                               double inlier_fraction, int min_inliers) {
  if (static_cast<int>(bridges.in_a.size()) < min_inliers) {
    return Status::FailedPrecondition(std::to_string(bridges.in_a.size()) +
                                      " landmarks matched across (need " +
                                      std::to_string(min_inliers) + ")");
  }
  geo::Sim3RobustOptions o;
  o.inlier_threshold_m = inlier_fraction * MedianCameraSpacing(a);
  o.huber_scale_m = 0.5 * o.inlier_threshold_m;
  HELIMAP_ASSIGN_OR_RETURN(geo::Sim3RobustResult fit,
                           geo::EstimateSim3Robust(bridges.in_b, bridges.in_a, o));
  if (fit.num_inliers < min_inliers) {
    return Status::FailedPrecondition(
        std::to_string(fit.num_inliers) + " of " + std::to_string(bridges.in_a.size()) +
        " matched landmarks agree (need " + std::to_string(min_inliers) + ")");
  }
  return fit;
}

Expected<MergedModels> MergeModels(const std::vector<colmap::Reconstruction>& models,
                                   const GpsLookup& gps_enu, const colmap::Database* db,
                                   const MergeOptions& options) {
  MergedModels out;
  int64_t next_point = 1;
  bool reference_in_enu = false;
  for (size_t m = 0; m < models.size(); ++m) {
    ModelPlacement pl;
    pl.model = static_cast<int>(m);
    pl.num_images = static_cast<long long>(models[m].images.size());
    for (const auto& [id, im] : models[m].images) pl.num_gps += gps_enu(id) ? 1 : 0;
    auto gps = FitModelToGps(models[m], gps_enu, options.gps, options.min_gps_images);
    std::optional<geo::Sim3> united_from_model;
    std::string why;
    if (m == 0) {
      // The reference: ENU when its GPS places it, else its own frame.
      united_from_model = gps.ok() ? gps->dst_from_src : geo::Sim3();
      reference_in_enu = gps.ok();
      pl.placed_by = "reference";
      if (gps.ok()) pl.gps_rms_m = gps->rms_inliers_m;
    } else {
      if (db) {
        auto bridges = FindBridges(*db, out.merged, models[m]);
        if (!bridges.ok()) return bridges.status();
        auto fit = AlignByBridges(*bridges, out.merged, options.bridge_inlier_fraction,
                                  options.min_bridges);
        if (fit.ok()) {
          united_from_model = fit->dst_from_src;
          pl.placed_by = "bridges";
          pl.num_bridges = fit->num_inliers;
        } else {
          why = "bridges: " + fit.status().message();
        }
      }
      if (!united_from_model && gps.ok() && reference_in_enu) {
        united_from_model = gps->dst_from_src;
        pl.placed_by = "gps";
        pl.gps_rms_m = gps->rms_inliers_m;
      } else if (!united_from_model) {
        why += std::string(why.empty() ? "" : "; ") + "GPS: " +
               (gps.ok() ? std::string("the reference model has no GPS frame")
                         : gps.status().message());
      }
    }
    if (!united_from_model) {
      pl.reason = "not placed (" + why + ")";
      out.placements.push_back(pl);
      continue;
    }
    pl.placed = true;
    out.placements.push_back(pl);
    ++out.num_placed;
    colmap::Reconstruction placed = models[m];
    TransformReconstruction(*united_from_model, &placed);
    Unite(std::move(placed), &out.merged, &next_point);
  }
  DropDanglingObservations(&out.merged);
  return out;
}

Expected<MergedModels> MergeModelsInGpsFrame(const std::vector<colmap::Reconstruction>& models,
                                             const GpsLookup& gps_enu,
                                             const geo::Sim3RobustOptions& options,
                                             int min_gps_images) {
  MergeOptions o;
  o.gps = options;
  o.min_gps_images = min_gps_images;
  if (models.empty()) return Status::FailedPrecondition("no model to merge");
  auto first = FitModelToGps(models[0], gps_enu, options, min_gps_images);
  if (!first.ok()) {
    return Status::FailedPrecondition("the reference model cannot be placed by its GPS: " +
                                      first.status().message());
  }
  return MergeModels(models, gps_enu, nullptr, o);
}

}  // namespace mapbuilder
}  // namespace helimap
