// Opens a map package with 1 000 000 landmarks and 128-byte descriptors and touches every landmark
// (position, colour, track length, all descriptor bytes), and reads the same data from COLMAP's
// files (points3D.bin + images.bin + cameras.bin via colmap_io, descriptors from database.db via
// colmap_io's SQLite reader). Each measurement runs in a fresh child process so that its peak
// resident memory (ru_maxrss) is its own. The files are in the page cache (warm) after the first
// run; a cold-cache figure needs `echo 3 > /proc/sys/vm/drop_caches` as root between runs.
#include <sys/resource.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <functional>
#include <random>
#include <string>
#include <vector>

#include "base/cli.h"
#include "colmap_io/database.h"
#include "colmap_io/model.h"
#include "featuredb/package_reader.h"
#include "featuredb/package_writer.h"

namespace helimap {
namespace {

namespace fs = std::filesystem;
using featuredb::PackageReader;

constexpr int kDim = 128;

double Now() {
  return std::chrono::duration<double>(std::chrono::steady_clock::now().time_since_epoch()).count();
}

// Each landmark l is seen by images (l mod M) and (l+1 mod M); keypoints are assigned in order.
struct Layout {
  int num_landmarks;
  int num_images;
};

void Build(const Layout& layout, const std::string& pkg, const std::string& model_dir,
           const std::string& db_path) {
  std::mt19937 rng(1);
  featuredb::MapPackage p;
  p.metadata.producer = "bench_featuredb";
  p.feature_config.extractor = "SIFT";
  p.feature_config.descriptor_type = featuredb::DescriptorType::kUint8;
  p.feature_config.descriptor_dim = kDim;
  p.cameras.push_back({1, featuredb::CameraModel::kPinhole, 1600, 1200, {1000, 1000, 800, 600}});
  colmap::Reconstruction rec;
  rec.cameras[1] =
      colmap::Camera{1, colmap::CameraModelId::kPinhole, 1600, 1200, {1000, 1000, 800, 600}};
  p.images.resize(layout.num_images);
  for (int i = 0; i < layout.num_images; ++i) {
    auto& image = p.images[i];
    image.image_id = static_cast<uint32_t>(i + 1);
    image.name = "img_" + std::to_string(i) + ".jpg";
    image.camera_id = 1;
    image.cam_from_map_t = {0.1 * i, 0, 50};
  }
  p.landmarks.resize(layout.num_landmarks);
  for (int l = 0; l < layout.num_landmarks; ++l) {
    auto& lm = p.landmarks[l];
    lm.landmark_id = static_cast<uint64_t>(l + 1);
    lm.position = {double(rng() % 100000) / 100, double(rng() % 100000) / 100, 0.5};
    lm.color = {100, 120, 140};
    lm.mean_reprojection_error_px = 0.7f;
    lm.descriptor.resize(kDim);
    for (auto& b : lm.descriptor) b = static_cast<uint8_t>(rng());
    for (int k = 0; k < 2; ++k) {
      auto& image = p.images[(l + k) % layout.num_images];
      featuredb::Keypoint kp;
      kp.x = float(rng() % 1600) + 0.5f;
      kp.y = float(rng() % 1200) + 0.5f;
      kp.scale = 3;
      kp.landmark_id = lm.landmark_id;
      lm.track.push_back({image.image_id, static_cast<uint32_t>(image.keypoints.size())});
      image.keypoints.push_back(kp);
      image.descriptors.insert(image.descriptors.end(), lm.descriptor.begin(), lm.descriptor.end());
    }
  }
  featuredb::WriteOptions o;
  o.package_id = "0123456789abcdef0123456789abcdef";
  o.creation_time_unix_s = 0;
  auto written = featuredb::WritePackage(p, pkg, o);
  if (!written.ok()) {
    std::fprintf(stderr, "%s\n", written.status().ToString().c_str());
    std::exit(1);
  }

  // The same data as COLMAP holds it.
  for (const auto& image : p.images) {
    colmap::Image ci;
    ci.image_id = image.image_id;
    ci.camera_id = 1;
    ci.name = image.name;
    ci.tvec = image.cam_from_map_t;
    for (const auto& kp : image.keypoints) {
      ci.points2d.push_back({kp.x, kp.y, static_cast<int64_t>(kp.landmark_id)});
    }
    rec.images[ci.image_id] = std::move(ci);
  }
  for (const auto& lm : p.landmarks) {
    colmap::Point3D pt;
    pt.point3d_id = static_cast<int64_t>(lm.landmark_id);
    pt.xyz = lm.position;
    pt.rgb = lm.color;
    pt.error = lm.mean_reprojection_error_px;
    for (const auto& e : lm.track) pt.track.push_back({e.image_id, e.keypoint_index});
    rec.points3d[pt.point3d_id] = std::move(pt);
  }
  if (Status s = colmap::WriteBinaryModel(rec, model_dir); !s.ok()) {
    std::fprintf(stderr, "%s\n", s.ToString().c_str());
    std::exit(1);
  }
  fs::remove(db_path);
  auto db = colmap::Database::Create(db_path);
  if (!db.ok()) std::exit(1);
  (void)db->BeginTransaction();
  colmap::Camera cam = rec.cameras[1];
  (void)db->AddCamera(cam);
  for (const auto& image : p.images) {
    colmap::DatabaseImage di;
    di.image_id = image.image_id;
    di.name = image.name;
    di.camera_id = 1;
    (void)db->AddImage(di);
    colmap::KeypointMatrix k;
    k.rows = static_cast<uint32_t>(image.keypoints.size());
    k.cols = 4;
    for (const auto& kp : image.keypoints) {
      k.data.insert(k.data.end(), {kp.x, kp.y, kp.scale, 0.f});
    }
    (void)db->WriteKeypoints(image.image_id, k);
    colmap::DescriptorMatrix d;
    d.rows = k.rows;
    d.cols = kDim;
    d.data = image.descriptors;
    (void)db->WriteDescriptors(image.image_id, d);
  }
  (void)db->CommitTransaction();
}

// Runs `body` in a child; returns {seconds reported by the child, peak RSS in MiB}.
std::pair<double, double> Measure(const std::function<double()>& body) {
  int fds[2];
  if (::pipe(fds) != 0) std::exit(1);
  const pid_t pid = ::fork();
  if (pid == 0) {
    ::close(fds[0]);
    const double seconds = body();
    (void)!::write(fds[1], &seconds, sizeof(seconds));
    ::_exit(0);
  }
  ::close(fds[1]);
  double seconds = -1;
  (void)!::read(fds[0], &seconds, sizeof(seconds));
  ::close(fds[0]);
  int status = 0;
  struct rusage usage {};
  ::wait4(pid, &status, 0, &usage);
  return {seconds, usage.ru_maxrss / 1024.0};
}

volatile uint64_t g_sink;

uint64_t SumBytes(const uint8_t* data, size_t n) {
  uint64_t s = 0;
  for (size_t i = 0; i + 8 <= n; i += 8) {
    uint64_t w;
    std::memcpy(&w, data + i, 8);
    s += w;
  }
  return s;
}

double TouchPackage(const std::string& pkg, bool verify, bool open_only) {
  const double t0 = Now();
  PackageReader::Options o;
  o.verify_checksums = verify;
  auto reader = PackageReader::Open(pkg, o);
  if (!reader.ok()) std::exit(2);
  if (open_only) return Now() - t0;
  auto landmarks = reader->Landmarks();
  auto rows = reader->LandmarkDescriptors();
  if (!landmarks.ok() || !rows.ok()) std::exit(3);
  uint64_t s = 0;
  for (size_t i = 0; i < landmarks->size(); ++i) {
    const auto& r = (*landmarks)[i];
    s += static_cast<uint64_t>(r.position[0] * 100) + r.color[0] + r.track_size;
    s += SumBytes(rows->Row(i), rows->row_bytes);
  }
  g_sink = s;
  return Now() - t0;
}

double ReadAllPackage(const std::string& pkg) {
  const double t0 = Now();
  auto reader = PackageReader::Open(pkg);
  if (!reader.ok()) std::exit(2);
  auto all = reader->ReadAll();
  if (!all.ok()) std::exit(3);
  g_sink = all->landmarks.size();
  return Now() - t0;
}

// COLMAP: read the model, then the descriptors of every image, then pick each point's descriptor
// (its first track element's keypoint) and touch the same fields.
double TouchColmap(const std::string& model_dir, const std::string& db_path) {
  const double t0 = Now();
  auto rec = colmap::ReadBinaryModel(model_dir);
  if (!rec.ok()) std::exit(4);
  auto db = colmap::Database::Open(db_path, /*read_only=*/true);
  if (!db.ok()) std::exit(5);
  std::map<uint32_t, colmap::DescriptorMatrix> descriptors;
  for (const auto& [id, image] : rec->images) {
    auto d = db->ReadDescriptors(id);
    if (!d.ok()) std::exit(6);
    descriptors[id] = std::move(*d);
  }
  uint64_t s = 0;
  for (const auto& [id, p] : rec->points3d) {
    s += static_cast<uint64_t>(p.xyz[0] * 100) + p.rgb[0] + p.track.size();
    const auto& e = p.track.front();
    const auto& d = descriptors.at(e.image_id);
    s += SumBytes(d.data.data() + size_t{e.point2d_idx} * d.cols, d.cols);
  }
  g_sink = s;
  return Now() - t0;
}

int Main(int argc, char** argv) {
  ArgParser args("bench_featuredb", "Package open+touch vs COLMAP database.db + model read.");
  args.AddOption("landmarks", "number of landmarks", "1000000");
  args.AddOption("images", "number of images", "200");
  args.AddOption("dir", "scratch directory", "/tmp/featuredb_bench");
  args.AddOption("repeats", "runs per measurement (best is printed)", "3");
  if (Status s = args.Parse(argc, argv); !s.ok()) return ExitWithError("bench_featuredb", s);
  if (args.help_requested()) {
    std::printf("%s", args.Help().c_str());
    return 0;
  }
  const Layout layout{static_cast<int>(args.GetInt("landmarks").value()),
                      static_cast<int>(args.GetInt("images").value())};
  const int repeats = static_cast<int>(args.GetInt("repeats").value());
  const std::string dir = args.Get("dir");
  fs::create_directories(dir);
  const std::string pkg = dir + "/map.hmap", model = dir + "/sparse", db = dir + "/database.db";
  fs::create_directories(model);
  std::printf("building %d landmarks, %d images, %d-byte descriptors in %s ...\n",
              layout.num_landmarks, layout.num_images, kDim, dir.c_str());
  std::fflush(stdout);
  const double tb = Now();
  Measure([&] {
    Build(layout, pkg, model, db);
    return 0.0;
  });
  std::printf("built in %.1f s; package %.1f MiB, database.db %.1f MiB, model %.1f MiB\n\n",
              Now() - tb, fs::file_size(pkg) / 1048576.0, fs::file_size(db) / 1048576.0,
              (fs::file_size(model + "/points3D.bin") + fs::file_size(model + "/images.bin") +
               fs::file_size(model + "/cameras.bin")) /
                  1048576.0);

  struct Row {
    const char* name;
    std::function<double()> body;
  };
  const std::vector<Row> rows = {
      {"hmap: Open() only (header + table + META)", [&] { return TouchPackage(pkg, true, true); }},
      {"hmap: open + touch all, checksums on", [&] { return TouchPackage(pkg, true, false); }},
      {"hmap: open + touch all, checksums off", [&] { return TouchPackage(pkg, false, false); }},
      {"hmap: ReadAll() into MapPackage (copies)", [&] { return ReadAllPackage(pkg); }},
      {"COLMAP: model .bin + database.db descriptors", [&] { return TouchColmap(model, db); }},
  };
  std::vector<double> best(rows.size(), 1e30);
  std::vector<double> rss(rows.size(), 0);
  for (int r = 0; r < repeats; ++r) {
    for (size_t i = 0; i < rows.size(); ++i) {
      const auto [seconds, mib] = Measure(rows[i].body);
      best[i] = std::min(best[i], seconds);
      rss[i] = std::max(rss[i], mib);
    }
  }
  std::printf("%-46s %12s %14s %10s\n", "what (warm page cache, best of runs)", "time [ms]",
              "peak RSS [MiB]", "vs COLMAP");
  for (size_t i = 0; i < rows.size(); ++i) {
    std::printf("%-46s %12.1f %14.1f %9.1fx\n", rows[i].name, best[i] * 1e3, rss[i],
                best.back() / best[i]);
  }
  return 0;
}

}  // namespace
}  // namespace helimap

int main(int argc, char** argv) {
  return helimap::RunCli("bench_featuredb", [&] { return helimap::Main(argc, argv); });
}
