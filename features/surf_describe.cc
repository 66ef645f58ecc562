// Orientation and descriptor stage of the in-house SURF (Bay et al., CVIU 2008, sections 4.1 and
// 4.2); surf.h defines what is computed, this file explains how it is computed quickly.
//
// Cost model. Both stages read the integral image at real-valued (rotated, sub-pixel) positions.
// Each read is split into an exact integer part, formed from integral entries a few pixels apart
// (so it never suffers from the size of the image), and a few float multiplications by the
// fractional coordinates. The loops are organized as passes over small structure-of-arrays
// buffers: coordinates (vectorized), integral-image loads (scalar, 16 per box), the fractional
// combination (vectorized). There is no per-sample branch, cos/sin or libm call; the window
// direction comes out of the orientation stage as a unit vector.

#include <algorithm>
#include <cfloat>
#include <cmath>
#include <cstdint>
#include <vector>

#if defined(__SSE2__)
#include <emmintrin.h>
#include <xmmintrin.h>
#endif

#include "features/surf_internal.h"

namespace helimap::features::surf_internal {
namespace {

constexpr int kOriRadius = 6;      // Orientation samples within radius 6s (paper 4.1).
constexpr double kOriSigma = 2.5;  // Orientation Gaussian, units of s (OpenCV's; the paper says 2).
// Descriptor layout (M-SURF, see DescribeWindow): a window of kDescResponses x kDescResponses
// Haar responses s apart, 4 x 4 sub-regions of kSubResponses x kSubResponses responses starting
// every kSubStride responses (so neighbours overlap by kSubResponses - kSubStride).
constexpr int kDescResponses = 24;  // Window side in units of s.
constexpr int kSubResponses = 9;    // Sub-region side in units of s.
constexpr int kSubStride = 5;       // Sub-region spacing in units of s.
constexpr double kSubSigma = 2.5;   // Gaussian weight within a sub-region, in units of s.
constexpr double kGridSigma = 1.5;  // Gaussian weight of the sub-regions, in sub-region spacings.
static_assert(3 * kSubStride + kSubResponses == kDescResponses, "4 sub-regions span the window");
constexpr int kKeypointsPerTask = 64;  // Keypoints described per task.
constexpr int kChunk = 64;             // Boxes per pass of SampleBoxMeans (buffers stay in L1).

// Orientation grid: sample centres on the integer grid |i|, |j| <= kOriRadius (units of s); the
// wavelet halves reach 2 more grid lines.
constexpr int kOriGridHalf = kOriRadius + 2;
constexpr int kOriGrid = 2 * kOriGridHalf + 1;

// The orientation samples, row by row: row i (|i| <= kOriRadius) holds the columns
// |j| <= half_width[i] inside the circle; weights in the same order.
struct OrientationTable {
  static constexpr int kMaxSamples = (2 * kOriRadius + 1) * (2 * kOriRadius + 1);
  int count = 0;
  int half_width[2 * kOriRadius + 1];
  float weight[kMaxSamples];  // Gaussian weight, sigma 2s.
};

const OrientationTable& OrientationSamples() {
  static const OrientationTable table = [] {
    OrientationTable t;
    for (int i = -kOriRadius; i <= kOriRadius; ++i) {
      int half = 0;
      while ((half + 1) * (half + 1) + i * i <= kOriRadius * kOriRadius) ++half;
      t.half_width[i + kOriRadius] = half;
      for (int j = -half; j <= half; ++j) {
        t.weight[t.count++] =
            static_cast<float>(std::exp(-(i * i + j * j) / (2.0 * kOriSigma * kOriSigma)));
      }
    }
    return t;
  }();
  return table;
}

// Weights of the descriptor: within a sub-region (separable, per response row or column, centred
// on the sub-region) and of the 16 sub-regions (centred on the window).
struct DescriptorWeightTable {
  float sub[kSubResponses];
  float grid[16];
};

const DescriptorWeightTable& DescriptorWeights() {
  static const DescriptorWeightTable table = [] {
    DescriptorWeightTable t;
    const double c = (kSubResponses - 1) / 2.0;
    for (int r = 0; r < kSubResponses; ++r) {
      t.sub[r] = static_cast<float>(std::exp(-(r - c) * (r - c) / (2.0 * kSubSigma * kSubSigma)));
    }
    for (int ci = 0; ci < 4; ++ci) {
      for (int cj = 0; cj < 4; ++cj) {
        const double d2 = (ci - 1.5) * (ci - 1.5) + (cj - 1.5) * (cj - 1.5);
        t.grid[ci * 4 + cj] = static_cast<float>(std::exp(-d2 / (2.0 * kGridSigma * kGridSigma)));
      }
    }
    return t;
  }();
  return table;
}

// Minimax odd polynomial for atan on [0, 1] (max error 1e-5 rad), in the ratio a = min / max.
template <typename T>
T AtanPoly(T a) {
  const T t = a * a;
  T r = T(-0.0040540580);
  r = r * t + T(0.0218612288);
  r = r * t - T(0.0559098861);
  r = r * t + T(0.0964200441);
  r = r * t - T(0.1390853351);
  r = r * t + T(0.1994653599);
  r = r * t - T(0.3332985605);
  r = r * t + T(0.9999993329);
  return r * a;
}

// Angle of (x, y) in degrees in [0, 360), branch-free; (0, 0) gives 0.
inline float AngleDeg(float y, float x) {
  const float ax = std::abs(x), ay = std::abs(y);
  const float hi = std::max(FLT_MIN, std::max(ax, ay)), lo = std::min(ax, ay);
  const float r = AtanPoly(lo / hi) * static_cast<float>(180.0 / CV_PI);
  float deg = ay > ax ? 90.0f - r : r;
  deg = x < 0.0f ? 180.0f - deg : deg;
  deg = y < 0.0f ? 360.0f - deg : deg;
  return deg;
}

#if defined(__SSE2__)
// Polynomial of AtanPoly on four lanes (the same operations in the same order).
inline __m128 AtanPoly4(__m128 a) {
  const __m128 t = _mm_mul_ps(a, a);
  __m128 r = _mm_set1_ps(-0.0040540580f);
  r = _mm_add_ps(_mm_mul_ps(r, t), _mm_set1_ps(0.0218612288f));
  r = _mm_sub_ps(_mm_mul_ps(r, t), _mm_set1_ps(0.0559098861f));
  r = _mm_add_ps(_mm_mul_ps(r, t), _mm_set1_ps(0.0964200441f));
  r = _mm_sub_ps(_mm_mul_ps(r, t), _mm_set1_ps(0.1390853351f));
  r = _mm_add_ps(_mm_mul_ps(r, t), _mm_set1_ps(0.1994653599f));
  r = _mm_sub_ps(_mm_mul_ps(r, t), _mm_set1_ps(0.3332985605f));
  r = _mm_add_ps(_mm_mul_ps(r, t), _mm_set1_ps(0.9999993329f));
  return _mm_mul_ps(r, a);
}

inline __m128 Select4(__m128 mask, __m128 if_true, __m128 if_false) {
  return _mm_or_ps(_mm_and_ps(mask, if_true), _mm_andnot_ps(mask, if_false));
}

// AngleDeg on four lanes.
inline __m128 AngleDeg4(__m128 y, __m128 x) {
  const __m128 sign = _mm_set1_ps(-0.0f);
  const __m128 ax = _mm_andnot_ps(sign, x), ay = _mm_andnot_ps(sign, y);
  const __m128 hi = _mm_max_ps(_mm_max_ps(ax, ay), _mm_set1_ps(FLT_MIN));
  const __m128 lo = _mm_min_ps(ax, ay);
  const __m128 r =
      _mm_mul_ps(AtanPoly4(_mm_div_ps(lo, hi)), _mm_set1_ps(static_cast<float>(180.0 / CV_PI)));
  const __m128 zero = _mm_setzero_ps();
  __m128 deg = Select4(_mm_cmpgt_ps(ay, ax), _mm_sub_ps(_mm_set1_ps(90.0f), r), r);
  deg = Select4(_mm_cmplt_ps(x, zero), _mm_sub_ps(_mm_set1_ps(180.0f), deg), deg);
  deg = Select4(_mm_cmplt_ps(y, zero), _mm_sub_ps(_mm_set1_ps(360.0f), deg), deg);
  return deg;
}
#endif

}  // namespace

double Atan2(double y, double x) {
  const double ax = std::abs(x), ay = std::abs(y);
  if (ax == 0.0 && ay == 0.0) return 0.0;
  double r = AtanPoly(std::min(ax, ay) / std::max(ax, ay));
  if (ay > ax) r = CV_PI / 2 - r;
  if (x < 0) r = CV_PI - r;
  if (y < 0) r = -r;
  return r;
}

void SampleBoxMeans(const IntegralImage& integral, const float* x, const float* y, int n,
                    float side, float* mean) {
  const int w = integral.width, h = integral.height;
  if (w <= 0 || h <= 0) return;
  // Side, clipped to the image, and the range of top-left corners that keep the box inside, in
  // integral-image coordinates (pixel k covers [k, k + 1)).
  const float sx = std::min(side, static_cast<float>(w)),
              sy = std::min(side, static_cast<float>(h));
  const float x_hi = static_cast<float>(w) - sx, y_hi = static_cast<float>(h) - sy;
  const float x_shift = 0.5f - 0.5f * sx, y_shift = 0.5f - 0.5f * sy;
  const float inv_area = 1.0f / (sx * sy);
  const uint32_t* data = integral.data.data();
  const size_t stride = integral.stride;
  for (int start = 0; start < n; start += kChunk) {
    const int m = std::min(kChunk, n - start);
    // Pass 1: box [x0, x1) x [y0, y1) as cells (c0, c1, r0, r1) and fractions. A bound at the far
    // edge uses the last cell with fraction 1, so that no entry beyond the table is read.
    int c0[kChunk], c1[kChunk], r0[kChunk], r1[kChunk];
    float fx0[kChunk], fx1[kChunk], fy0[kChunk], fy1[kChunk];
    for (int k = 0; k < m; ++k) {
      // max(0, v) first: it maps NaN to 0.
      const float x0 = std::min(x_hi, std::max(0.0f, x[start + k] + x_shift));
      const float y0 = std::min(y_hi, std::max(0.0f, y[start + k] + y_shift));
      const float x1 = x0 + sx, y1 = y0 + sy;
      const int ix0 = std::min(static_cast<int>(x0), w - 1);
      const int ix1 = std::min(static_cast<int>(x1), w - 1);
      const int iy0 = std::min(static_cast<int>(y0), h - 1);
      const int iy1 = std::min(static_cast<int>(y1), h - 1);
      c0[k] = ix0;
      c1[k] = ix1;
      r0[k] = iy0;
      r1[k] = iy1;
      fx0[k] = x0 - static_cast<float>(ix0);
      fx1[k] = x1 - static_cast<float>(ix1);
      fy0[k] = y0 - static_cast<float>(iy0);
      fy1[k] = y1 - static_cast<float>(iy1);
    }
    // Pass 2: the exact integer parts. With A the integral table, the interpolated box integral is
    //   (H(r1) - H(r0)) + fy1 (H(r1 + 1) - H(r1)) - fy0 (H(r0 + 1) - H(r0)),
    //   H(r) = A(c1, r) + fx1 (A(c1 + 1, r) - A(c1, r)) - A(c0, r) - fx0 (A(c0 + 1, r) - A(c0, r)),
    // and each difference of H splits into an integer box (k1: [c0, c1) x [r0, r1); l1 and m1: the
    // rows r1 and r0 from c0 to c1) plus fx1 and fx0 times a column strip or a single pixel
    // (k2, k3; l2, l3; m2, m3). All are sums over a few pixels, exact in wrap-around uint32.
    // Pass 3 then applies the fractional weights in float.
    int k = 0;
#if defined(__SSE2__)
    // Four boxes at a time: per box, the entries at columns (c0, c0 + 1, c1, c1 + 1) of each of
    // the rows r0, r0 + 1, r1, r1 + 1 are two 64-bit loads; row differences are formed per box,
    // then transposed so that lanes hold boxes and the rest is vertical arithmetic.
    for (; k + 4 <= m; k += 4) {
      __m128 t[4], v[4], u[4];
      for (int q = 0; q < 4; ++q) {
        const uint32_t* ra = data + static_cast<size_t>(r0[k + q]) * stride;
        const uint32_t* rb = data + static_cast<size_t>(r1[k + q]) * stride;
        const int a = c0[k + q], b = c1[k + q];
        auto load = [a, b](const uint32_t* row) {
          return _mm_unpacklo_epi64(_mm_loadl_epi64(reinterpret_cast<const __m128i*>(row + a)),
                                    _mm_loadl_epi64(reinterpret_cast<const __m128i*>(row + b)));
        };
        const __m128i xa = load(ra), xa1 = load(ra + stride);
        const __m128i xb = load(rb), xb1 = load(rb + stride);
        t[q] = _mm_castsi128_ps(_mm_sub_epi32(xb, xa));   // Rows r0 .. r1 - 1.
        v[q] = _mm_castsi128_ps(_mm_sub_epi32(xb1, xb));  // Row r1.
        u[q] = _mm_castsi128_ps(_mm_sub_epi32(xa1, xa));  // Row r0.
      }
      _MM_TRANSPOSE4_PS(t[0], t[1], t[2], t[3]);
      _MM_TRANSPOSE4_PS(v[0], v[1], v[2], v[3]);
      _MM_TRANSPOSE4_PS(u[0], u[1], u[2], u[3]);
      // Lane q of x[0..3] now holds box q's value at columns c0, c0 + 1, c1, c1 + 1.
      auto combine = [](const __m128* x, __m128* whole, __m128* right, __m128* left) {
        const __m128i x0 = _mm_castps_si128(x[0]), x1 = _mm_castps_si128(x[1]);
        const __m128i x2 = _mm_castps_si128(x[2]), x3 = _mm_castps_si128(x[3]);
        *whole = _mm_cvtepi32_ps(_mm_sub_epi32(x2, x0));
        *right = _mm_cvtepi32_ps(_mm_sub_epi32(x3, x2));
        *left = _mm_cvtepi32_ps(_mm_sub_epi32(x1, x0));
      };
      __m128 k1, k2, k3, l1, l2, l3, m1, m2, m3;
      combine(t, &k1, &k2, &k3);
      combine(v, &l1, &l2, &l3);
      combine(u, &m1, &m2, &m3);
      const __m128 wy1 = _mm_loadu_ps(fy1 + k), wy0 = _mm_loadu_ps(fy0 + k);
      const __m128 inner = _mm_sub_ps(_mm_add_ps(k1, _mm_mul_ps(wy1, l1)), _mm_mul_ps(wy0, m1));
      const __m128 right = _mm_sub_ps(_mm_add_ps(k2, _mm_mul_ps(wy1, l2)), _mm_mul_ps(wy0, m2));
      const __m128 left = _mm_sub_ps(_mm_add_ps(k3, _mm_mul_ps(wy1, l3)), _mm_mul_ps(wy0, m3));
      const __m128 sum = _mm_sub_ps(_mm_add_ps(inner, _mm_mul_ps(_mm_loadu_ps(fx1 + k), right)),
                                    _mm_mul_ps(_mm_loadu_ps(fx0 + k), left));
      _mm_storeu_ps(mean + start + k, _mm_mul_ps(sum, _mm_set1_ps(inv_area)));
    }
#endif
    // The same operations one box at a time (the remainder, or without SSE2).
    for (; k < m; ++k) {
      const uint32_t* ra = data + static_cast<size_t>(r0[k]) * stride;
      const uint32_t* rb = data + static_cast<size_t>(r1[k]) * stride;
      const uint32_t* ra1 = ra + stride;
      const uint32_t* rb1 = rb + stride;
      const int a = c0[k], b = c1[k];
      const uint32_t ta = rb[a] - ra[a], ta1 = rb[a + 1] - ra[a + 1];
      const uint32_t tb = rb[b] - ra[b], tb1 = rb[b + 1] - ra[b + 1];
      const uint32_t va = rb1[a] - rb[a], va1 = rb1[a + 1] - rb[a + 1];
      const uint32_t vb = rb1[b] - rb[b], vb1 = rb1[b + 1] - rb[b + 1];
      const uint32_t ua = ra1[a] - ra[a], ua1 = ra1[a + 1] - ra[a + 1];
      const uint32_t ub = ra1[b] - ra[b], ub1 = ra1[b + 1] - ra[b + 1];
      auto f = [](uint32_t v) { return static_cast<float>(static_cast<int32_t>(v)); };
      const float inner = f(tb - ta) + fy1[k] * f(vb - va) - fy0[k] * f(ub - ua);
      const float right = f(tb1 - tb) + fy1[k] * f(vb1 - vb) - fy0[k] * f(ub1 - ub);
      const float left = f(ta1 - ta) + fy1[k] * f(va1 - va) - fy0[k] * f(ua1 - ua);
      mean[start + k] = (inner + fx1[k] * right - fx0[k] * left) * inv_area;
    }
  }
}

double DominantOrientation(const IntegralImage& integral, double cx, double cy, double s,
                           double* cos_a, double* sin_a) {
  const OrientationTable& table = OrientationSamples();
  const int w = integral.width, h = integral.height;
  // Wavelets sit at the exact (sub-pixel) sample positions: integer placement would move them by
  // up to half a pixel, a large fraction of s at fine scales. Samples are s apart and the wavelet
  // halves 2s wide, so every corner lies on the axis-aligned grid of lines
  // x = cx + 0.5 + m s, y = cy + 0.5 + n s (|m|, |n| <= kOriGridHalf, integral-image
  // coordinates): the integral is interpolated once per grid node. Lines are clamped to the
  // table; a sample whose wavelet crosses the border gets weight 0. Columns are padded to a
  // multiple of 4 (copies of the last one) for the four-lane loop.
  constexpr int kCols = (kOriGrid + 3) / 4 * 4;
  int col[kCols], row[kOriGrid];
  float fcol[kCols], frow[kOriGrid];
  bool inside_x[kOriGrid], inside_y[kOriGrid];
  for (int m = 0; m < kOriGrid; ++m) {
    const double gx = cx + 0.5 + (m - kOriGridHalf) * s;
    const double gy = cy + 0.5 + (m - kOriGridHalf) * s;
    inside_x[m] = gx >= 0.0 && gx <= w;
    inside_y[m] = gy >= 0.0 && gy <= h;
    const double x = std::clamp(gx, 0.0, static_cast<double>(w));
    const double y = std::clamp(gy, 0.0, static_cast<double>(h));
    col[m] = std::min(static_cast<int>(x), w - 1);
    row[m] = std::min(static_cast<int>(y), h - 1);
    fcol[m] = static_cast<float>(x - col[m]);
    frow[m] = static_cast<float>(y - row[m]);
  }
  for (int m = kOriGrid; m < kCols; ++m) {
    col[m] = col[kOriGrid - 1];
    fcol[m] = fcol[kOriGrid - 1];
  }
  // grid[n][m] = integral over [x_0, x_m] x [y_0, y_n]. Built from Q(C, R) = sum of the pixels in
  // [col[0], C) x [row[0], R), an exact integer of the window's size whatever the image size, and
  // the fractions; Q(col + 1, R) - Q(col, R) (a column strip) and Q(C, R + 1) - Q(C, R) (a row
  // strip) are formed in integers before they are weighted.
  const uint32_t* data = integral.data.data();
  const size_t stride = integral.stride;
  const uint32_t* ref_row = data + static_cast<size_t>(row[0]) * stride;
  const int c_ref = col[0];
  // A(col, row[0]) - A(c_ref, row[0]), and the same at col + 1.
  alignas(16) uint32_t top[kCols], top1[kCols];
  for (int m = 0; m < kCols; ++m) {
    top[m] = ref_row[col[m]] - ref_row[c_ref];
    top1[m] = ref_row[col[m] + 1] - ref_row[c_ref];
  }
  alignas(16) float grid[kOriGrid][kCols];
  for (int n = 0; n < kOriGrid; ++n) {
    const uint32_t* p0 = data + static_cast<size_t>(row[n]) * stride;
    const uint32_t* p1 = p0 + stride;
    const uint32_t base0 = p0[c_ref], base1 = p1[c_ref];
    const float fy = frow[n];
    int m = 0;
#if defined(__SSE2__)
    // Four nodes at a time: (p0[c], p0[c + 1], p1[c], p1[c + 1]) per node from two 64-bit loads,
    // transposed so that lanes hold nodes.
    const __m128i base = _mm_set_epi32(static_cast<int>(base1), static_cast<int>(base1),
                                       static_cast<int>(base0), static_cast<int>(base0));
    for (; m < kCols; m += 4) {
      __m128 e[4];
      for (int q = 0; q < 4; ++q) {
        const uint32_t* a0 = p0 + col[m + q];
        const uint32_t* a1 = p1 + col[m + q];
        const __m128i v = _mm_unpacklo_epi64(_mm_loadl_epi64(reinterpret_cast<const __m128i*>(a0)),
                                             _mm_loadl_epi64(reinterpret_cast<const __m128i*>(a1)));
        e[q] = _mm_castsi128_ps(_mm_sub_epi32(v, base));
      }
      _MM_TRANSPOSE4_PS(e[0], e[1], e[2], e[3]);
      const __m128i t0 = _mm_load_si128(reinterpret_cast<const __m128i*>(top + m));
      const __m128i t1 = _mm_load_si128(reinterpret_cast<const __m128i*>(top1 + m));
      const __m128i q00 = _mm_sub_epi32(_mm_castps_si128(e[0]), t0);
      const __m128i q01 = _mm_sub_epi32(_mm_castps_si128(e[1]), t1);
      const __m128i q10 = _mm_sub_epi32(_mm_castps_si128(e[2]), t0);
      const __m128i q11 = _mm_sub_epi32(_mm_castps_si128(e[3]), t1);
      const __m128 fx = _mm_loadu_ps(fcol + m);
      const __m128 j0 = _mm_add_ps(_mm_cvtepi32_ps(q00),
                                   _mm_mul_ps(fx, _mm_cvtepi32_ps(_mm_sub_epi32(q01, q00))));
      const __m128i d0 = _mm_sub_epi32(q10, q00), d1 = _mm_sub_epi32(q11, q01);
      const __m128 dj =
          _mm_add_ps(_mm_cvtepi32_ps(d0), _mm_mul_ps(fx, _mm_cvtepi32_ps(_mm_sub_epi32(d1, d0))));
      _mm_store_ps(&grid[n][m], _mm_add_ps(j0, _mm_mul_ps(_mm_set1_ps(fy), dj)));
    }
#endif
    for (; m < kCols; ++m) {
      const int c = col[m];
      const uint32_t q00 = p0[c] - base0 - top[m], q01 = p0[c + 1] - base0 - top1[m];
      const uint32_t q10 = p1[c] - base1 - top[m], q11 = p1[c + 1] - base1 - top1[m];
      auto f = [](uint32_t v) { return static_cast<float>(static_cast<int32_t>(v)); };
      const float j0 = f(q00) + fcol[m] * f(q01 - q00);
      const float dj = f(q10 - q00) + fcol[m] * f((q11 - q01) - (q10 - q00));
      grid[n][m] = j0 + fy * dj;
    }
  }
  // Gaussian-weighted Haar responses (side 4s). A sample whose wavelet crosses the border gets
  // weight 0: a zero response adds nothing to any window, so it is as good as skipped.
  constexpr int kMax = (OrientationTable::kMaxSamples + 3) / 4 * 4;
  float in_x[kOriGrid] = {}, in_y[kOriGrid] = {};
  for (int m = 2; m + 2 < kOriGrid; ++m) {
    in_x[m] = inside_x[m - 2] && inside_x[m + 2] ? 1.0f : 0.0f;
    in_y[m] = inside_y[m - 2] && inside_y[m + 2] ? 1.0f : 0.0f;
  }
  alignas(16) float rx[kMax], ry[kMax];
  const float inv_half_area = static_cast<float>(1.0 / (8.0 * s * s));
  int count = 0;
  for (int i = -kOriRadius; i <= kOriRadius; ++i) {
    const int a = i + kOriGridHalf;
    const float* up = grid[a - 2];
    const float* mid = grid[a];
    const float* down = grid[a + 2];
    const float row_scale = inv_half_area * in_y[a];
    const int half = table.half_width[i + kOriRadius];
    const float* weight = table.weight + count;
    for (int j = -half; j <= half; ++j) {
      const int b = j + kOriGridHalf;
      const float right = down[b + 2] - up[b + 2] - down[b] + up[b];
      const float left = down[b] - up[b] - down[b - 2] + up[b - 2];
      const float bottom = down[b + 2] - mid[b + 2] - down[b - 2] + mid[b - 2];
      const float upper = mid[b + 2] - up[b + 2] - mid[b - 2] + up[b - 2];
      const float wk = weight[j + half] * (row_scale * in_x[b]);
      rx[count + j + half] = (right - left) * wk;
      ry[count + j + half] = (bottom - upper) * wk;
    }
    count += 2 * half + 1;
  }
  for (int k = count; k < kMax; ++k) rx[k] = ry[k] = 0.0f;  // Padding: zero responses.

  // Sliding window: responses are accumulated into 1-degree bins of their angle, and every window
  // of 60 consecutive bins (start every degree) is summed from prefix sums over the bins followed
  // by the first window again (wrap-around). No sort; the window edges are quantized to 1 degree
  // (OpenCV tests 72 windows 5 degrees apart).
  constexpr int kBins = 360;
  constexpr int kWindowBins = 60;
  constexpr int kPrefix = kBins + kWindowBins;  // Multiple of 4.
  static_assert(kWindowBins * 6 == kBins && kPrefix % 4 == 0, "window = pi/3");
  alignas(16) int bin[kMax];
  alignas(16) float bin_x[kPrefix] = {}, bin_y[kPrefix] = {};
  // px[k] = sum of bins [0, k - 1], px[0] unused.
  alignas(16) float px[kPrefix + 4], py[kPrefix + 4];
  alignas(16) float mod[kBins];
  int best = 0;
#if defined(__SSE2__)
  for (int k = 0; k < kMax; k += 4) {
    const __m128 deg = AngleDeg4(_mm_load_ps(ry + k), _mm_load_ps(rx + k));
    _mm_store_si128(
        reinterpret_cast<__m128i*>(bin + k),
        _mm_cvttps_epi32(_mm_min_ps(_mm_max_ps(deg, _mm_setzero_ps()), _mm_set1_ps(kBins - 0.5f))));
  }
#else
  for (int k = 0; k < kMax; ++k) {
    bin[k] = static_cast<int>(std::min(kBins - 0.5f, std::max(0.0f, AngleDeg(ry[k], rx[k]))));
  }
#endif
  // (Clamped to [0, 359.5] first, NaN to 0: every bin index is valid.)
  for (int k = 0; k < kMax; ++k) {
    bin_x[bin[k]] += rx[k];
    bin_y[bin[k]] += ry[k];
  }
  for (int k = 0; k < kWindowBins; ++k) {
    bin_x[kBins + k] = bin_x[k];
    bin_y[kBins + k] = bin_y[k];
  }
#if defined(__SSE2__)
  {
    // Prefix sums four lanes at a time (in-register scan, then the running total): the carried
    // dependency is one addition per four bins instead of one per bin.
    auto scan = [](const float* in, float* out) {
      __m128 carry = _mm_setzero_ps();
      for (int k = 0; k < kPrefix; k += 4) {
        __m128 v = _mm_load_ps(in + k);
        v = _mm_add_ps(v, _mm_castsi128_ps(_mm_slli_si128(_mm_castps_si128(v), 4)));
        v = _mm_add_ps(v, _mm_castsi128_ps(_mm_slli_si128(_mm_castps_si128(v), 8)));
        v = _mm_add_ps(v, carry);
        _mm_store_ps(out + 4 + k, v);
        carry = _mm_shuffle_ps(v, v, _MM_SHUFFLE(3, 3, 3, 3));
      }
    };
    scan(bin_x, px);
    scan(bin_y, py);
    // Window [start, start + 60) = prefix(start + 59) - prefix(start - 1), prefix(-1) = 0.
    px[3] = py[3] = 0.0f;
    __m128 best4 = _mm_setzero_ps();
    for (int start = 0; start < kBins; start += 4) {
      const __m128 sx =
          _mm_sub_ps(_mm_loadu_ps(px + 3 + start + kWindowBins), _mm_loadu_ps(px + 3 + start));
      const __m128 sy =
          _mm_sub_ps(_mm_loadu_ps(py + 3 + start + kWindowBins), _mm_loadu_ps(py + 3 + start));
      const __m128 m = _mm_add_ps(_mm_mul_ps(sx, sx), _mm_mul_ps(sy, sy));
      _mm_store_ps(mod + start, m);
      best4 = _mm_max_ps(best4, m);
    }
    best4 = _mm_max_ps(best4, _mm_shuffle_ps(best4, best4, _MM_SHUFFLE(2, 3, 0, 1)));
    best4 = _mm_max_ps(best4, _mm_shuffle_ps(best4, best4, _MM_SHUFFLE(1, 0, 3, 2)));
    // The first window with the largest sum.
    for (int start = 0; start < kBins; start += 4) {
      const int hit = _mm_movemask_ps(_mm_cmpeq_ps(_mm_load_ps(mod + start), best4));
      if (hit != 0) {
        best = start + __builtin_ctz(static_cast<unsigned>(hit));
        break;
      }
    }
  }
#else
  px[3] = py[3] = 0.0f;
  for (int k = 0; k < kPrefix; ++k) {
    px[4 + k] = px[3 + k] + bin_x[k];
    py[4 + k] = py[3 + k] + bin_y[k];
  }
  float best_mod = 0.0f;
  for (int start = 0; start < kBins; ++start) {
    const float sx = px[3 + start + kWindowBins] - px[3 + start];
    const float sy = py[3 + start + kWindowBins] - py[3 + start];
    mod[start] = sx * sx + sy * sy;
    if (mod[start] > best_mod) {
      best_mod = mod[start];
      best = start;
    }
  }
#endif
  const double bx = px[3 + best + kWindowBins] - px[3 + best];
  const double by = py[3 + best + kWindowBins] - py[3 + best];
  *cos_a = 1.0;
  *sin_a = 0.0;
  const double norm = std::sqrt(bx * bx + by * by);
  if (!(norm > 0.0)) return 0.0;
  *cos_a = bx / norm;
  *sin_a = by / norm;
  return Atan2(by, bx);
}

void DescribeWindow(const IntegralImage& integral, double cx, double cy, double s, double cos_a,
                    double sin_a, bool extended, float* vec) {
  // Layout: M-SURF (Agrawal, Konolige, Blas, "CenSurE", ECCV 2008; also OpenSURF and KAZE) rather
  // than the paper's 20s window of 4 x 4 disjoint 5s x 5s sub-regions under one Gaussian of
  // sigma 3.3s (Bay et al. 4.2, OpenCV): a 24s window, sub-regions of 9s x 9s every 5s (4s of
  // overlap), each weighted by its own Gaussian of sigma 2.5s, and the 16 sub-region vectors by
  // a Gaussian of sigma 1.5 sub-regions. Responses near a sub-region boundary change the
  // descriptor gradually instead of jumping between cells, which makes it markedly more robust
  // to small errors of position, scale and angle (bench/features: about half the wrong matches).
  //
  // Sampling: the window is resampled on a grid of step s along the rotated axes, each sample
  // the mean over an axis-aligned s x s box (like OpenCV's INTER_AREA reduction of its window),
  // and the Haar responses of side 2s are differences of adjacent samples: dx along the keypoint
  // direction, dy across it.
  constexpr int kM = kDescResponses, kN = kM + 1;
  float xs[kN * kN], ys[kN * kN], patch[kN * kN];
  const double c = kM / 2.0;
  // Grid steps along the keypoint direction (j) and across it (i).
  const float ux = static_cast<float>(s * cos_a), uy = static_cast<float>(s * sin_a);
  for (int i = 0; i < kN; ++i) {
    const float row_x = static_cast<float>(cx - c * (s * cos_a) + (i - c) * (-s * sin_a));
    const float row_y = static_cast<float>(cy - c * (s * sin_a) + (i - c) * (s * cos_a));
    for (int j = 0; j < kN; ++j) {
      xs[i * kN + j] = row_x + static_cast<float>(j) * ux;
      ys[i * kN + j] = row_y + static_cast<float>(j) * uy;
    }
  }
  SampleBoxMeans(integral, xs, ys, kN * kN, static_cast<float>(s), patch);
  const DescriptorWeightTable& weights = DescriptorWeights();
  const float* g1 = weights.sub;
  const float* g2 = weights.grid;
  constexpr int kSub = kSubResponses, kSubStep = kSubStride;
  // Haar responses of side 2s centred between the samples.
  alignas(16) float tx[kM * kM], ty[kM * kM];
  for (int i = 0; i < kM; ++i) {
    const float* p0 = patch + i * kN;
    const float* p1 = p0 + kN;
    for (int j = 0; j < kM; ++j) {
      tx[i * kM + j] = (p0[j + 1] - p0[j]) + (p1[j + 1] - p1[j]);
      ty[i * kM + j] = (p1[j] - p0[j]) + (p1[j + 1] - p0[j + 1]);
    }
  }
  // Per response the summed components as 4-lane groups: (dx, dy, |dx|, |dy|), or with
  // `extended` (dx, |dx|) split by the sign of dy and (dy, |dy|) split by the sign of dx.
  const int groups = extended ? 2 : 1;
  alignas(16) float comp[kM * kM][2][4];
  for (int k = 0; k < kM * kM; ++k) {
    const float x = tx[k], y = ty[k];
    if (extended) {
      const bool y_pos = y >= 0.0f, x_pos = x >= 0.0f;
      float* a = comp[k][0];
      float* b = comp[k][1];
      a[0] = y_pos ? x : 0.0f;
      a[1] = y_pos ? std::abs(x) : 0.0f;
      a[2] = y_pos ? 0.0f : x;
      a[3] = y_pos ? 0.0f : std::abs(x);
      b[0] = x_pos ? y : 0.0f;
      b[1] = x_pos ? std::abs(y) : 0.0f;
      b[2] = x_pos ? 0.0f : y;
      b[3] = x_pos ? 0.0f : std::abs(y);
    } else {
      float* a = comp[k][0];
      a[0] = x;
      a[1] = y;
      a[2] = std::abs(x);
      a[3] = std::abs(y);
    }
  }
  // Separable weights: along x within each band of 9 columns, then along y.
  alignas(16) float partial[kM][4][2][4];
  for (int y = 0; y < kM; ++y) {
    for (int cj = 0; cj < 4; ++cj) {
      for (int grp = 0; grp < groups; ++grp) {
        float acc[4] = {};
        for (int q = 0; q < kSub; ++q) {
          const float* v = comp[y * kM + cj * kSubStep + q][grp];
          const float g = g1[q];
          for (int k = 0; k < 4; ++k) acc[k] += g * v[k];
        }
        for (int k = 0; k < 4; ++k) partial[y][cj][grp][k] = acc[k];
      }
    }
  }
  float* cell = vec;
  for (int ci = 0; ci < 4; ++ci) {
    for (int cj = 0; cj < 4; ++cj) {
      const float w = g2[ci * 4 + cj];
      for (int grp = 0; grp < groups; ++grp) {
        float acc[4] = {};
        for (int r = 0; r < kSub; ++r) {
          const float* v = partial[ci * kSubStep + r][cj][grp];
          const float g = g1[r];
          for (int k = 0; k < 4; ++k) acc[k] += g * v[k];
        }
        for (int k = 0; k < 4; ++k) cell[k] = acc[k] * w;
        cell += 4;
      }
    }
  }
  const int dims = extended ? 128 : 64;
  double sq = 0.0;
  for (int k = 0; k < dims; ++k) sq += static_cast<double>(vec[k]) * vec[k];
  const float scale = static_cast<float>(1.0 / (std::sqrt(sq) + FLT_EPSILON));
  for (int k = 0; k < dims; ++k) vec[k] *= scale;
}

void OrientAndDescribe(const IntegralImage& integral, const SurfOptions& options,
                       std::vector<cv::KeyPoint>* keypoints, cv::Mat* descriptors) {
  const int n = static_cast<int>(keypoints->size());
  const int dims = options.extended ? 128 : 64;
  if (descriptors != nullptr) descriptors->create(n, dims, CV_32F);
  // Keypoints are visited in image order (by row bands, then x) rather than by response, so that
  // consecutive ones read nearby parts of the integral image; each writes only its own outputs.
  std::vector<int> order(n);
  for (int k = 0; k < n; ++k) order[k] = k;
  std::sort(order.begin(), order.end(), [&](int a, int b) {
    const cv::Point2f& pa = (*keypoints)[a].pt;
    const cv::Point2f& pb = (*keypoints)[b].pt;
    const int band_a = static_cast<int>(pa.y) / 32, band_b = static_cast<int>(pb.y) / 32;
    if (band_a != band_b) return band_a < band_b;
    if (pa.x != pb.x) return pa.x < pb.x;
    return a < b;
  });
  const int tasks = (n + kKeypointsPerTask - 1) / kKeypointsPerTask;
  RunTasks(tasks, options.num_threads, [&](int task) {
    const int end = std::min(n, (task + 1) * kKeypointsPerTask);
    for (int t = task * kKeypointsPerTask; t < end; ++t) {
      const int k = order[t];
      cv::KeyPoint& kp = (*keypoints)[k];
      const double s = 1.2 * kp.size / 9.0;
      double cos_a = 1.0, sin_a = 0.0;
      if (options.upright) {
        kp.angle = -1.0f;
      } else {
        const double angle_rad = DominantOrientation(integral, kp.pt.x, kp.pt.y, s, &cos_a, &sin_a);
        double deg = angle_rad * 180.0 / CV_PI;
        if (deg < 0.0) deg += 360.0;
        float fdeg = static_cast<float>(deg);
        if (fdeg >= 360.0f) fdeg = 0.0f;
        kp.angle = fdeg;
      }
      if (descriptors != nullptr) {
        DescribeWindow(integral, kp.pt.x, kp.pt.y, s, cos_a, sin_a, options.extended,
                       descriptors->ptr<float>(k));
      }
    }
  });
}

}  // namespace helimap::features::surf_internal
