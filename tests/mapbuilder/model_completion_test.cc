// Merging mapper models in the GPS frame and explaining the images left out of a map.
#include "mapbuilder/model_completion.h"

#include <gtest/gtest.h>

#include <Eigen/Geometry>
#include <filesystem>
#include <random>

#include "colmap_io/database.h"
#include "mapbuilder/model_merge.h"
#include "mapbuilder/pipeline.h"

namespace helimap::mapbuilder {
namespace {

// A nadir grid of cameras 10 m over a plane of landmarks, in the true (ENU) frame: image ids
// first_id.., every landmark seen by the cameras within 6 m.
colmap::Reconstruction TrueBlock(uint32_t first_id, int cols, int rows, double x0) {
  colmap::Reconstruction r;
  colmap::Camera cam;
  cam.camera_id = 1;
  cam.model_id = colmap::CameraModelId::kSimplePinhole;
  cam.width = 640;
  cam.height = 480;
  cam.params = {500, 320, 240};
  r.cameras[1] = cam;
  uint32_t id = first_id;
  for (int i = 0; i < cols; ++i) {
    for (int j = 0; j < rows; ++j) {
      colmap::Image im;
      im.image_id = id++;
      im.camera_id = 1;
      im.name = "img" + std::to_string(im.image_id) + ".png";
      // Looking down: cam_from_world rotates world -z onto camera +z (180 deg about x).
      im.qvec = {0.0, 1.0, 0.0, 0.0};
      const Eigen::Vector3d c(x0 + 3.0 * i, 3.0 * j, 10.0);
      const Eigen::Matrix3d R = Eigen::Quaterniond(0, 1, 0, 0).toRotationMatrix();
      const Eigen::Vector3d t = -R * c;
      im.tvec = {t.x(), t.y(), t.z()};
      r.images[im.image_id] = im;
    }
  }
  int64_t pid = 1;
  for (double x = x0 - 2; x < x0 + 3.0 * cols + 2; x += 1.0) {
    for (double y = -2; y < 3.0 * rows + 2; y += 1.0) {
      colmap::Point3D p;
      p.point3d_id = pid;
      p.xyz = {x, y, 0.1 * std::sin(x + y)};
      for (auto& [iid, im] : r.images) {
        const auto c = colmap::ImageCentre(im);
        if (std::hypot(c[0] - x, c[1] - y) > 6.0) continue;
        im.points2d.push_back({100.0, 100.0, pid});
        p.track.push_back({iid, static_cast<uint32_t>(im.points2d.size() - 1)});
      }
      if (p.track.size() >= 2) {
        r.points3d[pid++] = p;
      } else {
        for (const auto& te : p.track)
          r.images[te.image_id].points2d[te.point2d_idx].point3d_id = -1;
      }
    }
  }
  return r;
}

geo::Sim3 SomeSim3(double yaw_rad, double scale, Eigen::Vector3d t) {
  geo::Sim3 s;
  s.scale = scale;
  s.rotation = Eigen::Quaterniond(Eigen::AngleAxisd(yaw_rad, Eigen::Vector3d::UnitZ()) *
                                  Eigen::AngleAxisd(0.05, Eigen::Vector3d::UnitX()));
  s.translation = t;
  return s;
}

TEST(ModelMerge, TwoModelsInTheirOwnFramesLandInTheGpsFrame) {
  const colmap::Reconstruction a_true = TrueBlock(1, 4, 4, 0.0);
  const colmap::Reconstruction b_true = TrueBlock(100, 3, 4, 20.0);
  std::map<uint32_t, Eigen::Vector3d> gps;
  for (const auto* r : {&a_true, &b_true}) {
    for (const auto& [id, im] : r->images) {
      const auto c = colmap::ImageCentre(im);
      gps[id] = {c[0], c[1], c[2]};
    }
  }
  colmap::Reconstruction a = a_true, b = b_true;
  TransformReconstruction(SomeSim3(0.7, 0.3, {5, -2, 1}), &a);
  TransformReconstruction(SomeSim3(-2.0, 2.5, {-40, 7, 3}), &b);
  geo::Sim3RobustOptions o;
  o.inlier_threshold_m = 1.0;
  const GpsLookup lookup = [&](uint32_t id) -> std::optional<Eigen::Vector3d> {
    auto it = gps.find(id);
    if (it == gps.end()) return std::nullopt;
    return it->second;
  };
  auto merged = MergeModelsInGpsFrame({a, b}, lookup, o, 3);
  ASSERT_TRUE(merged.ok()) << merged.status().message();
  EXPECT_EQ(merged->num_placed, 2);
  ASSERT_EQ(merged->merged.images.size(), a.images.size() + b.images.size());
  EXPECT_EQ(merged->merged.points3d.size(), a.points3d.size() + b.points3d.size());
  for (const auto& [id, im] : merged->merged.images) {
    const auto c = colmap::ImageCentre(im);
    EXPECT_LT((Eigen::Vector3d(c[0], c[1], c[2]) - gps.at(id)).norm(), 1e-6) << id;
  }
  // Every observation points at a landmark whose track holds it back.
  EXPECT_TRUE(colmap::ValidateReconstruction(merged->merged).ok());
  for (const auto& [pid, p] : merged->merged.points3d) {
    for (const auto& te : p.track) {
      EXPECT_EQ(merged->merged.images.at(te.image_id).points2d[te.point2d_idx].point3d_id, pid);
    }
  }
}

TEST(ModelMerge, AModelWithoutGpsIsNotPlacedAndSaysWhy) {
  colmap::Reconstruction a = TrueBlock(1, 4, 4, 0.0);
  colmap::Reconstruction b = TrueBlock(100, 3, 3, 20.0);
  const GpsLookup lookup = [&](uint32_t id) -> std::optional<Eigen::Vector3d> {
    if (id >= 100) return std::nullopt;
    const auto c = colmap::ImageCentre(a.images.at(id));
    return Eigen::Vector3d(c[0], c[1], c[2]);
  };
  auto merged = MergeModelsInGpsFrame({a, b}, lookup, geo::Sim3RobustOptions(), 3);
  ASSERT_TRUE(merged.ok());
  EXPECT_EQ(merged->num_placed, 1);
  EXPECT_FALSE(merged->placements[1].placed);
  EXPECT_NE(merged->placements[1].reason.find("0 of 9 images with GPS"), std::string::npos)
      << merged->placements[1].reason;
  EXPECT_EQ(merged->merged.images.size(), a.images.size());
}

TEST(ModelCompletion, EveryImageLeftOutHasItsReason) {
  const std::string path = ::testing::TempDir() + "/explain.db";
  std::filesystem::remove(path);
  auto db = colmap::Database::Create(path);
  ASSERT_TRUE(db.ok());
  colmap::Camera cam;
  cam.model_id = colmap::CameraModelId::kSimplePinhole;
  cam.width = 100;
  cam.height = 100;
  cam.params = {100, 50, 50};
  auto cid = db->AddCamera(cam, false);
  ASSERT_TRUE(cid.ok());
  for (uint32_t id = 1; id <= 8; ++id) {
    colmap::DatabaseImage im;
    im.image_id = id;
    im.name = "i" + std::to_string(id);
    im.camera_id = *cid;
    ASSERT_TRUE(db->AddImage(im).ok());
  }
  std::vector<colmap::FeatureMatch> m(40);
  for (uint32_t k = 0; k < 40; ++k) m[k] = {k, k};
  ASSERT_TRUE(db->WriteMatches(1, 2, m).ok());
  ASSERT_TRUE(db->WriteMatches(1, 3, m).ok());  // Image 3: matched, never verified.
  ASSERT_TRUE(db->WriteMatches(2, 4, m).ok());  // Image 4: verified, not registered.
  ASSERT_TRUE(db->WriteMatches(5, 6, m).ok());  // Images 5, 6: verified only with each other.
  colmap::TwoViewGeometry g;
  g.config = colmap::TwoViewConfig::kCalibrated;
  g.inlier_matches.assign(m.begin(), m.begin() + 25);
  ASSERT_TRUE(db->WriteTwoViewGeometry(1, 2, g).ok());
  ASSERT_TRUE(db->WriteTwoViewGeometry(2, 4, g).ok());
  ASSERT_TRUE(db->WriteTwoViewGeometry(5, 6, g).ok());
  // Image 7: no pairs. Image 8: in mapper model 1, which could not be placed.
  ModelPlacement p0, p1;
  p0.model = 0;
  p0.num_images = 2;
  p0.placed = true;
  p1.model = 1;
  p1.num_images = 1;
  p1.reason = "not placed: 0 of 1 images with GPS (need 3)";
  auto why = ExplainUnregistered(*db, 8, {1, 2}, {{1, 0}, {2, 0}, {8, 1}}, {p0, p1});
  ASSERT_TRUE(why.ok()) << why.status().message();
  ASSERT_EQ(why->size(), 6u);
  EXPECT_NE(why->at(3).find("pairs but no verified geometry"), std::string::npos) << why->at(3);
  EXPECT_NE(why->at(4).find("verified but not registered"), std::string::npos) << why->at(4);
  EXPECT_NE(why->at(4).find("25 inliers"), std::string::npos) << why->at(4);
  EXPECT_NE(why->at(5).find("verified only with images outside the map"), std::string::npos)
      << why->at(5);
  EXPECT_NE(why->at(6).find("verified only with images outside the map"), std::string::npos);
  EXPECT_NE(why->at(7).find("no pairs"), std::string::npos) << why->at(7);
  EXPECT_NE(why->at(8).find("mapper model 1"), std::string::npos) << why->at(8);
  EXPECT_NE(why->at(8).find("0 of 1 images with GPS"), std::string::npos) << why->at(8);
}

TEST(ModelCompletion, DefaultsPassCheckAndNonsenseIsNamed) {
  EXPECT_TRUE(CompletionOptions().Check().ok());
  CompletionOptions o;
  o.rescue_abs_pose_min_num_inliers = 2;
  EXPECT_NE(o.Check().message().find("rescue_abs_pose_min_num_inliers"), std::string::npos);
  BuildOptions b = DefaultBuildOptions();
  b.images_dir = "x";
  b.out_package = "y.hmap";
  EXPECT_TRUE(b.Check().ok());
  b.min_registered = 1.5;
  EXPECT_NE(b.Check().message().find("min_registered"), std::string::npos);
}

TEST(ModelCompletion, IncompletePackageIsNamedAsSuch) {
  EXPECT_EQ(IncompletePackagePath("out/map.hmap"), "out/map.incomplete.hmap");
  EXPECT_EQ(IncompletePackagePath("map.hmap"), "map.incomplete.hmap");
}

}  // namespace
}  // namespace helimap::mapbuilder

