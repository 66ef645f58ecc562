// The map builder's stage cache keys (mapbuilder/stages.h): each stage's key is chained on the
// previous one and serializes exactly the options the stage reads, so changing any field re-runs
// the first stage that reads it and every later one, and no earlier one. No COLMAP needed.
#include <gtest/gtest.h>
#include <unistd.h>

#include <array>
#include <chrono>
#include <filesystem>
#include <fstream>
#include <functional>
#include <string>
#include <vector>

#include "mapbuilder/stages.h"

namespace helimap::mapbuilder {
namespace {
namespace fs = std::filesystem;

enum Stage { kInput, kFeatures, kMatching, kMapper, kComplete, kGeoref, kNumStages };
const char* const kStageNames[] = {"input", "features", "matching", "mapper", "complete", "georef"};

std::array<std::string, kNumStages> KeysOf(const BuildOptions& o) {
  const StageKeys k = ComputeStageKeys(o);
  return {k.input, k.features, k.matching, k.mapper, k.complete, k.georef};
}

// One option field and a change of it.
struct Field {
  const char* name;
  std::function<void(BuildOptions*)> change;
};

std::string TempDir(const std::string& name) {
  const std::string d =
      (fs::temp_directory_path() / ("helimap_keys_" + name + "_" + std::to_string(::getpid())))
          .string();
  fs::remove_all(d);
  fs::create_directories(d);
  return d;
}

class StageKeyTest : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = TempDir("base");
    fs::create_directories(dir_ + "/images/sub");
    std::ofstream(dir_ + "/images/a.png") << "a";
    std::ofstream(dir_ + "/images/sub/b.png") << "bb";
    std::ofstream(dir_ + "/video.mp4") << "video";
    base_ = DefaultBuildOptions();
    base_.images_dir = dir_ + "/images";
    base_.out_package = dir_ + "/map.hmap";
  }
  void TearDown() override { fs::remove_all(dir_); }

  // Every field changes the keys of `first` and of every later stage, and of no earlier stage.
  void ExpectFirstChanged(Stage first, const std::vector<Field>& fields) const {
    const auto before = KeysOf(base_);
    for (const Field& f : fields) {
      SCOPED_TRACE(std::string("field ") + f.name);
      BuildOptions changed = base_;
      f.change(&changed);
      const auto after = KeysOf(changed);
      for (int s = 0; s < kNumStages; ++s) {
        if (s < first) {
          EXPECT_EQ(after[s], before[s]) << kStageNames[s] << " key changed";
        } else {
          EXPECT_NE(after[s], before[s]) << kStageNames[s] << " key did not change";
        }
      }
    }
  }

  std::string dir_;
  BuildOptions base_;
};

TEST_F(StageKeyTest, KeysAreStableAndDistinct) {
  const auto a = KeysOf(base_);
  EXPECT_EQ(KeysOf(base_), a);
  for (int s = 0; s < kNumStages; ++s) {
    EXPECT_EQ(a[s].size(), 16u);
    for (int t = s + 1; t < kNumStages; ++t) EXPECT_NE(a[s], a[t]);
  }
}

TEST_F(StageKeyTest, InputOptions) {
  ExpectFirstChanged(
      kInput,
      {
          {"images_dir", [&](BuildOptions* o) { o->images_dir = dir_ + "/images/sub"; }},
          {"video_path", [&](BuildOptions* o) { o->video_path = dir_ + "/video.mp4"; }},
          {"telemetry_path", [](BuildOptions* o) { o->telemetry_path = "gps.csv"; }},
          {"camera_json", [](BuildOptions* o) { o->camera_json = "cameras.json"; }},
          {"camera_model", [](BuildOptions* o) { o->camera_model = "PINHOLE"; }},
          {"scan.recursive", [](BuildOptions* o) { o->scan.recursive = true; }},
          {"scan.max_images", [](BuildOptions* o) { o->scan.max_images = 5; }},
          {"keyframes.target_overlap", [](BuildOptions* o) { o->keyframes.target_overlap = 0.8; }},
          {"keyframes.min_overlap", [](BuildOptions* o) { o->keyframes.min_overlap = 0.5; }},
          {"keyframes.blur_ratio", [](BuildOptions* o) { o->keyframes.blur_ratio = 0.4; }},
          {"keyframes.black_mean_level",
           [](BuildOptions* o) { o->keyframes.black_mean_level = 10.0; }},
          {"keyframes.flat_stddev_level",
           [](BuildOptions* o) { o->keyframes.flat_stddev_level = 3.0; }},
          {"keyframes.analysis_width", [](BuildOptions* o) { o->keyframes.analysis_width = 320; }},
          {"keyframes.max_corners", [](BuildOptions* o) { o->keyframes.max_corners = 300; }},
          {"keyframes.min_track_fraction",
           [](BuildOptions* o) { o->keyframes.min_track_fraction = 0.2; }},
          {"keyframes.max_keyframes", [](BuildOptions* o) { o->keyframes.max_keyframes = 7; }},
          {"keyframes.frame_step", [](BuildOptions* o) { o->keyframes.frame_step = 2; }},
          {"use_gps", [](BuildOptions* o) { o->use_gps = false; }},
      });
}

