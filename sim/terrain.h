// A procedural Mars-yard terrain: a heightfield with fractal relief, craters, rocks of many sizes
// and sand ripples, plus a reddish albedo whose fine texture is evaluated at any point, and a ray
// caster accelerated by a max-height pyramid.
//
// The heightfield holds heights z_m at grid vertices (x = i * cell_m, y = j * cell_m), i in
// [0, nx), j in [0, ny); the terrain covers [0, W] x [0, H] with W = (nx - 1) * cell_m, in the
// simulator world frame (x east, y north, z up, metres). Between vertices the surface is the
// bilinear patch of its four corners. Outside [0, W] x [0, H] the ground continues as the plane
// z = 0 with the same procedural sand texture (heights taper to 0 near the border), so a camera
// looking past the edge sees plausible ground instead of a hole.
//
// Terrain types follow the JPL rover paper (Ebadi et al., Fig. 2): feature-rich (many rocks),
// feature-poor (smooth sand, few rocks), repetitive (regular ripples and similar rocks arranged on
// a jittered lattice, which cause perceptual aliasing).
//
// Ray casting: level 0 of the pyramid holds, for each cell, the maximum of its four corner heights
// (a bound of the bilinear patch); level k holds the max over 2^k x 2^k cells. A ray skips a whole
// block when it stays above the block's maximum, and descends otherwise; inside a level-0 cell the
// ray/bilinear-patch intersection is the root of a quadratic, solved exactly.
#pragma once

#include <Eigen/Core>
#include <cstdint>
#include <string>
#include <vector>

#include "base/status.h"

namespace helimap {
namespace sim {

enum class TerrainType { kRich, kPoor, kRepetitive };

// "rich" | "poor" | "repetitive".
const char* TerrainTypeName(TerrainType type);
Expected<TerrainType> ParseTerrainType(const std::string& name);

// A rock placed on the terrain (ground truth).
struct Rock {
  double x_m = 0, y_m = 0;  // Centre, world frame.
  double top_z_m = 0;       // Height of the rock's highest point (at its centre).
  double radius_m = 0;      // Nominal footprint radius.
};

// A crater (ground truth).
struct Crater {
  double x_m = 0, y_m = 0;  // Centre, world frame.
  double floor_z_m = 0;     // Terrain height at the centre (the crater floor).
  double radius_m = 0;      // Rim radius.
};

// A flat painted disc used as a surveying target (bright with a dark ring); its centre is a
// precisely known 3D point for geometry tests and ground control.
struct Marker {
  double x_m = 0, y_m = 0;  // Centre, world frame.
  double radius_m = 0.1;    // Disc radius.
};

class Terrain {
 public:
  struct Options {
    TerrainType type = TerrainType::kRich;  // Rock density / ripple regularity family.
    uint64_t seed = 1;                      // Everything is a deterministic function of the seed.
    double width_m = 22.0;                  // Extent along x (east), metres.
    double height_m = 22.0;                 // Extent along y (north), metres.
    double cell_m = 0.01;                   // Heightfield spacing, metres.
    double relief_m = 0.25;                 // Amplitude of the large-scale fractal relief, metres.
    double rock_density_scale = 1.0;        // Multiplies the type's rocks per square metre.
    double crater_density_scale = 1.0;      // Multiplies the type's craters per square metre.
    double max_rock_radius_m = 0.3;         // Largest rock radius, metres.
    double border_taper_m = 1.0;            // Heights fade to 0 over this distance from the edge.
    std::vector<Marker> markers;            // Optional painted targets (none by default).
    Status Check() const;
  };

  // Builds the terrain (deterministic; uses up to all cores). Fails on invalid options or when the
  // grid would exceed ~400 M vertices.
  static Expected<Terrain> Generate(const Options& options);

  const Options& options() const { return options_; }
  int nx() const { return nx_; }
  int ny() const { return ny_; }
  double cell_m() const { return cell_; }
  double width_m() const { return (nx_ - 1) * cell_; }
  double height_m() const { return (ny_ - 1) * cell_; }
  double max_height_m() const { return max_h_; }
  double min_height_m() const { return min_h_; }

  // Vertex height (no bounds check).
  float VertexHeight(int i, int j) const { return h_[static_cast<size_t>(j) * nx_ + i]; }
  // Bilinear height at a world point; 0 outside the terrain.
  double HeightAt(double x_m, double y_m) const;
  // Unit surface normal (bilinear blend of vertex normals), world frame.
  Eigen::Vector3d NormalAt(double x_m, double y_m) const;
  // Rock coverage in [0, 1] at a point (bilinear), used for the albedo.
  double RockCoverageAt(double x_m, double y_m) const;

  // Linear-RGB albedo in [0, 1] at a world point, with texture octaves finer than `footprint_m`
  // (the ground size of a pixel) filtered out. Adds the fine bump gradient to *bump_gx/gy if given.
  Eigen::Vector3d AlbedoAt(double x_m, double y_m, double footprint_m, double* bump_gx = nullptr,
                           double* bump_gy = nullptr) const;

  // First intersection of the ray origin + t * dir (t in (t_min, t_max]) with the ground (terrain
  // or the z = 0 plane outside it). Returns false if none. Thread-safe.
  bool Intersect(const Eigen::Vector3d& origin, const Eigen::Vector3d& dir, double t_min,
                 double t_max, double* t_hit) const;

  const std::vector<Rock>& rocks() const { return rocks_; }
  const std::vector<Crater>& craters() const { return craters_; }
  const std::vector<Marker>& markers() const { return options_.markers; }

 private:
  bool IntersectInside(const Eigen::Vector3d& o, const Eigen::Vector3d& d, double t0, double t1,
                       double* t_hit) const;
  void BuildPyramid();

  Options options_;
  int nx_ = 0, ny_ = 0;
  double cell_ = 0.01;
  double max_h_ = 0, min_h_ = 0;
  std::vector<float> h_;        // Heights, row-major by j (north) then i (east).
  std::vector<float> gx_, gy_;  // Height gradients at vertices (central differences).
  std::vector<uint8_t> rock_;   // Rock coverage at vertices, 0..255.
  struct Level {
    int w = 0, h = 0;
    std::vector<float> max;
  };
  std::vector<Level> pyramid_;  // Level k: max height over 2^k x 2^k cells.
  std::vector<Rock> rocks_;
  std::vector<Crater> craters_;
};

}  // namespace sim
}  // namespace helimap
