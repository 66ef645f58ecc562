// Deterministic procedural noise for the simulator: integer hashes, uniform/normal variates from a
// (seed, stream, index) triple, and value noise with analytic gradient summed over octaves (fBm).
//
// Everything here is a pure function of its arguments, so a pixel's colour does not depend on which
// thread renders it or in which order: the same seed always gives the same bytes.
#pragma once

#include <cmath>
#include <cstdint>

namespace helimap {
namespace sim {

// SplitMix64 finaliser: a well-mixed 64-bit hash of `x`.
inline uint64_t Mix64(uint64_t x) {
  x += 0x9E3779B97F4A7C15ull;
  x = (x ^ (x >> 30)) * 0xBF58476D1CE4E5B9ull;
  x = (x ^ (x >> 27)) * 0x94D049BB133111EBull;
  return x ^ (x >> 31);
}

// Hash of three integers (e.g. seed, stream id, index).
inline uint64_t Hash3(uint64_t a, uint64_t b, uint64_t c) { return Mix64(a ^ Mix64(b ^ Mix64(c))); }

// Uniform double in [0, 1) from a hash.
inline double HashToUnit(uint64_t h) {
  return static_cast<double>(h >> 11) * (1.0 / 9007199254740992.0);
}

// A small deterministic random generator (SplitMix64 stream). Not thread-safe; one per thread/task.
class Rng {
 public:
  explicit Rng(uint64_t seed, uint64_t stream = 0) : state_(Hash3(seed, stream, 0x5EED)) {}
  uint64_t Next() {
    state_ += 0x9E3779B97F4A7C15ull;
    return Mix64(state_);
  }
  // Uniform in [0, 1).
  double Uniform() { return HashToUnit(Next()); }
  // Uniform in [lo, hi).
  double Uniform(double lo, double hi) { return lo + (hi - lo) * Uniform(); }
  // Standard normal (Box-Muller; one value per call, deterministic).
  double Normal() {
    double u1 = Uniform();
    const double u2 = Uniform();
    if (u1 < 1e-300) u1 = 1e-300;
    return std::sqrt(-2.0 * std::log(u1)) * std::cos(6.283185307179586 * u2);
  }

 private:
  uint64_t state_;
};

// Value of a 2D lattice point in [-1, 1].
inline double LatticeValue(int64_t ix, int64_t iy, uint64_t seed) {
  // One multiply-xor-mix round per lattice point: texture evaluation is the renderer's hot loop.
  const uint64_t h =
      Mix64(seed * 0x9E3779B97F4A7C15ull + static_cast<uint64_t>(ix) * 0xC2B2AE3D27D4EB4Full +
            static_cast<uint64_t>(iy) * 0x165667B19E3779F9ull);
  return HashToUnit(h) * 2.0 - 1.0;
}

// Value noise at (x, y) in lattice units with quintic fade, in [-1, 1]; optionally its gradient.
inline double ValueNoise(double x, double y, uint64_t seed, double* dx = nullptr,
                         double* dy = nullptr) {
  const double fx = std::floor(x), fy = std::floor(y);
  const int64_t ix = static_cast<int64_t>(fx), iy = static_cast<int64_t>(fy);
  const double u = x - fx, v = y - fy;
  const double su = u * u * u * (u * (u * 6.0 - 15.0) + 10.0);
  const double sv = v * v * v * (v * (v * 6.0 - 15.0) + 10.0);
  const double a = LatticeValue(ix, iy, seed), b = LatticeValue(ix + 1, iy, seed);
  const double c = LatticeValue(ix, iy + 1, seed), d = LatticeValue(ix + 1, iy + 1, seed);
  const double k1 = b - a, k2 = c - a, k3 = a - b - c + d;
  if (dx != nullptr) {
    const double dsu = 30.0 * u * u * (u * (u - 2.0) + 1.0);
    const double dsv = 30.0 * v * v * (v * (v - 2.0) + 1.0);
    *dx = dsu * (k1 + k3 * sv);
    *dy = dsv * (k2 + k3 * su);
  }
  return a + k1 * su + k2 * sv + k3 * su * sv;
}

// Fractal sum of `octaves` value-noise layers starting at wavelength `wavelength_m` (metres), each
// next octave at half the wavelength and `gain` times the amplitude. Octaves whose wavelength is
// below `2 * footprint_m` fade out (prefiltering: no aliasing when a pixel covers many texels).
// Returns a value of roughly unit amplitude; adds the gradient (per metre) to *gx, *gy if given.
inline double Fbm(double x_m, double y_m, double wavelength_m, int octaves, double gain,
                  uint64_t seed, double footprint_m = 0.0, double* gx = nullptr,
                  double* gy = nullptr) {
  double sum = 0.0, amp = 1.0, norm = 0.0, wl = wavelength_m;
  for (int o = 0; o < octaves; ++o) {
    // Fade weight: 1 when the wavelength is >= 4 footprints, 0 when <= 2 footprints.
    double w = 1.0;
    if (footprint_m > 0.0) {
      const double r = wl / footprint_m;
      if (r <= 2.0) break;
      if (r < 4.0) w = (r - 2.0) * 0.5;
    }
    const double inv = 1.0 / wl;
    // Rotate each octave a little so lattice axes do not line up between octaves.
    const double cr = 0.8, sr = 0.6 * ((o & 1) ? 1.0 : -1.0);
    const double rx = (cr * x_m - sr * y_m) * inv + 17.3 * o;
    const double ry = (sr * x_m + cr * y_m) * inv - 9.1 * o;
    double nx = 0.0, ny = 0.0;
    const double n = ValueNoise(rx, ry, seed + 7919ull * static_cast<uint64_t>(o),
                                gx != nullptr ? &nx : nullptr, gy != nullptr ? &ny : nullptr);
    sum += w * amp * n;
    if (gx != nullptr) {
      // Chain rule through the rotation and scale.
      *gx += w * amp * (nx * cr + ny * sr) * inv;
      *gy += w * amp * (-nx * sr + ny * cr) * inv;
    }
    norm += amp;
    amp *= gain;
    wl *= 0.5;
  }
  (void)norm;
  return sum;
}

}  // namespace sim
}  // namespace helimap