TEST_F(StageKeyTest, InputFiles) {
  const auto before = KeysOf(base_);
  // Same names and sizes, a new modification time.
  const fs::path a = dir_ + "/images/a.png";
  fs::last_write_time(a, fs::last_write_time(a) + std::chrono::seconds(10));
  const auto touched = KeysOf(base_);
  for (int s = 0; s < kNumStages; ++s) EXPECT_NE(touched[s], before[s]) << kStageNames[s];
  // A changed size.
  const auto t = fs::last_write_time(a);
  std::ofstream(a) << "aa";
  fs::last_write_time(a, t);
  const auto resized = KeysOf(base_);
  EXPECT_NE(resized[kInput], touched[kInput]);
  // A new file.
  std::ofstream(dir_ + "/images/c.png") << "a";
  const auto added = KeysOf(base_);
  EXPECT_NE(added[kInput], resized[kInput]);
  // Files in a sub-folder count when the scan is recursive.
  BuildOptions recursive = base_;
  recursive.scan.recursive = true;
  const auto r0 = KeysOf(recursive);
  const fs::path b = dir_ + "/images/sub/b.png";
  fs::last_write_time(b, fs::last_write_time(b) + std::chrono::seconds(10));
  EXPECT_NE(KeysOf(recursive)[kInput], r0[kInput]);
  // A video's modification time.
  BuildOptions video = base_;
  video.images_dir.clear();
  video.video_path = dir_ + "/video.mp4";
  const auto v0 = KeysOf(video);
  const fs::path v = video.video_path;
  fs::last_write_time(v, fs::last_write_time(v) + std::chrono::seconds(10));
  EXPECT_NE(KeysOf(video)[kInput], v0[kInput]);
  // Nothing changed: the same keys.
  EXPECT_EQ(KeysOf(video), KeysOf(video));
}

