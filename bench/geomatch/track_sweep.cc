// Parameter sweep of the flight-video tracker (papers/000, section IV) on a simulated flight over a
// simulated orbital image with ground truth. For each setting it prints the failure rate, the
// position error of the localized frames (median and 90th percentile, orbital pixels), the share
// of all frames within 2 orbital pixels and the time per frame, beside SIFT, so that the
// trade-offs the paper shows in pictures (Hessian threshold, k of the min-distance filter, RANSAC
// threshold, histogram equalization) become numbers.
//
//   track_sweep [--preset small|yard] [--seed N] [--orbital-gsd 0.04] [--video-scale 0.5]
//               [--fps 1] [--max-frames N] [--terrain rich|poor|repetitive] [--quick]
#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <iostream>
#include <map>
#include <string>
#include <vector>

#include "base/cli.h"
#include "base/logging.h"
#include "geomatch/tracking.h"
#include "tests/geomatch/sim_flight.h"

namespace helimap::geomatch {
namespace {

struct Setting {
  std::string name;
  TrackerOptions options;
};

double Percentile(std::vector<double> v, double q) {
  if (v.empty()) return NAN;
  std::sort(v.begin(), v.end());
  const size_t i = std::min(v.size() - 1, static_cast<size_t>(std::floor(q * (v.size() - 1))));
  return v[i];
}

int Run(int argc, const char* const* argv) {
  ArgParser args("track_sweep", "Sweeps the tracker's parameters on a simulated flight.");
  args.AddOption("preset", "simulator preset", "small");
  args.AddOption("terrain", "rich|poor|repetitive", "rich");
  args.AddOption("seed", "scene seed", "7");
  args.AddOption("orbital-gsd", "orbital GSD, m/pixel", "0.04");
  args.AddOption("video-scale", "video frame scale of the still camera", "0.5");
  args.AddOption("fps", "video frames per second", "1");
  args.AddOption("max-frames", "frames used (0 = all)", "0");
  args.AddFlag("quick", "only the default, SIFT and the RANSAC sweep");
  args.AddOption("settings", "run only the first N settings (0 = all)", "0");
  args.AddFlag("verbose", "print every frame of the default setting");
  if (Status s = args.Parse(argc, argv); !s.ok()) return ExitWithError("track_sweep", s);
  if (args.help_requested()) {
    std::cout << args.Help();
    return 0;
  }
  testing::SimFlightOptions fo;
  fo.preset = args.Get("preset");
  auto terrain = sim::ParseTerrainType(args.Get("terrain"));
  auto seed = args.GetInt("seed");
  auto gsd = args.GetDouble("orbital-gsd");
  auto scale = args.GetDouble("video-scale");
  auto fps = args.GetDouble("fps");
  auto max_frames = args.GetInt("max-frames");
  for (const Status& s : {terrain.status(), seed.status(), gsd.status(), scale.status(),
                          fps.status(), max_frames.status()}) {
    if (!s.ok()) return ExitWithError("track_sweep", s);
  }
  fo.terrain = *terrain;
  fo.seed = static_cast<uint64_t>(*seed);
  fo.orbital_gsd_m = *gsd;
  fo.video_scale = *scale;
  fo.video_fps = *fps;
  fo.max_frames = static_cast<int>(*max_frames);
  SetMinLogLevel(LogLevel::kWarning);
  auto flight = testing::MakeSimFlight(fo);
  if (!flight.ok()) return ExitWithError("track_sweep", flight.status());
  std::printf("flight: preset %s, %zu frames of %dx%d, orbital %dx%d at %.3f m/px\n\n",
              fo.preset.c_str(), flight->frames.size(),
              flight->frames.empty() ? 0 : flight->frames[0].cols,
              flight->frames.empty() ? 0 : flight->frames[0].rows, flight->orbital.cols,
              flight->orbital.rows, fo.orbital_gsd_m);

  std::vector<Setting> settings;
  const TrackerOptions def;
  settings.push_back({"default (SURF 6000, eq, k=2, ransac 3)", def});
  for (int mf : {300, 1000}) {
    TrackerOptions o = def;
    o.min_features = mf;
    settings.push_back({"adaptive threshold, min " + std::to_string(mf) + " features", o});
  }
  {
    TrackerOptions o = def;
    o.detector = features::FeatureType::kSift;
    settings.push_back({"SIFT, otherwise default", o});
  }
  for (double ms : {1.0, 1.5, 3.0}) {
    TrackerOptions o = def;
    o.map_scale = ms;
    char name[64];
    std::snprintf(name, sizeof(name), "map scale %.1f", ms);
    settings.push_back({name, o});
  }
  for (double fs : {0.75, 1.5, 2.0}) {
    TrackerOptions o = def;
    o.frame_scale = fs;
    char name[64];
    std::snprintf(name, sizeof(name), "frame scale %.2f", fs);
    settings.push_back({name, o});
  }
  {
    TrackerOptions o = def;
    o.orientation_scale_vote = false;
    settings.push_back({"no orientation/scale vote", o});
  }
  if (!args.Flag("quick")) {
    for (double hess : {400.0, 2000.0, 4000.0, 10000.0}) {
      TrackerOptions o = def;
      o.hessian_threshold = hess;
      settings.push_back({"hessian " + std::to_string(static_cast<int>(hess)), o});
    }
    {
      TrackerOptions o = def;
      o.equalize = false;
      settings.push_back({"no equalization", o});
    }
    for (double k : {1.5, 3.0, 5.0}) {
      TrackerOptions o = def;
      o.min_distance_factor = k;
      char name[64];
      std::snprintf(name, sizeof(name), "k = %.1f", k);
      settings.push_back({name, o});
    }
    {
      TrackerOptions o = def;
      o.min_distance_floor = 0.0;
      settings.push_back({"k = 2, no floor (paper's exact rule)", o});
    }
    {
      TrackerOptions o = def;
      o.filter = MatchFilter::kRatio;
      settings.push_back({"ratio test 0.8 instead of k", o});
    }
  }
  for (double th : {1.0, 10.0, 20.0, 50.0}) {
    TrackerOptions o = def;
    o.ransac_threshold_px = th;
    settings.push_back({"ransac " + std::to_string(static_cast<int>(th)) + " px", o});
  }

  if (auto n = args.GetInt("settings");
      n.ok() && *n > 0 && *n < static_cast<long long>(settings.size())) {
    settings.resize(static_cast<size_t>(*n));
  }
  std::printf("%-40s %7s %8s %8s %9s %9s %9s %8s %8s %8s  %s\n", "setting", "frames", "failed%",
              "med_err", "p90_err", "within2%", "ms/frame", "map_feat", "frm_feat", "inliers",
              "main failure");
  for (const Setting& s : settings) {
    auto tracker = MapImageTracker::Create(flight->orbital, s.options);
    if (!tracker.ok()) {
      std::printf("%-40s  map: %s\n", s.name.c_str(), tracker.status().ToString().c_str());
      continue;
    }
    int failed = 0, within = 0;
    std::vector<double> errors;
    std::map<std::string, int> reasons;
    double inliers = 0, frame_features = 0;
    const auto t0 = std::chrono::steady_clock::now();
    for (size_t i = 0; i < flight->frames.size(); ++i) {
      const FrameResult r = tracker->Track(flight->frames[i], static_cast<int>(i));
      frame_features += r.num_frame_features;
      if (args.Flag("verbose") && &s == &settings[0]) {
        std::printf(
            "  frame %2zu: %-22s feat %4d match %4d inl %4d pos (%.1f, %.1f) truth (%.1f, "
            "%.1f) %s\n",
            i, TrackFailureName(r.failure), r.num_frame_features, r.num_matches, r.num_inliers,
            r.position_px.x, r.position_px.y, flight->truth_px[i].x, flight->truth_px[i].y,
            r.message.c_str());
      }
      if (!r.success) {
        ++failed;
        ++reasons[TrackFailureName(r.failure)];
        continue;
      }
      const double e = std::hypot(r.position_px.x - flight->truth_px[i].x,
                                  r.position_px.y - flight->truth_px[i].y);
      errors.push_back(e);
      inliers += r.num_inliers;
      within += e <= 2.0 ? 1 : 0;
    }
    const double ms =
        std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
    const double n = static_cast<double>(flight->frames.size());
    std::string top;
    for (const auto& [reason, count] : reasons) {
      if (top.empty() || count > reasons[top]) top = reason;
    }
    std::printf("%-40s %7zu %8.1f %8.2f %9.2f %9.1f %9.1f %8d %8.0f %8.1f  %s\n", s.name.c_str(),
                flight->frames.size(), 100.0 * failed / n, Percentile(errors, 0.5),
                Percentile(errors, 0.9), 100.0 * within / n, ms / n, tracker->num_map_features(),
                frame_features / n, errors.empty() ? 0.0 : inliers / errors.size(),
                top.empty() ? "-" : top.c_str());
  }
  std::printf("\nerrors in orbital pixels (%.3f m); within2%% counts failed frames as misses\n",
              fo.orbital_gsd_m);
  return 0;
}

}  // namespace
}  // namespace helimap::geomatch

int main(int argc, char** argv) {
  return helimap::RunCli("track_sweep", [&]() { return helimap::geomatch::Run(argc, argv); });
}
