#include <nlohmann/json.hpp>

#include "base/file_util.h"
#include "base/logging.h"
#include "colmap_io/model.h"
#include "mapbuilder/stages.h"

namespace helimap {
namespace mapbuilder {
using nlohmann::json;

std::optional<Eigen::Vector3d> GeoFrame::OfImageId(uint32_t id,
                                                   const std::vector<int>& used) const {
  if (id < 1 || id > used.size()) return std::nullopt;
  return gps_enu[static_cast<size_t>(used[id - 1])];
}

Expected<GeoFrame> MakeGeoFrame(const BuildOptions& options, const InputSet& input,
                                const FeaturesOutput& features) {
  GeoFrame frame;
  std::optional<geo::Geodetic> origin = options.enu_origin;
  if (!origin) {
    for (int i : features.used) {
      const auto& g = input.images[static_cast<size_t>(i)].gps;
      if (g) {
        origin = geo::Geodetic{g->lat_deg, g->lon_deg, g->has_alt ? g->alt_m : 0.0};
        break;
      }
    }
  }
  if (origin) {
    HELIMAP_ASSIGN_OR_RETURN(geo::EnuConverter c,
                             geo::EnuConverter::Create(options.ellipsoid, *origin));
    frame.enu = c;
  }
  for (const auto& item : input.images) {
    const auto& g = item.gps;
    if (!g || !frame.enu) {
      frame.gps_enu.emplace_back();
      continue;
    }
    frame.gps_enu.emplace_back(frame.enu->ToEnu(
        {g->lat_deg, g->lon_deg, g->has_alt ? g->alt_m : frame.enu->origin().alt_m}));
  }
  return frame;
}

json GeoFrameKeyJson(const BuildOptions& o) {
  json origin = nullptr;
  if (o.enu_origin) {
    origin = {{"lat_deg", o.enu_origin->lat_deg},
              {"lon_deg", o.enu_origin->lon_deg},
              {"alt_m", o.enu_origin->alt_m}};
  }
  return {
      {"ellipsoid", {{"name", o.ellipsoid.name}, {"a_m", o.ellipsoid.a_m}, {"f", o.ellipsoid.f}}},
      {"enu_origin", origin}};
}

json Sim3OptionsJson(const geo::Sim3RobustOptions& g) {
  return {{"inlier_threshold_m", g.inlier_threshold_m},
          {"max_iterations", g.max_iterations},
          {"confidence", g.confidence},
          {"huber_scale_m", g.huber_scale_m},
          {"refine", g.refine},
          {"vertical_weight", g.vertical_weight},
          {"seed", g.seed}};
}

json GeorefKeyJson(const BuildOptions& o) {
  return {{"frame", GeoFrameKeyJson(o)},
          {"georef", Sim3OptionsJson(o.georef)},
          {"scale_hint",
           {{"kind", static_cast<int>(o.scale_hint.kind)}, {"value_m", o.scale_hint.value_m}}},
          {"min_gps_images", o.min_gps_images}};
}

namespace {

// The map-from-model similarity of `rec` (GPS similarity, else gravity alignment and the scale
// hint) and the figures of the georef marker.
Expected<geo::Sim3> Align(const BuildOptions& options, const FeaturesOutput& features,
                          const GeoFrame& frame, const colmap::Reconstruction& rec, json* g) {
  std::vector<Eigen::Vector3d> centres, targets, axes, pts;
  std::vector<uint32_t> gps_image_ids;
  for (const auto& [id, im] : rec.images) {
    const auto c = colmap::ImageCentre(im);
    const Eigen::Vector3d centre(c[0], c[1], c[2]);
    const auto r = colmap::RotationMatrixFromQuaternion(im.qvec);
    axes.push_back(Eigen::Vector3d(r[6], r[7], r[8]));  // Third row of R: optical axis in world.
    if (auto gps = frame.OfImageId(id, features.used)) {
      centres.push_back(centre);
      targets.push_back(*gps);
      gps_image_ids.push_back(id);
    }
  }
  for (const auto& [pid, p] : rec.points3d) pts.push_back({p.xyz[0], p.xyz[1], p.xyz[2]});
  geo::Sim3 t;
  if (frame.enu && static_cast<int>(centres.size()) >= options.min_gps_images) {
    const Eigen::Vector3d up = geo::EstimateUpDirection(axes, pts);
    auto fit = geo::EstimateSim3Robust(centres, targets, options.georef,
                                       options.georef.vertical_weight < 1.0 ? &up : nullptr);
    if (fit.ok()) {
      t = fit->dst_from_src;
      (*g)["method"] = "gps-sim3";
      (*g)["rms_inliers_m"] = fit->rms_inliers_m;
      (*g)["rms_all_m"] = fit->rms_all_m;
      (*g)["rms_horizontal_m"] = fit->rms_horizontal_m;
      (*g)["rms_vertical_m"] = fit->rms_vertical_m;
      (*g)["num_inliers"] = fit->num_inliers;
      json res = json::object();
      for (size_t k = 0; k < gps_image_ids.size(); ++k) {
        res[std::to_string(gps_image_ids[k])] = fit->residuals_m[k];
      }
      (*g)["residuals_m"] = res;
      HLOG(INFO) << "georef: GPS similarity over " << centres.size() << " images, "
                 << fit->num_inliers << " inliers, RMS " << fit->rms_inliers_m << " m";
    } else {
      HLOG(WARNING) << "georef: GPS similarity failed (" << fit.status().message()
                    << "); falling back to gravity alignment";
    }
  }
  if (!g->contains("method")) {
    std::vector<Eigen::Vector3d> all;
    for (const auto& [id, im] : rec.images) {
      const auto c = colmap::ImageCentre(im);
      all.push_back({c[0], c[1], c[2]});
    }
    HELIMAP_ASSIGN_OR_RETURN(t, geo::GravityAlignAndScale(all, axes, pts, options.scale_hint));
    std::string method = "gravity";
    if (options.scale_hint.kind == geo::MetricScaleHint::Kind::kFlyingHeight) {
      method += "+flying-height";
    } else if (options.scale_hint.kind == geo::MetricScaleHint::Kind::kBaseline) {
      method += "+baseline";
    }
    (*g)["method"] = method;
  }
  (*g)["scale"] = t.scale;
  (*g)["q"] = {t.rotation.w(), t.rotation.x(), t.rotation.y(), t.rotation.z()};
  (*g)["t"] = {t.translation.x(), t.translation.y(), t.translation.z()};
  return t;
}

void Transform(const geo::Sim3& t, colmap::Reconstruction* rec) {
  for (auto& [id, im] : rec->images) {
    Eigen::Quaterniond q(im.qvec[0], im.qvec[1], im.qvec[2], im.qvec[3]);
    Eigen::Vector3d tv(im.tvec[0], im.tvec[1], im.tvec[2]);
    t.TransformPose(&q, &tv);
    im.qvec = {q.w(), q.x(), q.y(), q.z()};
    im.tvec = {tv.x(), tv.y(), tv.z()};
  }
  for (auto& [pid, p] : rec->points3d) {
    const Eigen::Vector3d x = t.Apply({p.xyz[0], p.xyz[1], p.xyz[2]});
    p.xyz = {x.x(), x.y(), x.z()};
  }
}

}  // namespace

Expected<GeorefOutput> RunGeorefStage(const BuildOptions& options, const FeaturesOutput& features,
                                      const GeoFrame& frame, const std::string& model_dir,
                                      const std::string& key, StageContext* context) {
  GeorefOutput out;
  out.source_model_dir = model_dir;
  out.model_dir = context->work + "/model_georef";
  json& f = out.figures;
  if (!context->state.Done("georef", key, &f) || !PathExists(out.model_dir + "/images.bin")) {
    const double t0 = Now();
    HELIMAP_ASSIGN_OR_RETURN(colmap::Reconstruction rec, colmap::ReadBinaryModel(model_dir));
    json g;
    HELIMAP_ASSIGN_OR_RETURN(const geo::Sim3 t, Align(options, features, frame, rec, &g));
    Transform(t, &rec);
    HELIMAP_RETURN_IF_ERROR(colmap::WriteBinaryModel(rec, out.model_dir));
    HELIMAP_RETURN_IF_ERROR(context->state.Complete("georef", key, Now() - t0, g));
    f = g;
  }
  out.method = f.at("method");
  out.geo_registered = out.method == "gps-sim3";
  out.rms_inliers_m = f.value("rms_inliers_m", 0.0);
  out.rms_all_m = f.value("rms_all_m", 0.0);
  out.rms_horizontal_m = f.value("rms_horizontal_m", 0.0);
  out.rms_vertical_m = f.value("rms_vertical_m", 0.0);
  out.num_inliers = f.value("num_inliers", 0);
  out.map_from_model.scale = f.at("scale");
  const auto q = f.at("q").get<std::vector<double>>();
  const auto tt = f.at("t").get<std::vector<double>>();
  out.map_from_model.rotation = Eigen::Quaterniond(q[0], q[1], q[2], q[3]);
  out.map_from_model.translation = Eigen::Vector3d(tt[0], tt[1], tt[2]);
  return out;
}

}  // namespace mapbuilder
}  // namespace helimap
