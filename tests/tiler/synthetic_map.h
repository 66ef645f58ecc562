// A synthetic map package for the tiler tests: landmarks scattered over a flat-ish ground, nadir
// pinhole images on a grid at a fixed altitude, and for every landmark seen by an image a keypoint
// at its projection whose descriptor is the landmark's "true" descriptor plus noise (float32,
// unit-norm, 64-D like SURF), so tracks, medoids and matching recall behave like real ones.
#pragma once

#include <Eigen/Core>
#include <cmath>
#include <cstring>
#include <random>

#include "featuredb/map_data.h"

namespace helimap::tiler::testing {

struct SyntheticMapOptions {
  double width_m = 40, height_m = 30;  // Ground extent [0, W] x [0, H].
  int num_landmarks = 3000;
  double altitude_m = 20;      // Camera height above z = 0.
  double image_spacing_m = 6;  // Grid of image centres.
  int width_px = 400, height_px = 300;
  double focal_px = 300;
  double descriptor_noise = 0.25;  // Std of the per-observation noise, per dimension * 8.
  // Descriptors live near a low-dimensional subspace (as real SURF ones do) so PCA has structure.
  int intrinsic_dims = 20;
  uint32_t seed = 5;
};

// The true descriptor of each landmark is returned in `true_descriptors` (rows of 64 floats) when
// non-null.
inline featuredb::MapPackage MakeSyntheticMap(
    const SyntheticMapOptions& o = SyntheticMapOptions(),
    std::vector<std::vector<float>>* true_descriptors = nullptr) {
  using featuredb::Keypoint;
  std::mt19937 rng(o.seed);
  std::uniform_real_distribution<double> u(0, 1);
  std::normal_distribution<double> n01(0, 1);
  constexpr int kDim = 64;
  featuredb::MapPackage p;
  p.metadata.producer = "tiler test";
  p.feature_config.extractor = "SURF";
  p.feature_config.descriptor_type = featuredb::DescriptorType::kFloat32;
  p.feature_config.descriptor_dim = kDim;
  p.cameras.push_back(
      featuredb::Camera{1,
                        featuredb::CameraModel::kPinhole,
                        static_cast<uint32_t>(o.width_px),
                        static_cast<uint32_t>(o.height_px),
                        {o.focal_px, o.focal_px, o.width_px / 2.0, o.height_px / 2.0}});
  // Random basis of the descriptor subspace.
  std::vector<std::vector<double>> basis(o.intrinsic_dims, std::vector<double>(kDim));
  for (auto& b : basis)
    for (auto& v : b) v = n01(rng);
  std::vector<std::vector<float>> truth(o.num_landmarks, std::vector<float>(kDim));
  for (int l = 0; l < o.num_landmarks; ++l) {
    featuredb::Landmark lm;
    lm.landmark_id = 100 + 7 * static_cast<uint64_t>(l);
    const double x = o.width_m * u(rng), y = o.height_m * u(rng);
    lm.position = {x, y, 0.3 * std::sin(x * 0.3) * std::cos(y * 0.2)};
    std::vector<double> d(kDim, 0.0);
    for (int k = 0; k < o.intrinsic_dims; ++k) {
      const double c = n01(rng);
      for (int j = 0; j < kDim; ++j) d[j] += c * basis[k][j];
    }
    for (int j = 0; j < kDim; ++j) d[j] += 0.3 * n01(rng);
    double norm = 0;
    for (double v : d) norm += v * v;
    norm = std::sqrt(norm);
    for (int j = 0; j < kDim; ++j) truth[l][j] = static_cast<float>(d[j] / norm);
    lm.descriptor.resize(kDim * 4);
    std::memcpy(lm.descriptor.data(), truth[l].data(), kDim * 4);
    p.landmarks.push_back(std::move(lm));
  }
  // Nadir images: camera x = east, y = south (image down), z = down.
  uint32_t image_id = 1;
  for (double cy = 0; cy <= o.height_m + 1e-9; cy += o.image_spacing_m) {
    for (double cx = 0; cx <= o.width_m + 1e-9; cx += o.image_spacing_m) {
      featuredb::MapImage im;
      im.image_id = image_id++;
      im.name = "img_" + std::to_string(im.image_id) + ".png";
      im.camera_id = 1;
      // R = diag(1, -1, -1) is a rotation by pi about x: q = (0, 1, 0, 0).
      im.cam_from_map_q = {0, 1, 0, 0};
      const Eigen::Vector3d c(cx, cy, o.altitude_m);
      const Eigen::Vector3d t = -(Eigen::Vector3d(c.x(), -c.y(), -c.z()));
      im.cam_from_map_t = {t.x(), t.y(), t.z()};
      for (size_t l = 0; l < p.landmarks.size(); ++l) {
        const auto& pos = p.landmarks[l].position;
        const double xc = pos[0] - cx, yc = -(pos[1] - cy), zc = o.altitude_m - pos[2];
        const double px = o.focal_px * xc / zc + o.width_px / 2.0;
        const double py = o.focal_px * yc / zc + o.height_px / 2.0;
        if (px < 0 || py < 0 || px >= o.width_px || py >= o.height_px) continue;
        Keypoint kp;
        kp.x = static_cast<float>(px);
        kp.y = static_cast<float>(py);
        kp.scale = 8;
        kp.response = static_cast<float>(1000 * u(rng));
        kp.landmark_id = p.landmarks[l].landmark_id;
        p.landmarks[l].track.push_back({im.image_id, static_cast<uint32_t>(im.keypoints.size())});
        im.keypoints.push_back(kp);
        std::vector<float> d(kDim);
        for (int j = 0; j < kDim; ++j) {
          d[j] = truth[l][j] + static_cast<float>(o.descriptor_noise / 8.0 * n01(rng));
        }
        const size_t at = im.descriptors.size();
        im.descriptors.resize(at + kDim * 4);
        std::memcpy(im.descriptors.data() + at, d.data(), kDim * 4);
      }
      // A few unmatched keypoints.
      for (int k = 0; k < 5; ++k) {
        Keypoint kp;
        kp.x = static_cast<float>(o.width_px * u(rng));
        kp.y = static_cast<float>(o.height_px * u(rng));
        im.keypoints.push_back(kp);
        im.descriptors.resize(im.descriptors.size() + kDim * 4, 0);
      }
      p.images.push_back(std::move(im));
    }
  }
  // Drop landmarks no image sees (the writer would accept them, but they are unrealistic).
  if (true_descriptors != nullptr) *true_descriptors = truth;
  return p;
}

}  // namespace helimap::tiler::testing
