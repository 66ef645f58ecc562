#include "mapbuilder/model_merge.h"

#include <Eigen/Geometry>
#include <map>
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

Expected<MergedModels> MergeModelsInGpsFrame(const std::vector<colmap::Reconstruction>& models,
                                             const GpsLookup& gps_enu,
                                             const geo::Sim3RobustOptions& options,
                                             int min_gps_images) {
  MergedModels out;
  int64_t next_point = 1;
  for (size_t m = 0; m < models.size(); ++m) {
    ModelPlacement pl;
    pl.model = static_cast<int>(m);
    pl.num_images = static_cast<long long>(models[m].images.size());
    for (const auto& [id, im] : models[m].images) pl.num_gps += gps_enu(id) ? 1 : 0;
    auto fit = FitModelToGps(models[m], gps_enu, options, min_gps_images);
    if (!fit.ok()) {
      pl.reason = "not placed: " + fit.status().message();
      out.placements.push_back(pl);
      continue;
    }
    pl.placed = true;
    pl.gps_rms_m = fit->rms_inliers_m;
    out.placements.push_back(pl);
    ++out.num_placed;
    colmap::Reconstruction placed = models[m];
    TransformReconstruction(fit->dst_from_src, &placed);
    for (const auto& [cid, c] : placed.cameras) out.merged.cameras.emplace(cid, c);
    // Landmarks renumbered; observations of images already merged are dropped with the image.
    std::map<int64_t, int64_t> new_id;
    std::set<uint32_t> taken;  // Images merged from this model.
    for (auto& [id, im] : placed.images) {
      if (out.merged.images.count(id)) continue;
      taken.insert(id);
      for (auto& p2 : im.points2d) {
        if (!p2.has_point3d()) continue;
        auto it = new_id.find(p2.point3d_id);
        if (it == new_id.end()) it = new_id.emplace(p2.point3d_id, next_point++).first;
        p2.point3d_id = it->second;
      }
      out.merged.images.emplace(id, std::move(im));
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
      out.merged.points3d.emplace(q.point3d_id, std::move(q));
    }
  }
  // Observations whose landmark was dropped point nowhere.
  for (auto& [id, im] : out.merged.images) {
    for (auto& p2 : im.points2d) {
      if (p2.has_point3d() && !out.merged.points3d.count(p2.point3d_id)) {
        p2.point3d_id = colmap::kInvalidPoint3DId;
      }
    }
  }
  if (out.num_placed == 0) {
    return Status::FailedPrecondition("no model could be placed by its GPS");
  }
  return out;
}

}  // namespace mapbuilder
}  // namespace helimap
