// A small map package with every section filled, built deterministically for the featuredb tests.
#pragma once

#include <cmath>
#include <cstdint>
#include <cstring>
#include <random>
#include <string>

#include "base/checksum.h"
#include "featuredb/format.h"
#include "featuredb/map_data.h"

namespace helimap {
namespace featuredb {
namespace testing {

// `num_images` images with `keypoints_per_image` keypoints each, `num_landmarks` landmarks (each
// observed by up to three images), 2x2 tiles with blobs, a geo frame on Mars and an elevation grid.
inline MapPackage MakeTestPackage(int num_images = 3, int keypoints_per_image = 6,
                                  int num_landmarks = 4, uint32_t seed = 7) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<float> u(0.0f, 1.0f);
  MapPackage p;
  p.metadata.package_id = "00112233445566778899aabbccddeeff";
  p.metadata.creation_time_unix_s = 1700000000;
  p.metadata.producer = "helimap test";
  p.metadata.dataset_name = "synthetic";
  p.metadata.source_image_count = static_cast<uint32_t>(num_images + 1);
  p.metadata.extra = {{"note", "every section filled"}, {"b", ""}};
  p.feature_config.extractor = "SURF";
  p.feature_config.equalization = "global_luma";
  p.feature_config.descriptor_type = DescriptorType::kFloat32;
  p.feature_config.descriptor_dim = 8;
  p.feature_config.parameters = {{"hessian_threshold", "6000"}, {"upright", "false"}};
  p.geo_frame.has_geo = true;
  p.geo_frame.ellipsoid = Ellipsoid::Mars();
  p.geo_frame.origin_lat_deg = 18.4;
  p.geo_frame.origin_lon_deg = 77.5;
  p.geo_frame.origin_alt_m = -2500;
  p.geo_frame.enu_from_map_scale = 1.01;
  p.geo_frame.enu_from_map_q = {std::cos(0.1), 0, 0, std::sin(0.1)};
  p.geo_frame.enu_from_map_t = {1, 2, 3};
  p.cameras.push_back(Camera{
      1, CameraModel::kOpenCV, 640, 480, {500, 501, 320.5, 240.5, 0.01, -0.002, 0.0001, 0.0002}});
  p.cameras.push_back(Camera{5, CameraModel::kSimpleRadial, 320, 240, {250, 160, 120, 0.03}});
  const size_t row_bytes = p.feature_config.DescriptorBytes();
  for (int i = 0; i < num_images; ++i) {
    MapImage image;
    image.image_id = static_cast<uint32_t>(10 + i);
    image.name = "img_" + std::to_string(i) + ".png";
    image.camera_id = i % 2 == 0 ? 1 : 5;
    const double a = 0.1 * i;
    image.cam_from_map_q = {std::cos(a), std::sin(a), 0, 0};
    image.cam_from_map_t = {0.5 * i, -1.0, 30.0};
    if (i % 2 == 0) image.capture_time_s = 100.0 + i;
    if (i != 1) image.gps_prior = GpsPrior{18.4 + 1e-5 * i, 77.5, -2470, 2.5, 5.0};
    for (int k = 0; k < keypoints_per_image; ++k) {
      Keypoint kp;
      kp.x = 0.5f + 600 * u(rng);
      kp.y = 0.5f + 400 * u(rng);
      kp.scale = 2 + 10 * u(rng);
      kp.orientation_deg = 360 * u(rng);
      kp.response = 1000 * u(rng);
      kp.octave = static_cast<int16_t>(k % 4);
      kp.class_id = k % 2 ? 1 : -1;
      image.keypoints.push_back(kp);
    }
    image.descriptors.resize(image.keypoints.size() * row_bytes);
    for (auto& b : image.descriptors) b = static_cast<uint8_t>(rng());
    p.images.push_back(std::move(image));
  }
  for (int l = 0; l < num_landmarks; ++l) {
    Landmark lm;
    lm.landmark_id = 1000 + 3 * static_cast<uint64_t>(l);
    lm.position = {10.0 * u(rng), 10.0 * u(rng), u(rng)};
    lm.color = {static_cast<uint8_t>(l * 40), 200, static_cast<uint8_t>(255 - l)};
    lm.mean_reprojection_error_px = 0.3f + 0.1f * l;
    // Keypoint l of each image observes landmark l (while keypoints last).
    for (int i = 0; i < num_images && i < 3; ++i) {
      if (l < keypoints_per_image) {
        lm.track.push_back(TrackElement{static_cast<uint32_t>(10 + i), static_cast<uint32_t>(l)});
        p.images[i].keypoints[l].landmark_id = lm.landmark_id;
      }
    }
    lm.descriptor.resize(row_bytes);
    for (auto& b : lm.descriptor) b = static_cast<uint8_t>(rng());
    p.landmarks.push_back(std::move(lm));
  }
  p.tile_grid = TileGrid{0.0, 0.0, 5.0, 5.0, 2, 2};
  for (uint32_t r = 0; r < 2; ++r) {
    for (uint32_t c = 0; c < 2; ++c) {
      if (r == 1 && c == 0) continue;  // One empty cell: tiles need not cover the grid.
      Tile t;
      t.col = c;
      t.row = r;
      for (int l = 0; l < num_landmarks; ++l) {
        const auto& pos = p.landmarks[l].position;
        if (static_cast<uint32_t>(pos[0] / 5.0) == c && static_cast<uint32_t>(pos[1] / 5.0) == r) {
          t.landmark_indices.push_back(static_cast<uint32_t>(l));
        }
      }
      for (const MapImage& image : p.images) t.image_ids.push_back(image.image_id);
      t.descriptor_encoding = "raw";
      t.codebook = {1, 2, 3};
      t.search_descriptors.assign(17 + r + c, static_cast<uint8_t>(c + 1));
      t.index_kind = "flann_kdtree";
      t.index_blob.assign(100 + 7 * c, static_cast<uint8_t>(r + 7));
      t.ortho_format = "png";
      t.ortho_patch.assign(33, 0x89);
      t.map_from_pixel = {0.05, 0, 5.0 * c, 0, -0.05, 5.0 * (r + 1)};
      p.tiles.push_back(std::move(t));
    }
  }
  ElevationModel e;
  e.origin_x_m = 0.25;
  e.origin_y_m = 0.25;
  e.cell_size_m = 0.5;
  e.num_cols = 4;
  e.num_rows = 3;
  for (int i = 0; i < 12; ++i) e.heights_m.push_back(0.1f * i);
  e.heights_m[5] = std::nanf("");
  p.elevation = e;
  return p;
}

// Recomputes every checksum (sections, table, header) so that a mutation passes the checksums and
// must be caught, if at all, by the structural checks.
inline void Reseal(std::string* bytes) {
  if (bytes->size() < sizeof(format::FileHeader)) return;
  format::FileHeader h;
  std::memcpy(&h, bytes->data(), sizeof(h));
  const uint64_t table_bytes = uint64_t{h.num_sections} * sizeof(format::SectionEntry);
  if (h.num_sections <= format::kMaxSections && h.section_table_offset <= bytes->size() &&
      table_bytes <= bytes->size() - h.section_table_offset) {
    auto* entries = reinterpret_cast<format::SectionEntry*>(&(*bytes)[h.section_table_offset]);
    for (uint32_t i = 0; i < h.num_sections; ++i) {
      format::SectionEntry e;
      std::memcpy(&e, &entries[i], sizeof(e));
      if (e.offset <= bytes->size() && e.size <= bytes->size() - e.offset) {
        e.checksum = Xxh3_64(bytes->data() + e.offset, e.size);
        std::memcpy(&entries[i], &e, sizeof(e));
      }
    }
    h.section_table_checksum = Xxh3_64(bytes->data() + h.section_table_offset, table_bytes);
  }
  h.header_checksum = Xxh3_64(&h, offsetof(format::FileHeader, header_checksum));
  std::memcpy(bytes->data(), &h, sizeof(h));
}

}  // namespace testing
}  // namespace featuredb
}  // namespace helimap