namespace helimap::mapbuilder {
namespace {

// Without any GPS, a second model is placed by the landmarks its images share with the first
// through verified matches (bridges): the united cameras agree with the truth up to one
// similarity (the first model's arbitrary frame).
TEST(ModelMerge, WithoutGpsTheBridgesPlaceTheSecondModelExactly) {
  const colmap::Reconstruction a_true = TrueBlock(1, 4, 4, 0.0);    // Cameras at x = 0..9 m.
  const colmap::Reconstruction b_true = TrueBlock(100, 3, 4, 9.0);  // Cameras at x = 9..15 m.
  const std::string path = ::testing::TempDir() + "/bridges.db";
  std::filesystem::remove(path);
  auto db = colmap::Database::Create(path);
  ASSERT_TRUE(db.ok());
  colmap::Camera cam = a_true.cameras.at(1);
  ASSERT_TRUE(db->AddCamera(cam, false).ok());
  for (const auto* r : {&a_true, &b_true}) {
    for (const auto& [id, im] : r->images) {
      colmap::DatabaseImage di;
      di.image_id = id;
      di.name = im.name;
      di.camera_id = 1;
      ASSERT_TRUE(db->AddImage(di).ok());
    }
  }
  // Verified pairs between the cameras at x = 9 m of both blocks: keypoints of the same ground
  // point match.
  int pairs = 0;
  for (const auto& [ia, ima] : a_true.images) {
    for (const auto& [ib, imb] : b_true.images) {
      if (std::abs(colmap::ImageCentre(ima)[0] - colmap::ImageCentre(imb)[0]) > 1e-9 ||
          std::abs(colmap::ImageCentre(ima)[1] - colmap::ImageCentre(imb)[1]) > 1e-9) {
        continue;
      }
      colmap::TwoViewGeometry g;
      g.config = colmap::TwoViewConfig::kCalibrated;
      for (uint32_t ka = 0; ka < ima.points2d.size(); ++ka) {
        const int64_t la = ima.points2d[ka].point3d_id;
        if (la < 0) continue;
        for (uint32_t kb = 0; kb < imb.points2d.size(); ++kb) {
          const int64_t lb = imb.points2d[kb].point3d_id;
          if (lb >= 0 && a_true.points3d.at(la).xyz == b_true.points3d.at(lb).xyz) {
            g.inlier_matches.push_back({ka, kb});
          }
        }
      }
      ASSERT_TRUE(db->WriteTwoViewGeometry(ia, ib, g).ok());
      ++pairs;
    }
  }
  ASSERT_EQ(pairs, 4);
  colmap::Reconstruction a = a_true, b = b_true;
  TransformReconstruction(SomeSim3(0.7, 0.3, {5, -2, 1}), &a);
  TransformReconstruction(SomeSim3(-2.0, 2.5, {-40, 7, 3}), &b);
  const GpsLookup no_gps = [](uint32_t) -> std::optional<Eigen::Vector3d> { return std::nullopt; };
  auto merged = MergeModels({a, b}, no_gps, &*db, MergeOptions());
  ASSERT_TRUE(merged.ok()) << merged.status().message();
  ASSERT_EQ(merged->num_placed, 2);
  EXPECT_EQ(merged->placements[1].placed_by, "bridges");
  EXPECT_GE(merged->placements[1].num_bridges, 12);
  std::vector<Eigen::Vector3d> est, truth;
  for (const auto& [id, im] : merged->merged.images) {
    const auto c = colmap::ImageCentre(im);
    est.push_back({c[0], c[1], c[2]});
    const auto t = colmap::ImageCentre(id < 100 ? a_true.images.at(id) : b_true.images.at(id));
    truth.push_back({t[0], t[1], t[2]});
  }
  auto fit = geo::EstimateSim3Umeyama(est, truth);
  ASSERT_TRUE(fit.ok());
  for (size_t i = 0; i < est.size(); ++i) {
    EXPECT_LT((fit->Apply(est[i]) - truth[i]).norm(), 1e-6) << i;
  }
  // Without the database the second model has no way into the first one's frame.
  auto alone = MergeModels({a, b}, no_gps, nullptr, MergeOptions());
  ASSERT_TRUE(alone.ok());
  EXPECT_EQ(alone->num_placed, 1);
  EXPECT_NE(alone->placements[1].reason.find("not placed"), std::string::npos);
}

}  // namespace
}  // namespace helimap::mapbuilder
