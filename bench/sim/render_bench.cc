// Simulator timings: terrain generation, shadow map, and perspective frames (aerial nadir and rover
// mast views) at several sizes, with 1 thread and with all threads. Prints a table.
#include <chrono>
#include <cstdio>
#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>

#include "sim/render.h"
#include "sim/scenario.h"
#include "sim/terrain.h"

using namespace helimap::sim;

namespace {
double Now() {
  return std::chrono::duration<double>(std::chrono::steady_clock::now().time_since_epoch()).count();
}
}  // namespace

int main(int argc, char** argv) {
  const double extent = argc > 1 ? std::atof(argv[1]) : 22.0;
  Terrain::Options to;
  to.width_m = to.height_m = extent;
  double t0 = Now();
  auto terrain = Terrain::Generate(to);
  if (!terrain.ok()) {
    std::fprintf(stderr, "%s\n", terrain.status().ToString().c_str());
    return 1;
  }
  const double t_terrain = Now() - t0;
  t0 = Now();
  ShadowMap shadow = ShadowMap::Compute(*terrain, SunAngles{});
  const double t_shadow = Now() - t0;
  std::printf(
      "terrain %.0fx%.0f m, %dx%d vertices, %zu rocks: generate %.2f s, shadow map %.2f s (%d "
      "threads)\n",
      extent, extent, terrain->nx(), terrain->ny(), terrain->rocks().size(), t_terrain, t_shadow,
      cv::getNumThreads());
  std::printf("%-8s %-10s %-4s %-8s %10s\n", "view", "size", "ss", "threads", "s/frame");
  CameraModel cam;
  const Pose aerial = Pose::FromCentreAndRotation(
      Eigen::Vector3d(extent / 2, extent / 2, 5.0),
      LookRotation(-Eigen::Vector3d::UnitZ(), Eigen::Vector3d::UnitY()));
  const Pose rover = RoverCameraPose(extent / 2, extent / 2,
                                     terrain->HeightAt(extent / 2, extent / 2), 0.7, 1.2, 45.0);
  const int max_threads = cv::getNumThreads();
  for (int threads : {1, max_threads}) {
    cv::setNumThreads(threads);
    for (int ss : {1, 2}) {
      for (const auto& [name, pose] :
           {std::make_pair("aerial", aerial), std::make_pair("rover", rover)}) {
        RenderOptions ro;
        ro.samples_per_axis = ss;
        const int reps = 2;
        t0 = Now();
        RenderResult r;
        for (int k = 0; k < reps; ++k) r = RenderPerspective(*terrain, shadow, cam, pose, ro, k);
        const double dt = (Now() - t0) / reps;
        std::printf("%-8s %4dx%-5d %-4d %-8d %10.3f\n", name, cam.width, cam.height, ss, threads,
                    dt);
        if (threads == 1 && ss == 1)
          cv::imwrite(std::string("/tmp/bench_") + name + ".png", r.image);
      }
    }
  }
  return 0;
}
