// Reader micro-benchmark: database.db keypoints + descriptors and a sparse model (binary, text),
// at the scale of the caliterra survey (75 images, ~8000 SIFT-like features each, ~45 000
// points). Builds its own synthetic data in a temporary folder and prints one table.
//   bench_colmap_io [--images 75] [--features 8000] [--points 45000]
#include <unistd.h>

#include <chrono>
#include <cstdio>
#include <filesystem>
#include <functional>
#include <random>
#include <string>

#include "base/cli.h"
#include "colmap_io/database.h"
#include "colmap_io/model.h"

namespace helimap::colmap {
namespace {

double TimeBestOfS(int repeats, const std::function<void()>& body) {
  double best = 1e300;
  for (int r = 0; r < repeats; ++r) {
    const auto t0 = std::chrono::steady_clock::now();
    body();
    best = std::min(best,
                    std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count());
  }
  return best;
}

Reconstruction MakeModel(int num_images, int num_points, int features) {
  std::mt19937_64 rng(1);
  std::uniform_real_distribution<double> u(0.0, 1.0);
  Reconstruction rec;
  rec.cameras[1] =
      Camera{1, CameraModelId::kOpenCv, 1600, 1200, {1200, 1200, 800, 600, -0.01, 0.001, 0.0, 0.0}};
  for (int i = 0; i < num_images; ++i) {
    Image img;
    img.image_id = static_cast<uint32_t>(i + 1);
    img.camera_id = 1;
    img.tvec = {u(rng), u(rng), 100.0};
    img.name = std::to_string(i) + ".png";
    img.points2d.resize(features);
    for (auto& p : img.points2d) p = {u(rng) * 1600, u(rng) * 1200, kInvalidPoint3DId};
    rec.images[img.image_id] = std::move(img);
  }
  std::vector<uint32_t> next(num_images + 1, 0);
  for (int p = 0; p < num_points; ++p) {
    Point3D pt;
    pt.point3d_id = p + 1;
    pt.xyz = {u(rng) * 100, u(rng) * 100, u(rng)};
    pt.error = u(rng);
    for (int t = 0; t < 4; ++t) {
      const uint32_t id = static_cast<uint32_t>((p + t) % num_images + 1);
      if (next[id] >= static_cast<uint32_t>(features)) continue;
      const uint32_t idx = next[id]++;
      rec.images[id].points2d[idx].point3d_id = pt.point3d_id;
      pt.track.push_back({id, idx});
    }
    rec.points3d[pt.point3d_id] = std::move(pt);
  }
  return rec;
}

int Main(int argc, char** argv) {
  ArgParser args("bench_colmap_io", "Times the COLMAP database and model readers.");
  args.AddOption("images", "number of images", "75");
  args.AddOption("features", "keypoints per image", "8000");
  args.AddOption("points", "3-D points in the model", "45000");
  if (Status s = args.Parse(argc, argv); !s.ok()) return ExitWithError("bench_colmap_io", s);
  if (args.help_requested()) {
    std::printf("%s", args.Help().c_str());
    return 0;
  }
  const int num_images = static_cast<int>(*args.GetInt("images"));
  const int features = static_cast<int>(*args.GetInt("features"));
  const int num_points = static_cast<int>(*args.GetInt("points"));
  const std::string dir = (std::filesystem::temp_directory_path() /
                           ("helimap_bench_colmap_io_" + std::to_string(::getpid())))
                              .string();
  std::filesystem::remove_all(dir);
  std::filesystem::create_directories(dir);

  // One keypoint and one descriptor matrix, written for every image (content does not matter).
  std::mt19937 rng(2);
  KeypointMatrix kp{static_cast<uint32_t>(features), 6,
                    std::vector<float>(static_cast<size_t>(features) * 6)};
  for (float& v : kp.data) v = static_cast<float>(rng() % 1600);
  DescriptorMatrix d{static_cast<uint32_t>(features), 128,
                     std::vector<uint8_t>(static_cast<size_t>(features) * 128)};
  for (uint8_t& v : d.data) v = static_cast<uint8_t>(rng());
  const std::string db_path = dir + "/database.db";
  const double write_db_s = TimeBestOfS(1, [&] {
    auto db = Database::Create(db_path);
    if (!db.ok()) std::abort();
    (void)db->BeginTransaction();
    const uint32_t cam =
        *db->AddCamera(Camera{0, CameraModelId::kSimpleRadial, 1600, 1200, {1200, 800, 600, 0.0}});
    for (int i = 0; i < num_images; ++i) {
      DatabaseImage im;
      im.name = std::to_string(i) + ".png";
      im.camera_id = cam;
      const uint32_t id = *db->AddImage(im);
      if (!db->WriteKeypoints(id, kp).ok() || !db->WriteDescriptors(id, d).ok()) std::abort();
    }
    if (!db->CommitTransaction().ok()) std::abort();
  });
  auto db = Database::Open(db_path, /*read_only=*/true);
  if (!db.ok()) return ExitWithError("bench_colmap_io", db.status());
  uint64_t checksum = 0;
  const double read_kp_s = TimeBestOfS(3, [&] {
    for (int i = 1; i <= num_images; ++i) checksum += db->ReadKeypoints(i)->rows;
  });
  const double read_desc_s = TimeBestOfS(3, [&] {
    for (int i = 1; i <= num_images; ++i) checksum += db->ReadDescriptors(i)->rows;
  });

  const Reconstruction rec = MakeModel(num_images, num_points, features);
  const double write_bin_s =
      TimeBestOfS(3, [&] { (void)WriteBinaryModel(rec, dir + "/sparse/0"); });
  const double read_bin_s = TimeBestOfS(3, [&] {
    auto r = ReadBinaryModel(dir + "/sparse/0");
    if (!r.ok()) std::abort();
    checksum += r->points3d.size();
  });
  const double write_txt_s = TimeBestOfS(1, [&] { (void)WriteTextModel(rec, dir + "/txt"); });
  const double read_txt_s = TimeBestOfS(1, [&] {
    auto r = ReadTextModel(dir + "/txt");
    if (!r.ok()) std::abort();
    checksum += r->points3d.size();
  });
  const double db_mb = std::filesystem::file_size(db_path) / 1e6;
  const double bin_mb = (std::filesystem::file_size(dir + "/sparse/0/images.bin") +
                         std::filesystem::file_size(dir + "/sparse/0/points3D.bin")) /
                        1e6;
  const double txt_mb = (std::filesystem::file_size(dir + "/txt/images.txt") +
                         std::filesystem::file_size(dir + "/txt/points3D.txt")) /
                        1e6;
  std::printf("colmap_io readers: %d images x %d features, %d points (checksum %llu)\n", num_images,
              features, num_points, static_cast<unsigned long long>(checksum));
  std::printf("%-40s %10s %10s %10s\n", "step", "time_ms", "size_MB", "MB/s");
  auto row = [](const char* name, double s, double mb) {
    std::printf("%-40s %10.1f %10.1f %10.0f\n", name, s * 1e3, mb, mb / s);
  };
  const double kp_mb = num_images * static_cast<double>(features) * 6 * 4 / 1e6;
  const double desc_mb = num_images * static_cast<double>(features) * 128 / 1e6;
  row("database: write all (1 transaction)", write_db_s, db_mb);
  row("database: read keypoints, all images", read_kp_s, kp_mb);
  row("database: read descriptors, all images", read_desc_s, desc_mb);
  row("model: WriteBinaryModel", write_bin_s, bin_mb);
  row("model: ReadBinaryModel (+validate)", read_bin_s, bin_mb);
  row("model: WriteTextModel", write_txt_s, txt_mb);
  row("model: ReadTextModel (+validate)", read_txt_s, txt_mb);
  std::filesystem::remove_all(dir);
  return 0;
}

}  // namespace
}  // namespace helimap::colmap

int main(int argc, char** argv) {
  return helimap::RunCli("bench_colmap_io", [&] { return helimap::colmap::Main(argc, argv); });
}