TEST_F(StageKeyTest, FeatureOptions) {
  using O = BuildOptions;
  ExpectFirstChanged(
      kFeatures,
      {
          {"type", [](O* o) { o->features.type = features::FeatureType::kSift; }},
          {"equalization", [](O* o) { o->features.equalization = features::Equalization::kNone; }},
          {"clahe.clip_limit", [](O* o) { o->features.clahe.clip_limit = 3.0; }},
          {"clahe.tile_cols", [](O* o) { o->features.clahe.tile_cols = 4; }},
          {"clahe.tile_rows", [](O* o) { o->features.clahe.tile_rows = 4; }},
          {"surf.hessian_threshold", [](O* o) { o->features.surf.hessian_threshold = 500.0; }},
          {"surf.num_octaves", [](O* o) { o->features.surf.num_octaves = 3; }},
          {"surf.num_octave_layers", [](O* o) { o->features.surf.num_octave_layers = 2; }},
          {"surf.extended", [](O* o) { o->features.surf.extended = true; }},
          {"surf.upright", [](O* o) { o->features.surf.upright = true; }},
          {"surf.num_threads", [](O* o) { o->features.surf.num_threads = 1; }},
          {"sift.num_octave_layers", [](O* o) { o->features.sift.num_octave_layers = 4; }},
          {"sift.contrast_threshold", [](O* o) { o->features.sift.contrast_threshold = 0.02; }},
          {"sift.edge_threshold", [](O* o) { o->features.sift.edge_threshold = 5.0; }},
          {"sift.sigma", [](O* o) { o->features.sift.sigma = 1.2; }},
          {"sift.uint8_descriptors", [](O* o) { o->features.sift.uint8_descriptors = true; }},
          {"orb.num_candidates", [](O* o) { o->features.orb.num_candidates = 5000; }},
          {"orb.scale_factor", [](O* o) { o->features.orb.scale_factor = 1.5; }},
          {"orb.num_levels", [](O* o) { o->features.orb.num_levels = 4; }},
          {"orb.edge_threshold", [](O* o) { o->features.orb.edge_threshold = 15; }},
          {"orb.patch_size", [](O* o) { o->features.orb.patch_size = 15; }},
          {"orb.fast_threshold", [](O* o) { o->features.orb.fast_threshold = 10; }},
          {"orb.harris_score", [](O* o) { o->features.orb.harris_score = false; }},
          {"akaze.upright", [](O* o) { o->features.akaze.upright = true; }},
          {"akaze.descriptor_size", [](O* o) { o->features.akaze.descriptor_size = 64; }},
          {"akaze.descriptor_channels", [](O* o) { o->features.akaze.descriptor_channels = 1; }},
          {"akaze.threshold", [](O* o) { o->features.akaze.threshold = 0.002; }},
          {"akaze.num_octaves", [](O* o) { o->features.akaze.num_octaves = 2; }},
          {"akaze.num_octave_layers", [](O* o) { o->features.akaze.num_octave_layers = 2; }},
          {"akaze.diffusivity", [](O* o) { o->features.akaze.diffusivity = 2; }},
          {"max_features", [](O* o) { o->features.max_features = 100; }},
          {"selection", [](O* o) { o->features.selection = features::SpatialSelection::kAnms; }},
          {"grid_cols", [](O* o) { o->features.grid_cols = 4; }},
          {"grid_rows", [](O* o) { o->features.grid_rows = 4; }},
          {"anms_robustness", [](O* o) { o->features.anms_robustness = 0.5; }},
          {"min_features", [](O* o) { o->features.min_features = 10; }},
          {"adaptive_threshold_factor", [](O* o) { o->features.adaptive_threshold_factor = 0.25; }},
          {"adaptive_min_threshold_ratio",
           [](O* o) { o->features.adaptive_min_threshold_ratio = 0.5; }},
          {"upsample_below_px", [](O* o) { o->features.upsample_below_px = 100; }},
          {"min_images", [](O* o) { o->min_images = 7; }},
      });
}

