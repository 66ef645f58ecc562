// Shared helpers of the colmap_io tests: a deterministic synthetic reconstruction, scratch folders
// and running the `colmap` binary headless.
#pragma once

#include <unistd.h>

#include <cmath>
#include <cstdint>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <random>
#include <sstream>
#include <string>

#include "colmap_io/model.h"

namespace helimap::colmap::testing {

// A fresh, empty scratch folder unique to this process and `tag`; removed by the destructor.
class ScratchDir {
 public:
  explicit ScratchDir(const std::string& tag) {
    path_ = (std::filesystem::temp_directory_path() /
             ("helimap_colmap_io_" + tag + "_" + std::to_string(::getpid())))
                .string();
    std::filesystem::remove_all(path_);
    std::filesystem::create_directories(path_);
  }
  ~ScratchDir() {
    std::error_code ec;
    std::filesystem::remove_all(path_, ec);
  }
  ScratchDir(const ScratchDir&) = delete;
  ScratchDir& operator=(const ScratchDir&) = delete;
  const std::string& path() const { return path_; }
  std::string operator/(const std::string& name) const { return path_ + "/" + name; }

 private:
  std::string path_;
};

// A self-consistent reconstruction: `num_cameras` cameras of different models, `num_images`
// images looking down from about 10 m, `num_points` points each seen in 2..4 images, plus
// some 2-D points without a 3-D point. Values use full double precision so that a round trip
// that loses a bit is noticed.
inline Reconstruction MakeSyntheticReconstruction(int num_cameras, int num_images, int num_points,
                                                  uint32_t seed = 7) {
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> u01(0.0, 1.0);
  Reconstruction rec;
  const CameraModelId models[] = {CameraModelId::kOpenCv, CameraModelId::kSimpleRadial,
                                  CameraModelId::kPinhole, CameraModelId::kFullOpenCv};
  for (int c = 0; c < num_cameras; ++c) {
    Camera cam;
    cam.camera_id = static_cast<uint32_t>(c + 1);
    cam.model_id = models[c % 4];
    cam.width = 1600 + c;
    cam.height = 1200 + c;
    for (int k = 0; k < CameraModelNumParams(cam.model_id); ++k) {
      cam.params.push_back(k < 2 ? 1000.0 + 100.0 * u01(rng) : u01(rng) * 1e-2);
    }
    rec.cameras[cam.camera_id] = cam;
  }
  for (int i = 0; i < num_images; ++i) {
    Image img;
    img.image_id = static_cast<uint32_t>(10 + 3 * i);  // Sparse ids on purpose.
    double q[4] = {1.0, 0.1 * (u01(rng) - 0.5), 0.1 * (u01(rng) - 0.5), u01(rng) - 0.5};
    const double n = std::sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]);
    for (int k = 0; k < 4; ++k) img.qvec[k] = q[k] / n;
    img.tvec = {u01(rng) * 20.0 - 10.0, u01(rng) * 20.0 - 10.0, 10.0 + u01(rng)};
    img.camera_id = static_cast<uint32_t>(1 + i % num_cameras);
    std::ostringstream name;
    name << "flight_a/" << i << ".png";
    img.name = name.str();
    // A few unobserved 2-D points first.
    for (int k = 0; k < 3; ++k) img.points2d.push_back({u01(rng) * 1600, u01(rng) * 1200, -1});
    rec.images[img.image_id] = img;
  }
  for (int p = 0; p < num_points; ++p) {
    Point3D pt;
    pt.point3d_id = 1 + 2 * p;
    pt.xyz = {u01(rng) * 50.0, u01(rng) * 50.0, u01(rng) * 2.0};
    pt.rgb = {static_cast<uint8_t>(rng() & 255), static_cast<uint8_t>(rng() & 255),
              static_cast<uint8_t>(rng() & 255)};
    pt.error = u01(rng);
    const int track_len = 2 + static_cast<int>(rng() % 3);
    for (int t = 0; t < track_len && t < num_images; ++t) {
      // Distinct images: consecutive indices starting at p.
      const int idx = (p + t) % num_images;
      auto it = rec.images.begin();
      std::advance(it, idx);
      Image& img = it->second;
      TrackElement e;
      e.image_id = img.image_id;
      e.point2d_idx = static_cast<uint32_t>(img.points2d.size());
      img.points2d.push_back({u01(rng) * 1600, u01(rng) * 1200, pt.point3d_id});
      pt.track.push_back(e);
    }
    rec.points3d[pt.point3d_id] = pt;
  }
  return rec;
}

// The colmap binary: $COLMAP_EXECUTABLE, else the first `colmap` on PATH; empty if none.
inline std::string FindColmap() {
  if (const char* env = std::getenv("COLMAP_EXECUTABLE"); env != nullptr && *env != '\0') {
    return std::filesystem::exists(env) ? env : "";
  }
  const char* path = std::getenv("PATH");
  if (path == nullptr) return "";
  std::stringstream ss(path);
  std::string dir;
  while (std::getline(ss, dir, ':')) {
    const std::filesystem::path candidate = std::filesystem::path(dir) / "colmap";
    if (::access(candidate.c_str(), X_OK) == 0) return candidate.string();
  }
  return "";
}

// Runs `colmap ARGS` headless with output captured in `log_path`; returns the exit code.
inline int RunColmap(const std::string& colmap, const std::string& args,
                     const std::string& log_path) {
  ::setenv("QT_QPA_PLATFORM", "offscreen", 1);
  const std::string cmd = "'" + colmap + "' " + args + " > '" + log_path + "' 2>&1";
  const int rc = std::system(cmd.c_str());
  return WIFEXITED(rc) ? WEXITSTATUS(rc) : -1;
}

// The last `max_chars` characters of a file, for assertion messages.
inline std::string Tail(const std::string& path, size_t max_chars = 2000) {
  std::ifstream in(path);
  std::stringstream ss;
  ss << in.rdbuf();
  const std::string s = ss.str();
  return s.size() > max_chars ? s.substr(s.size() - max_chars) : s;
}

}  // namespace helimap::colmap::testing
