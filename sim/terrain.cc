#include "sim/terrain.h"

#include <algorithm>
#include <cmath>
#include <opencv2/core.hpp>

#include "base/logging.h"
#include "sim/noise.h"

namespace helimap {
namespace sim {
namespace {

constexpr double kPi = 3.14159265358979323846;

// Noise stream ids, so that changing one feature does not reshuffle the others.
enum Stream : uint64_t {
  kRelief = 11,
  kRipple = 12,
  kCraters = 13,
  kRocks = 14,
  kRockShape = 15,
  kAlbedoLarge = 21,
  kAlbedoMid = 22,
  kAlbedoFine = 23,
  kAlbedoRock = 24,
  kBump = 25,
  kRockBump = 26,
};

// Per-type parameters of the generator.
struct TypeParams {
  double rocks_per_m2;        // Density of rocks with radius >= kMinRockRadius.
  double rock_size_exponent;  // Cumulative power law N(>r) ~ r^-alpha.
  bool rock_lattice;          // Repetitive: rocks on a jittered lattice of similar size.
  double craters_per_m2;
  double ripple_amplitude_m;
  double ripple_wavelength_m;
  double ripple_irregularity;  // 0 = perfectly regular crests.
  double albedo_contrast;      // Scales the large/mid albedo variation.
};

constexpr double kMinRockRadius = 0.012;

TypeParams ParamsFor(TerrainType type) {
  switch (type) {
    case TerrainType::kRich:
      return {4.0, 1.8, false, 0.03, 0.006, 0.45, 1.0, 1.0};
    case TerrainType::kPoor:
      return {0.15, 2.2, false, 0.008, 0.004, 0.6, 0.8, 0.35};
    case TerrainType::kRepetitive:
      return {1.5, 0.0, true, 0.004, 0.02, 0.35, 0.08, 0.45};
  }
  return {4.0, 1.8, false, 0.03, 0.006, 0.45, 1.0, 1.0};
}

double SmoothStep(double e0, double e1, double x) {
  const double t = std::clamp((x - e0) / (e1 - e0), 0.0, 1.0);
  return t * t * (3.0 - 2.0 * t);
}

}  // namespace

const char* TerrainTypeName(TerrainType type) {
  switch (type) {
    case TerrainType::kRich:
      return "rich";
    case TerrainType::kPoor:
      return "poor";
    case TerrainType::kRepetitive:
      return "repetitive";
  }
  return "rich";
}

Expected<TerrainType> ParseTerrainType(const std::string& name) {
  if (name == "rich") return TerrainType::kRich;
  if (name == "poor") return TerrainType::kPoor;
  if (name == "repetitive") return TerrainType::kRepetitive;
  return Status::InvalidArgument("terrain type must be rich|poor|repetitive, got '" + name + "'");
}

Status Terrain::Options::Check() const {
  if (!(width_m > 0.0) || !(height_m > 0.0)) {
    return Status::InvalidArgument("terrain: width_m and height_m must be > 0");
  }
  if (!(cell_m >= 0.001) || cell_m > 1.0) {
    return Status::InvalidArgument("terrain: cell_m must be in [0.001, 1] m");
  }
  if (width_m / cell_m < 8 || height_m / cell_m < 8) {
    return Status::InvalidArgument("terrain: extent must span at least 8 cells");
  }
  const double vertices = (width_m / cell_m + 1) * (height_m / cell_m + 1);
  if (vertices > 4e8) {
    return Status::InvalidArgument("terrain: grid too large (" + std::to_string(vertices) +
                                   " vertices > 4e8); increase cell_m");
  }
  if (relief_m < 0.0 || relief_m > 50.0) {
    return Status::InvalidArgument("terrain: relief_m must be in [0, 50]");
  }
  if (rock_density_scale < 0.0 || crater_density_scale < 0.0) {
    return Status::InvalidArgument("terrain: density scales must be >= 0");
  }
  if (!(max_rock_radius_m >= kMinRockRadius) || max_rock_radius_m > 5.0) {
    return Status::InvalidArgument("terrain: max_rock_radius_m must be in [0.012, 5]");
  }
  if (border_taper_m < 0.0) return Status::InvalidArgument("terrain: border_taper_m must be >= 0");
  for (const Marker& m : markers) {
    if (!(m.radius_m > 0.0)) return Status::InvalidArgument("terrain: marker radius must be > 0");
  }
  return Status::Ok();
}

Expected<Terrain> Terrain::Generate(const Options& options) {
  HELIMAP_RETURN_IF_ERROR(options.Check());
  Terrain t;
  t.options_ = options;
  t.cell_ = options.cell_m;
  t.nx_ = static_cast<int>(std::lround(options.width_m / options.cell_m)) + 1;
  t.ny_ = static_cast<int>(std::lround(options.height_m / options.cell_m)) + 1;
  const int nx = t.nx_, ny = t.ny_;
  const double cell = t.cell_;
  const double w_m = (nx - 1) * cell, h_m = (ny - 1) * cell;
  const size_t n = static_cast<size_t>(nx) * ny;
  const TypeParams tp = ParamsFor(options.type);
  const uint64_t seed = options.seed;
  t.h_.assign(n, 0.0f);
  t.rock_.assign(n, 0);

  // Craters first (their positions feed the base height).
  Rng crater_rng(seed, kCraters);
  const double area = w_m * h_m;
  const int n_craters = static_cast<int>(
      std::floor(tp.craters_per_m2 * options.crater_density_scale * area + crater_rng.Uniform()));
  struct CraterShape {
    double x, y, r, depth, rim;
  };
  std::vector<CraterShape> craters;
  for (int c = 0; c < n_craters; ++c) {
    CraterShape s;
    // Crater sizes: mostly small, cumulative ~ r^-2, between 0.25 and 2.5 m (or 1/4 of the extent).
    const double r_max = std::min(2.5, 0.25 * std::min(w_m, h_m));
    const double r_min = std::min(0.25, 0.5 * r_max);
    s.r = std::min(r_max, r_min / std::sqrt(1.0 - 0.98 * crater_rng.Uniform()));
    s.x = crater_rng.Uniform(s.r, w_m - s.r);
    s.y = crater_rng.Uniform(s.r, h_m - s.r);
    s.depth = s.r * crater_rng.Uniform(0.12, 0.25);
    s.rim = s.r * crater_rng.Uniform(0.02, 0.06);
    craters.push_back(s);
  }

  // Base surface: fractal relief + ripples + craters, independent per vertex (parallel rows).
  const double ripple_dir = Rng(seed, kRipple).Uniform(0.0, kPi);
  const double rc = std::cos(ripple_dir), rs = std::sin(ripple_dir);
  cv::parallel_for_(cv::Range(0, ny), [&](const cv::Range& rows) {
    for (int j = rows.start; j < rows.end; ++j) {
      const double y = j * cell;
      for (int i = 0; i < nx; ++i) {
        const double x = i * cell;
        double z = options.relief_m * Fbm(x, y, 8.0, 6, 0.5, seed * 31 + kRelief);
        // Ripples: asymmetric crests along a dominant direction, phase-warped by noise and
        // amplitude-modulated in patches.
        const double warp =
            tp.ripple_irregularity * 1.2 * Fbm(x, y, 1.5, 3, 0.5, seed * 31 + kRipple);
        const double phase =
            (x * rc + y * rs) / tp.ripple_wavelength_m * 2.0 * kPi + warp * 2.0 * kPi;
        const double crest = 0.5 * (std::sin(phase) + 0.25 * std::sin(2.0 * phase));
        const double modulation =
            1.0 - tp.ripple_irregularity * 0.6 *
                      (0.5 + 0.5 * Fbm(x, y, 3.0, 2, 0.5, seed * 31 + kRipple + 100));
        z += tp.ripple_amplitude_m * crest * modulation;
        t.h_[static_cast<size_t>(j) * nx + i] = static_cast<float>(z);
      }
    }
  });
  for (const CraterShape& c : craters) {
    const double reach = 3.0 * c.r;
    const int i0 = std::max(0, static_cast<int>(std::floor((c.x - reach) / cell)));
    const int i1 = std::min(nx - 1, static_cast<int>(std::ceil((c.x + reach) / cell)));
    const int j0 = std::max(0, static_cast<int>(std::floor((c.y - reach) / cell)));
    const int j1 = std::min(ny - 1, static_cast<int>(std::ceil((c.y + reach) / cell)));
    for (int j = j0; j <= j1; ++j) {
      for (int i = i0; i <= i1; ++i) {
        const double dx = i * cell - c.x, dy = j * cell - c.y;
        const double r2 = dx * dx + dy * dy;
        if (r2 > reach * reach) continue;
        const double q = std::sqrt(r2) / c.r;
        // Bowl inside the rim, power-law ejecta blanket outside; continuous at the rim.
        const double dz = q < 1.0 ? c.depth * (q * q - 1.0) + c.rim : c.rim / (q * q * q);
        t.h_[static_cast<size_t>(j) * nx + i] += static_cast<float>(dz);
      }
    }
  }

  // Rocks: sizes from a truncated power law (or near-constant on a lattice for "repetitive").
  Rng rock_rng(seed, kRocks);
  struct RockShape {
    double x, y, r, height, bury;
    double harm_amp[3], harm_phase[3];
  };
  std::vector<RockShape> shapes;
  const double r_max = options.max_rock_radius_m;
  auto make_rock = [&](double x, double y, double r) {
    RockShape s;
    s.x = x;
    s.y = y;
    s.r = r;
    s.height = r * rock_rng.Uniform(0.55, 1.0);
    s.bury = r * rock_rng.Uniform(0.05, 0.25);
    for (int k = 0; k < 3; ++k) {
      s.harm_amp[k] = rock_rng.Uniform(0.0, 0.18 / (k + 1));
      s.harm_phase[k] = rock_rng.Uniform(0.0, 2.0 * kPi);
    }
    shapes.push_back(s);
  };
  if (tp.rock_lattice) {
    const double spacing =
        1.0 / std::sqrt(tp.rocks_per_m2 * std::max(1e-9, options.rock_density_scale));
    if (options.rock_density_scale > 0.0) {
      for (double y = 0.5 * spacing; y < h_m; y += spacing) {
        for (double x = 0.5 * spacing; x < w_m; x += spacing) {
          const double jx = rock_rng.Uniform(-0.15, 0.15) * spacing;
          const double jy = rock_rng.Uniform(-0.15, 0.15) * spacing;
          const double r = std::min(r_max, 0.085 * rock_rng.Uniform(0.9, 1.1));
          make_rock(x + jx, y + jy, r);
        }
      }
    }
  } else {
    const int n_rocks = static_cast<int>(
        std::floor(tp.rocks_per_m2 * options.rock_density_scale * area + rock_rng.Uniform()));
    const double cut = std::pow(kMinRockRadius / r_max, tp.rock_size_exponent);
    for (int k = 0; k < n_rocks; ++k) {
      // Inverse CDF of N(>r) ~ r^-alpha truncated to [kMinRockRadius, r_max].
      const double u = rock_rng.Uniform();
      const double r =
          kMinRockRadius * std::pow(1.0 - u * (1.0 - cut), -1.0 / tp.rock_size_exponent);
      const double x = rock_rng.Uniform(0.0, w_m), y = rock_rng.Uniform(0.0, h_m);
      make_rock(x, y, std::min(r, r_max));
    }
  }
  // Stamp rocks: the surface is max(ground, rock). Max is order independent, so the result does not
  // depend on the stamping order.
  const uint64_t rock_bump_seed = seed * 31 + kRockBump;
  for (size_t k = 0; k < shapes.size(); ++k) {
    const RockShape& s = shapes[k];
    const double reach = s.r * 1.4;
    const int i0 = std::max(0, static_cast<int>(std::floor((s.x - reach) / cell)));
    const int i1 = std::min(nx - 1, static_cast<int>(std::ceil((s.x + reach) / cell)));
    const int j0 = std::max(0, static_cast<int>(std::floor((s.y - reach) / cell)));
    const int j1 = std::min(ny - 1, static_cast<int>(std::ceil((s.y + reach) / cell)));
    if (i0 > i1 || j0 > j1) continue;
    const int ci = std::clamp(static_cast<int>(std::lround(s.x / cell)), 0, nx - 1);
    const int cj = std::clamp(static_cast<int>(std::lround(s.y / cell)), 0, ny - 1);
    const double ground = t.h_[static_cast<size_t>(cj) * nx + ci];
    const double base = ground - s.bury;
    const double total = s.height + s.bury;
    for (int j = j0; j <= j1; ++j) {
      for (int i = i0; i <= i1; ++i) {
        const double dx = i * cell - s.x, dy = j * cell - s.y;
        const double phi = std::atan2(dy, dx);
        double rr = s.r;
        for (int h = 0; h < 3; ++h)
          rr *= 1.0 + s.harm_amp[h] * std::cos((h + 2) * phi + s.harm_phase[h]);
        const double q2 = (dx * dx + dy * dy) / (rr * rr);
        if (q2 >= 1.0) continue;
        // Rounded boulder profile with faceted bumps that scale with the rock.
        const double bump =
            0.06 * total *
            Fbm(i * cell, j * cell, std::max(0.02, 0.6 * s.r), 3, 0.5, rock_bump_seed + k * 7);
        const double z = base + total * std::pow(1.0 - q2, 0.45) + bump * (1.0 - q2);
        float& hv = t.h_[static_cast<size_t>(j) * nx + i];
        if (z > hv) {
          const double cover = std::clamp((z - hv) / 0.003, 0.0, 1.0);
          uint8_t& rv = t.rock_[static_cast<size_t>(j) * nx + i];
          rv = std::max<uint8_t>(rv, static_cast<uint8_t>(std::lround(255.0 * cover)));
          hv = static_cast<float>(z);
        }
      }
    }
  }

  // Taper to z = 0 at the border so the terrain meets the outer ground plane.
  if (options.border_taper_m > 0.0) {
    const double taper = options.border_taper_m;
    cv::parallel_for_(cv::Range(0, ny), [&](const cv::Range& rows) {
      for (int j = rows.start; j < rows.end; ++j) {
        const double dy = std::min(j * cell, h_m - j * cell);
        for (int i = 0; i < nx; ++i) {
          const double d = std::min(dy, std::min(i * cell, w_m - i * cell));
          if (d >= taper) continue;
          t.h_[static_cast<size_t>(j) * nx + i] *= static_cast<float>(SmoothStep(0.0, taper, d));
        }
      }
    });
  }

  // Ground truth: rock tops (highest vertex within the rock's core) and crater floors.
  for (const RockShape& s : shapes) {
    const double core = 0.5 * s.r;
    int best_i = -1, best_j = -1;
    float best = -1e30f;
    const int i0 = std::max(0, static_cast<int>(std::floor((s.x - core) / cell)));
    const int i1 = std::min(nx - 1, static_cast<int>(std::ceil((s.x + core) / cell)));
    const int j0 = std::max(0, static_cast<int>(std::floor((s.y - core) / cell)));
    const int j1 = std::min(ny - 1, static_cast<int>(std::ceil((s.y + core) / cell)));
    for (int j = j0; j <= j1; ++j) {
      for (int i = i0; i <= i1; ++i) {
        const float v = t.h_[static_cast<size_t>(j) * nx + i];
        if (v > best) {
          best = v;
          best_i = i;
          best_j = j;
        }
      }
    }
    if (best_i < 0) continue;
    Rock r;
    r.x_m = best_i * cell;
    r.y_m = best_j * cell;
    r.top_z_m = best;
    r.radius_m = s.r;
    t.rocks_.push_back(r);
  }
  for (const CraterShape& c : craters) {
    Crater cr;
    cr.x_m = c.x;
    cr.y_m = c.y;
    cr.radius_m = c.r;
    t.craters_.push_back(cr);
  }

  // Vertex gradients for smooth shading normals.
  t.gx_.assign(n, 0.0f);
  t.gy_.assign(n, 0.0f);
  cv::parallel_for_(cv::Range(0, ny), [&](const cv::Range& rows) {
    for (int j = rows.start; j < rows.end; ++j) {
      const int ja = std::max(0, j - 1), jb = std::min(ny - 1, j + 1);
      for (int i = 0; i < nx; ++i) {
        const int ia = std::max(0, i - 1), ib = std::min(nx - 1, i + 1);
        const size_t idx = static_cast<size_t>(j) * nx + i;
        t.gx_[idx] = static_cast<float>(
            (t.h_[static_cast<size_t>(j) * nx + ib] - t.h_[static_cast<size_t>(j) * nx + ia]) /
            ((ib - ia) * cell));
        t.gy_[idx] = static_cast<float>(
            (t.h_[static_cast<size_t>(jb) * nx + i] - t.h_[static_cast<size_t>(ja) * nx + i]) /
            ((jb - ja) * cell));
      }
    }
  });
  for (Crater& c : t.craters_) c.floor_z_m = t.HeightAt(c.x_m, c.y_m);

  auto [mn, mx] = std::minmax_element(t.h_.begin(), t.h_.end());
  t.min_h_ = std::min(0.0, static_cast<double>(*mn));
  t.max_h_ = std::max(0.0, static_cast<double>(*mx));
  t.BuildPyramid();
  HLOG(DEBUG) << "terrain " << TerrainTypeName(options.type) << " seed " << seed << ": " << nx
              << "x" << ny << " vertices, " << t.rocks_.size() << " rocks, " << t.craters_.size()
              << " craters, z in [" << t.min_h_ << ", " << t.max_h_ << "] m";
  return t;
}

void Terrain::BuildPyramid() {
  pyramid_.clear();
  Level l0;
  l0.w = nx_ - 1;
  l0.h = ny_ - 1;
  l0.max.resize(static_cast<size_t>(l0.w) * l0.h);
  for (int j = 0; j < l0.h; ++j) {
    for (int i = 0; i < l0.w; ++i) {
      l0.max[static_cast<size_t>(j) * l0.w + i] =
          std::max(std::max(VertexHeight(i, j), VertexHeight(i + 1, j)),
                   std::max(VertexHeight(i, j + 1), VertexHeight(i + 1, j + 1)));
    }
  }
  pyramid_.push_back(std::move(l0));
  while (pyramid_.back().w > 1 || pyramid_.back().h > 1) {
    const Level& p = pyramid_.back();
    Level l;
    l.w = (p.w + 1) / 2;
    l.h = (p.h + 1) / 2;
    l.max.assign(static_cast<size_t>(l.w) * l.h, -1e30f);
    for (int j = 0; j < p.h; ++j) {
      for (int i = 0; i < p.w; ++i) {
        float& m = l.max[static_cast<size_t>(j / 2) * l.w + i / 2];
        m = std::max(m, p.max[static_cast<size_t>(j) * p.w + i]);
      }
    }
    pyramid_.push_back(std::move(l));
  }
}

double Terrain::HeightAt(double x, double y) const {
  const double fx = x / cell_, fy = y / cell_;
  if (fx < 0.0 || fy < 0.0 || fx > nx_ - 1 || fy > ny_ - 1) return 0.0;
  const int i = std::min(static_cast<int>(fx), nx_ - 2),
            j = std::min(static_cast<int>(fy), ny_ - 2);
  const double u = fx - i, v = fy - j;
  return (1 - u) * (1 - v) * VertexHeight(i, j) + u * (1 - v) * VertexHeight(i + 1, j) +
         (1 - u) * v * VertexHeight(i, j + 1) + u * v * VertexHeight(i + 1, j + 1);
}

Eigen::Vector3d Terrain::NormalAt(double x, double y) const {
  const double fx = x / cell_, fy = y / cell_;
  if (fx < 0.0 || fy < 0.0 || fx > nx_ - 1 || fy > ny_ - 1) return Eigen::Vector3d::UnitZ();
  const int i = std::min(static_cast<int>(fx), nx_ - 2),
            j = std::min(static_cast<int>(fy), ny_ - 2);
  const double u = fx - i, v = fy - j;
  auto at = [&](const std::vector<float>& g) {
    const size_t a = static_cast<size_t>(j) * nx_ + i, c = a + nx_;
    return (1 - u) * (1 - v) * g[a] + u * (1 - v) * g[a + 1] + (1 - u) * v * g[c] +
           u * v * g[c + 1];
  };
  return Eigen::Vector3d(-at(gx_), -at(gy_), 1.0).normalized();
}

double Terrain::RockCoverageAt(double x, double y) const {
  const double fx = x / cell_, fy = y / cell_;
  if (fx < 0.0 || fy < 0.0 || fx > nx_ - 1 || fy > ny_ - 1) return 0.0;
  const int i = std::min(static_cast<int>(fx), nx_ - 2),
            j = std::min(static_cast<int>(fy), ny_ - 2);
  const double u = fx - i, v = fy - j;
  const size_t a = static_cast<size_t>(j) * nx_ + i, c = a + nx_;
  return ((1 - u) * (1 - v) * rock_[a] + u * (1 - v) * rock_[a + 1] + (1 - u) * v * rock_[c] +
          u * v * rock_[c + 1]) *
         (1.0 / 255.0);
}

Eigen::Vector3d Terrain::AlbedoAt(double x, double y, double footprint_m, double* bump_gx,
                                  double* bump_gy) const {
  const uint64_t s = options_.seed * 31;
  const TypeParams tp = ParamsFor(options_.type);
  // Sand: large dusty patches, mid-scale mottling, and fine grain down to a few millimetres.
  const double large = Fbm(x, y, 4.0, 3, 0.5, s + kAlbedoLarge, footprint_m);
  const double mid = Fbm(x, y, 0.35, 3, 0.55, s + kAlbedoMid, footprint_m);
  const double fine = Fbm(x, y, 0.03, 4, 0.6, s + kAlbedoFine, footprint_m);
  const double brightness = 1.0 + tp.albedo_contrast * (0.22 * large + 0.14 * mid) + 0.16 * fine;
  const double redness = 0.06 * tp.albedo_contrast * mid;
  Eigen::Vector3d albedo(0.50 * (1.0 + redness), 0.27, 0.15 * (1.0 - redness));
  albedo *= brightness;
  double bx = 0.0, by = 0.0;
  const double rock = RockCoverageAt(x, y);
  if (rock > 0.0) {
    // Rocks: darker, greyer basalt with strong speckle and per-rock tone.
    const double tex = Fbm(x, y, 0.05, 4, 0.6, s + kAlbedoRock, footprint_m);
    const double tone = Fbm(x, y, 0.4, 2, 0.5, s + kAlbedoRock + 1, footprint_m);
    Eigen::Vector3d rock_albedo(0.26, 0.18, 0.13);
    rock_albedo *= 1.0 + 0.35 * tex + 0.25 * tone;
    albedo = (1.0 - rock) * albedo + rock * rock_albedo;
  }
  if (bump_gx != nullptr && bump_gy != nullptr) {
    // Millimetre-scale relief below the heightfield's resolution (sand grains, rock facets).
    const double amp_m = 0.0012 * (1.0 + 2.0 * rock);
    double gx = 0.0, gy = 0.0;
    Fbm(x, y, 0.025, 3, 0.5, s + kBump, footprint_m, &gx, &gy);
    bx = amp_m * gx;
    by = amp_m * gy;
    *bump_gx += bx;
    *bump_gy += by;
  }
  for (const Marker& m : options_.markers) {
    const double dx = x - m.x_m, dy = y - m.y_m;
    const double r = std::sqrt(dx * dx + dy * dy);
    if (r > m.radius_m + footprint_m) continue;
    // Antialiased white disc: coverage of the pixel footprint by the disc edge.
    const double cover = std::clamp((m.radius_m - r) / std::max(footprint_m, 1e-6) + 0.5, 0.0, 1.0);
    albedo = (1.0 - cover) * albedo + cover * Eigen::Vector3d(0.9, 0.9, 0.9);
  }
  return albedo.cwiseMax(0.0);
}

bool Terrain::Intersect(const Eigen::Vector3d& o, const Eigen::Vector3d& d, double t_min,
                        double t_max, double* t_hit) const {
  // Clip the ray to the terrain's bounding box [0,W]x[0,H]x[min_h, max_h].
  const double w = width_m(), h = height_m();
  double t0 = t_min, t1 = t_max;
  const double lo[3] = {0.0, 0.0, min_h_ - 1e-6}, hi[3] = {w, h, max_h_ + 1e-6};
  bool in_box = true;
  for (int k = 0; k < 3 && in_box; ++k) {
    if (std::abs(d[k]) < 1e-15) {
      if (o[k] < lo[k] || o[k] > hi[k]) in_box = false;
      continue;
    }
    double ta = (lo[k] - o[k]) / d[k], tb = (hi[k] - o[k]) / d[k];
    if (ta > tb) std::swap(ta, tb);
    t0 = std::max(t0, ta);
    t1 = std::min(t1, tb);
    if (t0 > t1) in_box = false;
  }
  if (in_box && IntersectInside(o, d, t0, t1, t_hit)) return true;
  // The outer ground plane z = 0, only outside the terrain's footprint.
  if (d.z() < 0.0) {
    const double tp = -o.z() / d.z();
    if (tp > t_min && tp <= t_max) {
      const double x = o.x() + tp * d.x(), y = o.y() + tp * d.y();
      if (x < 0.0 || y < 0.0 || x > w || y > h) {
        *t_hit = tp;
        return true;
      }
    }
  }
  return false;
}

bool Terrain::IntersectInside(const Eigen::Vector3d& o, const Eigen::Vector3d& d, double t0,
                              double t1, double* t_hit) const {
  const int top = static_cast<int>(pyramid_.size()) - 1;
  const int ncx = nx_ - 1, ncy = ny_ - 1;
  const double inv_cell = 1.0 / cell_;
  // Ray in cell units for x, y.
  const double ox = o.x() * inv_cell, oy = o.y() * inv_cell;
  const double dx = d.x() * inv_cell, dy = d.y() * inv_cell;
  const double eps = 1e-7 / std::max({std::abs(dx), std::abs(dy), 1e-3});
  int level = top;
  double t = t0;
  int guard = 0;
  while (t <= t1 && ++guard < 1000000) {
    const double px = ox + t * dx, py = oy + t * dy;
    const int s = 1 << level;
    const Level& lv = pyramid_[level];
    const int bi = std::clamp(static_cast<int>(std::floor(px / s)), 0, lv.w - 1);
    const int bj = std::clamp(static_cast<int>(std::floor(py / s)), 0, lv.h - 1);
    // Block bounds in cell units (the last block may be partial).
    const double x_lo = static_cast<double>(bi) * s, x_hi = std::min<double>((bi + 1.0) * s, ncx);
    const double y_lo = static_cast<double>(bj) * s, y_hi = std::min<double>((bj + 1.0) * s, ncy);
    double t_exit = t1;
    if (dx > 0) t_exit = std::min(t_exit, (x_hi - ox) / dx);
    if (dx < 0) t_exit = std::min(t_exit, (x_lo - ox) / dx);
    if (dy > 0) t_exit = std::min(t_exit, (y_hi - oy) / dy);
    if (dy < 0) t_exit = std::min(t_exit, (y_lo - oy) / dy);
    if (t_exit < t) t_exit = t;
    const double hmax = lv.max[static_cast<size_t>(bj) * lv.w + bi];
    const double z0 = o.z() + t * d.z(), z1 = o.z() + t_exit * d.z();
    if (std::min(z0, z1) > hmax) {
      t = t_exit + eps;
      level = std::min(level + 1, top);
      continue;
    }
    if (level > 0) {
      // Skip straight to where the ray comes down to the block's maximum.
      if (d.z() < 0.0 && z0 > hmax) t = std::max(t, (hmax - o.z()) / d.z());
      --level;
      continue;
    }
    // Level 0: exact ray / bilinear patch intersection on [t, t_exit].
    const int i = bi, j = bj;
    const double a = VertexHeight(i, j), b = VertexHeight(i + 1, j) - a;
    const double c = VertexHeight(i, j + 1) - a;
    const double e =
        a - VertexHeight(i + 1, j) - VertexHeight(i, j + 1) + VertexHeight(i + 1, j + 1);
    const double u0 = px - i, v0 = py - j;
    const double qa = -e * dx * dy;
    const double qb = d.z() - b * dx - c * dy - e * (u0 * dy + v0 * dx);
    const double qc = z0 - (a + b * u0 + c * v0 + e * u0 * v0);
    const double span = t_exit - t;
    if (qc <= 0.0) {  // Started at or below the surface (grazing re-entry): hit here.
      *t_hit = t;
      return true;
    }
    double root = -1.0;
    if (std::abs(qa) < 1e-14) {
      if (qb < 0.0) root = -qc / qb;
    } else {
      const double disc = qb * qb - 4.0 * qa * qc;
      if (disc >= 0.0) {
        const double sq = std::sqrt(disc);
        // Numerically stable roots.
        const double q = -0.5 * (qb + (qb >= 0 ? sq : -sq));
        double r1 = q / qa, r2 = (q != 0.0) ? qc / q : -1.0;
        if (r1 > r2) std::swap(r1, r2);
        root = r1 >= 0.0 ? r1 : r2;
      }
    }
    if (root >= 0.0 && root <= span) {
      *t_hit = t + root;
      return true;
    }
    t = t_exit + eps;
    level = std::min(level + 1, top);
  }
  return false;
}

}  // namespace sim
}  // namespace helimap