TEST_F(StageKeyTest, MatchingOptions) {
  using O = BuildOptions;
  ExpectFirstChanged(
      kMatching,
      {
          {"matcher.algorithm",
           [](O* o) { o->matcher.algorithm = features::MatchAlgorithm::kBruteForce; }},
          {"matcher.num_trees", [](O* o) { o->matcher.num_trees = 8; }},
          {"matcher.checks", [](O* o) { o->matcher.checks = 32; }},
          {"matcher.lsh_tables", [](O* o) { o->matcher.lsh_tables = 6; }},
          {"matcher.lsh_key_bits", [](O* o) { o->matcher.lsh_key_bits = 16; }},
          {"matcher.lsh_multi_probe", [](O* o) { o->matcher.lsh_multi_probe = 1; }},
          {"matcher.hierarchical_branching", [](O* o) { o->matcher.hierarchical_branching = 16; }},
          {"matcher.hierarchical_leaf_size", [](O* o) { o->matcher.hierarchical_leaf_size = 50; }},
          {"matcher.ratio_test", [](O* o) { o->matcher.ratio_test = false; }},
          {"matcher.ratio", [](O* o) { o->matcher.ratio = 0.7; }},
          {"matcher.cross_check", [](O* o) { o->matcher.cross_check = true; }},
          {"matcher.min_distance_factor", [](O* o) { o->matcher.min_distance_factor = 2.0; }},
          {"matcher.min_distance_floor", [](O* o) { o->matcher.min_distance_floor = 0.02; }},
          {"matcher.seed", [](O* o) { o->matcher.seed = 7; }},
          {"mutual_matches", [](O* o) { o->mutual_matches = false; }},
          {"pairs.strategy", [](O* o) { o->pairs.strategy = PairStrategy::kExhaustive; }},
          {"pairs.exhaustive_max_images", [](O* o) { o->pairs.exhaustive_max_images = 20; }},
          {"pairs.sequential_overlap", [](O* o) { o->pairs.sequential_overlap = 4; }},
          {"pairs.spatial_num_neighbors", [](O* o) { o->pairs.spatial_num_neighbors = 6; }},
          {"pairs.spatial_max_distance_m", [](O* o) { o->pairs.spatial_max_distance_m = 50.0; }},
          {"pairs.spatial_sequential_overlap",
           [](O* o) { o->pairs.spatial_sequential_overlap = 1; }},
          {"pairs.retrieval_num_neighbors", [](O* o) { o->pairs.retrieval_num_neighbors = 10; }},
          {"pairs.retrieval_vocabulary_size",
           [](O* o) { o->pairs.retrieval_vocabulary_size = 128; }},
          {"pairs.retrieval_sample_per_image",
           [](O* o) { o->pairs.retrieval_sample_per_image = 100; }},
          {"verification.max_error_px", [](O* o) { o->verification.max_error_px = 2.0; }},
          {"verification.confidence", [](O* o) { o->verification.confidence = 0.99; }},
          {"verification.max_iterations", [](O* o) { o->verification.max_iterations = 1000; }},
          {"verification.min_num_inliers", [](O* o) { o->verification.min_num_inliers = 30; }},
          {"verification.min_inlier_ratio", [](O* o) { o->verification.min_inlier_ratio = 0.2; }},
          {"verification.max_h_inlier_ratio",
           [](O* o) { o->verification.max_h_inlier_ratio = 0.9; }},
          // The ENU frame of spatial pairs (also read by complete and georef).
          {"ellipsoid.name", [](O* o) { o->ellipsoid.name = "other"; }},
          {"ellipsoid.a_m", [](O* o) { o->ellipsoid.a_m = 3396190.0; }},
          {"ellipsoid.f", [](O* o) { o->ellipsoid.f = 0.005; }},
          {"enu_origin",
           [](O* o) {
             o->enu_origin = geo::Geodetic{1.0, 2.0, 3.0};
           }},
      });
  // Every field of a given ENU origin.
  BuildOptions with_origin = base_;
  with_origin.enu_origin = geo::Geodetic{1.0, 2.0, 3.0};
  const auto before = KeysOf(with_origin);
  for (int field = 0; field < 3; ++field) {
    BuildOptions o = with_origin;
    (field == 0   ? o.enu_origin->lat_deg
     : field == 1 ? o.enu_origin->lon_deg
                  : o.enu_origin->alt_m) += 1.0;
    const auto after = KeysOf(o);
    EXPECT_EQ(after[kFeatures], before[kFeatures]) << field;
    EXPECT_NE(after[kMatching], before[kMatching]) << field;
    EXPECT_NE(after[kGeoref], before[kGeoref]) << field;
  }
}

