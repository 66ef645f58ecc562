// The map builder's picture of a reconstruction: camera positions and landmarks seen from above.
#pragma once

#include <Eigen/Core>
#include <array>
#include <cstdint>
#include <string>
#include <vector>

#include "base/status.h"

namespace helimap {
namespace mapbuilder {

// What the top view shows, all in one frame (metres when geo-registered; x right, y up).
struct TopViewInput {
  std::vector<Eigen::Vector3d> camera_centres;  // Registered cameras (drawn as red dots joined
                                                // in order: the flight path).
  std::vector<Eigen::Vector3d> gps_positions;   // Optional GPS positions (blue crosses), with
                                                // a line to the matching camera centre when the
                                                // counts agree.
  std::vector<Eigen::Vector3d> points;          // Landmarks (drawn in their colour, or grey).
  std::vector<std::array<uint8_t, 3>> colors;   // RGB per point; may be empty.
  std::string title;                            // Drawn at the top left.
};

// Renders the top view into a PNG of `size_px` on its longer side (axes equal, 5% margin, a scale
// bar), written atomically. InvalidArgument when there is nothing to draw.
Status WriteTopViewPng(const TopViewInput& input, const std::string& path, int size_px = 1200);

}  // namespace mapbuilder
}  // namespace helimap
