// File readers and writers around the rover localizer, kept out of the rover library itself
// (they need JSON and image decoding): cameras.json, mount.json, odometry.csv, query images, and
// the track CSV and belief plot of `localizer sequence`.
#pragma once

#include <opencv2/core.hpp>
#include <string>
#include <vector>

#include "base/status.h"
#include "localizer/geometry.h"
#include "localizer/particle_filter.h"

namespace helimap {
namespace localizer {

// Reads cameras.json: {"model":"OPENCV","width":W,"height":H,"params":[...]} (COLMAP convention).
Expected<CameraIntrinsics> ReadCameraJson(const std::string& path);

// Reads mount.json: {"height_m":..,"pitch_down_deg":..[,"forward_m":..]}.
Expected<CameraMount> ReadMountJson(const std::string& path);

// One row of odometry.csv: `step,time_s,dx_m,dy_m,dheading_rad`.
struct OdometryRow {
  int step = 0;
  double time_s = 0.0;
  OdometryIncrement u;
};
// Reads odometry.csv (header required); errors name the file and the line.
Expected<std::vector<OdometryRow>> ReadOdometryCsv(const std::string& path);

// One row of path.csv (`step,time_s,x_m,y_m,z_m,heading_rad,slip`), the simulator's truth.
struct TruthRow {
  int step = 0;
  Pose2 pose;
};
Expected<std::vector<TruthRow>> ReadPathCsv(const std::string& path);

// Loads an image as 8-bit BGR; NotFound / InvalidArgument naming the file.
Expected<cv::Mat> ReadImage(const std::string& path);

// The sorted *.png / *.jpg files of a directory.
Expected<std::vector<std::string>> ListImages(const std::string& dir);

}  // namespace localizer
}  // namespace helimap