TEST_F(StageKeyTest, MapperOptions) {
  using O = BuildOptions;
  ExpectFirstChanged(
      kMapper,
      {
          {"mapper.colmap_executable", [](O* o) { o->mapper.colmap_executable = "/opt/colmap"; }},
          {"mapper.timeout_s", [](O* o) { o->mapper.timeout_s = 60.0; }},
          {"mapper.num_threads", [](O* o) { o->mapper.num_threads = 1; }},
          {"mapper.init_min_tri_angle_deg", [](O* o) { o->mapper.init_min_tri_angle_deg = 8.0; }},
          {"mapper.init_min_num_inliers", [](O* o) { o->mapper.init_min_num_inliers = 50; }},
          {"mapper.min_num_matches", [](O* o) { o->mapper.min_num_matches = 30; }},
          {"mapper.abs_pose_min_num_inliers",
           [](O* o) { o->mapper.abs_pose_min_num_inliers = 20; }},
          {"mapper.tri_min_angle_deg", [](O* o) { o->mapper.tri_min_angle_deg = 2.0; }},
          {"mapper.refine_focal_length", [](O* o) { o->mapper.refine_focal_length = false; }},
          {"mapper.refine_principal_point", [](O* o) { o->mapper.refine_principal_point = true; }},
          {"mapper.refine_extra_params", [](O* o) { o->mapper.refine_extra_params = false; }},
          {"mapper.ba_global_images_ratio", [](O* o) { o->mapper.ba_global_images_ratio = 1.1; }},
          {"mapper.ba_global_points_ratio", [](O* o) { o->mapper.ba_global_points_ratio = 1.1; }},
          {"mapper.ba_global_max_num_iterations",
           [](O* o) { o->mapper.ba_global_max_num_iterations = 50; }},
          {"mapper.ba_local_max_num_iterations",
           [](O* o) { o->mapper.ba_local_max_num_iterations = 25; }},
          {"mapper.multiple_models", [](O* o) { o->mapper.multiple_models = false; }},
          {"mapper.extra_args",
           [](O* o) {
             o->mapper.extra_args = {"--Mapper.max_num_models", "5"};
           }},
          {"refine_intrinsics", [](O* o) { o->refine_intrinsics = RefineIntrinsics::kNo; }},
      });
  // The order and the value of extra arguments count, not only their presence.
  BuildOptions a = base_, b = base_;
  a.mapper.extra_args = {"--X", "1"};
  b.mapper.extra_args = {"--X", "2"};
  EXPECT_NE(KeysOf(a)[kMapper], KeysOf(b)[kMapper]);
}

TEST_F(StageKeyTest, CompleteOptions) {
  using O = BuildOptions;
  ExpectFirstChanged(
      kComplete,
      {
          {"completion.merge", [](O* o) { o->completion.merge = false; }},
          {"completion.rescue", [](O* o) { o->completion.rescue = false; }},
          {"completion.rescue_neighbors", [](O* o) { o->completion.rescue_neighbors = 8; }},
          {"completion.rescue_exhaustive_max_images",
           [](O* o) { o->completion.rescue_exhaustive_max_images = 100; }},
          {"completion.rescue_abs_pose_min_num_inliers",
           [](O* o) { o->completion.rescue_abs_pose_min_num_inliers = 30; }},
          {"completion.rescue_min_num_inliers",
           [](O* o) { o->completion.rescue_min_num_inliers = 30; }},
          // Read by complete (placing models by GPS) and georef.
          {"georef.inlier_threshold_m", [](O* o) { o->georef.inlier_threshold_m = 4.0; }},
          {"georef.max_iterations", [](O* o) { o->georef.max_iterations = 100; }},
          {"georef.confidence", [](O* o) { o->georef.confidence = 0.9; }},
          {"georef.huber_scale_m", [](O* o) { o->georef.huber_scale_m = 1.0; }},
          {"georef.refine", [](O* o) { o->georef.refine = false; }},
          {"georef.vertical_weight", [](O* o) { o->georef.vertical_weight = 0.5; }},
          {"georef.seed", [](O* o) { o->georef.seed = 7; }},
          {"min_gps_images", [](O* o) { o->min_gps_images = 5; }},
      });
}

TEST_F(StageKeyTest, GeorefOptions) {
  using O = BuildOptions;
  ExpectFirstChanged(
      kGeoref, {
                   {"scale_hint.kind",
                    [](O* o) { o->scale_hint.kind = geo::MetricScaleHint::Kind::kFlyingHeight; }},
                   {"scale_hint.value_m", [](O* o) { o->scale_hint.value_m = 80.0; }},
               });
}

TEST_F(StageKeyTest, OptionsNoStageReads) {
  // Speed only (num_threads), always-rebuilt package and report stages (out_package, work_dir,
  // dataset_name, min_registered), and force (which ignores the keys).
  using O = BuildOptions;
  ExpectFirstChanged(kNumStages, {
                                     {"num_threads", [](O* o) { o->num_threads = 1; }},
                                     {"out_package", [](O* o) { o->out_package = "other.hmap"; }},
                                     {"work_dir", [](O* o) { o->work_dir = "other.work"; }},
                                     {"dataset_name", [](O* o) { o->dataset_name = "other"; }},
                                     {"min_registered", [](O* o) { o->min_registered = 0.5; }},
                                     {"force", [](O* o) { o->force = true; }},
                                 });
}

}  // namespace
}  // namespace helimap::mapbuilder
