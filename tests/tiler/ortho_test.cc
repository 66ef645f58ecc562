// The orthomosaic of a simulated survey (true poses, landmarks sampled from the true DEM) matches
// the simulator's ground-truth orthophoto, and its TIFF / XYZ / GeoTIFF forms are readable and
// placed where the map says.
#include <OpenImageIO/imageio.h>
#include <geotiff.h>
#include <geotiffio.h>
#include <geovalues.h>
#include <gtest/gtest.h>
#include <tiffio.h>
#include <unistd.h>
#include <xtiffio.h>

#include <cmath>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "base/file_util.h"
#include "sim/render.h"
#include "sim/terrain.h"
#include "tiler/elevation.h"
#include "tiler/extract.h"
#include "tiler/ortho_io.h"
#include "tiler/orthomosaic.h"
#include "tiler/tiler.h"

namespace helimap::tiler {
namespace {

using featuredb::MapPackage;

struct Scene {
  sim::Terrain terrain;
  sim::ShadowMap shadow;
  sim::CameraModel camera;
  MapPackage package;
  std::string image_dir;
  double altitude_m = 2.5;
};

const Scene& GetScene() {
  static Scene* scene = [] {
    sim::Terrain::Options to;
    to.width_m = to.height_m = 6.0;
    to.seed = 4;
    to.cell_m = 0.02;
    auto terrain = sim::Terrain::Generate(to);
    EXPECT_TRUE(terrain.ok());
    sim::SunAngles sun;
    auto* s = new Scene{
        *terrain, sim::ShadowMap::Compute(*terrain, sun), sim::CameraModel(), {}, "", 2.5};
    s->camera.width = 320, s->camera.height = 240;
    s->camera.fx = s->camera.fy = 220;
    s->camera.cx = 160, s->camera.cy = 120;
    s->camera.k1 = -0.02;  // A little distortion, so the projection must use it.
    s->image_dir = ::testing::TempDir() + "/tiler_ortho_" + std::to_string(getpid());
    EXPECT_TRUE(CreateDirectories(s->image_dir).ok());
    MapPackage& p = s->package;
    p.feature_config.extractor = "SURF";
    p.feature_config.descriptor_dim = 64;
    p.cameras.push_back(featuredb::Camera{
        1,
        featuredb::CameraModel::kOpenCV,
        320,
        240,
        {s->camera.fx, s->camera.fy, s->camera.cx, s->camera.cy, s->camera.k1, 0, 0, 0}});
    sim::RenderOptions ro;
    ro.noise_sigma_dn = 0;
    ro.samples_per_axis = 2;
    uint32_t id = 1;
    for (double y = 1.5; y <= 4.51; y += 1.0) {
      for (double x = 1.5; x <= 4.51; x += 1.0) {
        const sim::Pose pose = sim::Pose::FromCentreAndRotation(
            Eigen::Vector3d(x, y, s->altitude_m),
            sim::LookRotation(-Eigen::Vector3d::UnitZ(), Eigen::Vector3d::UnitY()));
        const cv::Mat im =
            sim::RenderPerspective(*terrain, s->shadow, s->camera, pose, ro, id).image;
        featuredb::MapImage mi;
        mi.image_id = id;
        mi.name = std::to_string(id) + ".png";
        mi.camera_id = 1;
        mi.cam_from_map_q = {pose.q.w(), pose.q.x(), pose.q.y(), pose.q.z()};
        mi.cam_from_map_t = {pose.t.x(), pose.t.y(), pose.t.z()};
        EXPECT_TRUE(cv::imwrite(s->image_dir + "/" + mi.name, im));
        p.images.push_back(mi);
        ++id;
      }
    }
    // Landmarks sampled from the true DEM every 4 cm.
    uint64_t lid = 1;
    for (double y = 0.5; y <= 5.5; y += 0.04) {
      for (double x = 0.5; x <= 5.5; x += 0.04) {
        featuredb::Landmark l;
        l.landmark_id = lid++;
        l.position = {x, y, s->terrain.HeightAt(x, y)};
        l.descriptor.assign(256, 0);
        p.landmarks.push_back(l);
      }
    }
    return s;
  }();
  return *scene;
}

TEST(TilerOrtho, ElevationModelFollowsTheTerrain) {
  const Scene& s = GetScene();
  ElevationOptions eo;
  eo.cell_size_m = 0.05;
  auto dem = BuildElevationModel(s.package.landmarks, eo);
  ASSERT_TRUE(dem.ok()) << dem.status().ToString();
  double err = 0;
  int n = 0;
  for (double y = 1; y < 5; y += 0.037) {
    for (double x = 1; x < 5; x += 0.037) {
      err += std::abs(ElevationAt(*dem, x, y) - s.terrain.HeightAt(x, y));
      ++n;
    }
  }
  EXPECT_LT(err / n, 0.01);
  // A gross outlier among the landmarks does not show up in the DEM.
  auto landmarks = s.package.landmarks;
  landmarks[landmarks.size() / 2].position[2] += 3.0;
  auto dem2 = BuildElevationModel(landmarks, eo);
  ASSERT_TRUE(dem2.ok());
  const auto& p = landmarks[landmarks.size() / 2].position;
  EXPECT_LT(std::abs(ElevationAt(*dem2, p[0], p[1]) - s.terrain.HeightAt(p[0], p[1])), 0.05);
}

TEST(TilerOrtho, OrthomosaicMatchesTheGroundTruthOrthophoto) {
  const Scene& s = GetScene();
  ElevationOptions eo;
  eo.cell_size_m = 0.05;
  auto dem = BuildElevationModel(s.package.landmarks, eo);
  ASSERT_TRUE(dem.ok());
  auto gsd = MedianAerialGsd(s.package, *dem);
  ASSERT_TRUE(gsd.ok());
  EXPECT_NEAR(*gsd, s.altitude_m / 220.0, 0.1 * s.altitude_m / 220.0);
  OrthoOptions oo;
  oo.region = Box2{1.5, 1.5, 4.5, 4.5};
  oo.block_px = 128;  // Several blocks, so block seams would show.
  auto mosaic = BuildOrthomosaic(s.package, *dem, s.image_dir, oo);
  ASSERT_TRUE(mosaic.ok()) << mosaic.status().ToString();
  EXPECT_EQ(mosaic->images_used, 16u);
  EXPECT_EQ(cv::countNonZero(mosaic->alpha), mosaic->alpha.rows * mosaic->alpha.cols);
  sim::RenderOptions ro;
  ro.noise_sigma_dn = 0;
  ro.samples_per_axis = 2;
  const cv::Mat truth =
      sim::RenderOrthophoto(s.terrain, s.shadow, mosaic->x0_m, mosaic->y_top_m, mosaic->gsd_m,
                            mosaic->bgr.cols, mosaic->bgr.rows, ro, 0);
  cv::Mat a, b;
  cv::cvtColor(mosaic->bgr, a, cv::COLOR_BGR2GRAY);
  cv::cvtColor(truth, b, cv::COLOR_BGR2GRAY);
  a.convertTo(a, CV_64F);
  b.convertTo(b, CV_64F);
  cv::Mat window;
  cv::createHanningWindow(window, a.size(), CV_64F);
  const cv::Point2d shift = cv::phaseCorrelate(a, b, window);
  EXPECT_LT(std::hypot(shift.x, shift.y), 2.0) << shift;
  // Mean absolute difference after alignment (integer shift), on the interior.
  const int dx = static_cast<int>(std::lround(shift.x)),
            dy = static_cast<int>(std::lround(shift.y));
  const cv::Rect inner(10, 10, a.cols - 20, a.rows - 20);
  cv::Mat diff;
  cv::absdiff(mosaic->bgr(inner), truth(inner + cv::Point(dx, dy)), diff);
  const cv::Scalar mad = cv::mean(diff);
  const double mean_abs = (mad[0] + mad[1] + mad[2]) / 3;
  EXPECT_LT(mean_abs, 8.0) << "mean abs difference " << mean_abs << " DN";
  RecordProperty("shift_px", std::to_string(std::hypot(shift.x, shift.y)));
  RecordProperty("mean_abs_dn", std::to_string(mean_abs));

  // Missing images are a clear error naming the file.
  auto missing = BuildOrthomosaic(s.package, *dem, s.image_dir + "/nope", oo);
  EXPECT_EQ(missing.status().code(), StatusCode::kNotFound);
  EXPECT_NE(missing.status().message().find("/nope/"), std::string::npos);
}

TEST(TilerOrtho, WritesTiledMipMappedTiffXyzTilesAndGeoTiffs) {
  const Scene& s = GetScene();
  ElevationOptions eo;
  eo.cell_size_m = 0.05;
  auto dem = BuildElevationModel(s.package.landmarks, eo);
  ASSERT_TRUE(dem.ok());
  OrthoOptions oo;
  oo.region = Box2{1.0, 1.0, 5.0, 5.0};
  auto mosaic = BuildOrthomosaic(s.package, *dem, s.image_dir, oo);
  ASSERT_TRUE(mosaic.ok());
  const std::string dir = s.image_dir + "/out";
  ASSERT_TRUE(CreateDirectories(dir).ok());

  auto levels = WriteTiledTiff(*mosaic, dir + "/ortho.tif");
  ASSERT_TRUE(levels.ok()) << levels.status().ToString();
  EXPECT_GE(*levels, 2);
  auto in = OIIO::ImageInput::open(dir + "/ortho.tif");
  ASSERT_TRUE(in);
  EXPECT_EQ(in->spec().tile_width, 256);
  EXPECT_EQ(in->spec().width, mosaic->bgr.cols);
  EXPECT_EQ(in->spec().nchannels, 4);
  int mips = 0;
  while (in->seek_subimage(0, mips)) ++mips;
  EXPECT_EQ(mips, *levels);
  in->seek_subimage(0, 0);
  std::vector<uint8_t> px(size_t(mosaic->bgr.cols) * mosaic->bgr.rows * 4);
  ASSERT_TRUE(in->read_image(0, 0, 0, 4, OIIO::TypeDesc::UINT8, px.data()));
  const cv::Vec3b bgr = mosaic->bgr.at<cv::Vec3b>(100, 123);
  const size_t at = (size_t(100) * mosaic->bgr.cols + 123) * 4;
  EXPECT_EQ(px[at], bgr[2]);
  EXPECT_EQ(px[at + 2], bgr[0]);
  in->close();

  auto xyz = WriteXyzTiles(*mosaic, dir + "/xyz", "png");
  ASSERT_TRUE(xyz.ok());
  EXPECT_TRUE(PathExists(dir + "/xyz/index.html"));
  EXPECT_TRUE(PathExists(dir + "/xyz/0/0/0.png"));
  EXPECT_TRUE(PathExists(dir + "/xyz/" + std::to_string(xyz->max_zoom) + "/1/1.png"));
  EXPECT_EQ(cv::imread(dir + "/xyz/0/0/0.png", cv::IMREAD_UNCHANGED).cols, 256);

  // GeoTIFF on Mars: a user-defined geographic CRS; the transform maps pixels to lon/lat.
  featuredb::GeoFrame geo;
  geo.has_geo = true;
  geo.ellipsoid = featuredb::Ellipsoid::Mars();
  geo.origin_lat_deg = 18.44;
  geo.origin_lon_deg = 77.45;
  geo.enu_from_map_q = {std::cos(0.15), 0, 0, std::sin(0.15)};
  auto mars = WriteGeoTiff(*mosaic, geo, dir + "/mars.tif");
  ASSERT_TRUE(mars.ok()) << mars.status().ToString();
  EXPECT_LT(mars->fit_residual_px, 0.01);
  TIFF* tif = XTIFFOpen((dir + "/mars.tif").c_str(), "r");
  ASSERT_NE(tif, nullptr);
  GTIF* gt = GTIFNew(tif);
  ASSERT_NE(gt, nullptr);
  uint16_t model = 0;
  EXPECT_EQ(GTIFKeyGet(gt, GTModelTypeGeoKey, &model, 0, 1), 1);
  EXPECT_EQ(model, ModelTypeGeographic);
  double a = 0;
  EXPECT_EQ(GTIFKeyGet(gt, GeogSemiMajorAxisGeoKey, &a, 0, 1), 1);
  EXPECT_EQ(a, 3396190.0);
  const double u = 200.5, v = 77.5;
  double x = u, y = v;
  ASSERT_TRUE(GTIFImageToPCS(gt, &x, &y));
  const auto g = GeodeticFromMap(geo, mosaic->x0_m + u * mosaic->gsd_m,
                                 mosaic->y_top_m - v * mosaic->gsd_m, 0);
  EXPECT_NEAR(x, g[1], 1e-9);  // 1e-9 degrees is 0.06 mm on Mars.
  EXPECT_NEAR(y, g[0], 1e-9);
  GTIFFree(gt);
  XTIFFClose(tif);

  // On Earth: UTM.
  geo.ellipsoid = featuredb::Ellipsoid::Wgs84();
  geo.origin_lat_deg = 34.2;
  geo.origin_lon_deg = -118.17;
  auto earth = WriteGeoTiff(*mosaic, geo, dir + "/earth.tif");
  ASSERT_TRUE(earth.ok());
  EXPECT_EQ(earth->crs, "EPSG:32611");
  geo.has_geo = false;
  EXPECT_EQ(WriteGeoTiff(*mosaic, geo, dir + "/none.tif").status().code(),
            StatusCode::kFailedPrecondition);
}

TEST(TilerOrtho, TilesCarryTheirOrthophotoPatch) {
  const Scene& s = GetScene();
  TilerOptions o;
  o.tile_size_x_m = o.tile_size_y_m = 2.0;
  o.overlap_m = 0.25;
  o.summarize.min_track_length = 0;
  o.summarize.medoid_descriptor = false;
  o.build_index = false;
  o.elevation.cell_size_m = 0.05;
  auto tiled = BuildTiledPackage(s.package, o);
  ASSERT_TRUE(tiled.ok()) << tiled.status().ToString();
  OrthoOptions oo;
  auto mosaic = BuildOrthomosaic(s.package, *tiled->elevation, s.image_dir, oo);
  ASSERT_TRUE(mosaic.ok());
  ASSERT_TRUE(AttachOrthoPatches(*mosaic, "png", 0.0, &*tiled).ok());
  int with_patch = 0;
  for (const auto& t : tiled->tiles) {
    if (t.ortho_patch.empty()) continue;
    ++with_patch;
    EXPECT_EQ(t.ortho_format, "png");
    const cv::Mat patch = cv::imdecode(t.ortho_patch, cv::IMREAD_UNCHANGED);
    ASSERT_EQ(patch.channels(), 4);
    // The patch's top-left corner maps to the tile core's top-left (within a pixel).
    const Box2 core = TileBounds(tiled->tile_grid, t.col, t.row);
    EXPECT_NEAR(t.map_from_pixel[2], std::max(core.min_x, mosaic->x0_m), mosaic->gsd_m);
    EXPECT_NEAR(t.map_from_pixel[5], std::min(core.max_y, mosaic->y_top_m), mosaic->gsd_m);
    EXPECT_NEAR(t.map_from_pixel[0], mosaic->gsd_m, 1e-12);
  }
  EXPECT_EQ(with_patch, static_cast<int>(tiled->tiles.size()));
}

}  // namespace
}  // namespace helimap::tiler
