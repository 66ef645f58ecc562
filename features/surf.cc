// In-house SURF (Bay et al., CVIU 2008). See surf.h for the algorithm and the threshold semantics;
// this file comments on the implementation choices.

#include "features/surf.h"

#include <algorithm>
#include <cassert>
#include <cmath>
#include <cstdint>
#include <functional>
#include <opencv2/core/utility.hpp>
#include <string>
#include <utility>

#include "base/parallel.h"
#include "features/surf_internal.h"

namespace helimap::features {
namespace surf_internal {

// ---------------------------------------------------------------------------------------------
// Work distribution. The task list never depends on the thread count and each task writes only
// its own outputs, so the result is the same for any number of threads.

void RunTasks(int num_tasks, int num_threads, const std::function<void(int)>& task) {
  if (num_tasks <= 0) return;
  if (num_threads == 1 || num_tasks == 1) {
    for (int i = 0; i < num_tasks; ++i) task(i);
    return;
  }
  if (num_threads == 0) {
    // OpenCV's pool: all cores, and no oversubscription when the caller is itself inside a
    // cv::parallel_for_ (nested calls run serially there).
    cv::parallel_for_(cv::Range(0, num_tasks), [&](const cv::Range& range) {
      for (int i = range.start; i < range.end; ++i) task(i);
    });
    return;
  }
  ParallelFor(num_tasks, num_threads, task);  // The tree's one thread pool (base/parallel.h).
}

// ---------------------------------------------------------------------------------------------
// Integral image (see surf_internal.h for the modulo-2^32 arithmetic).
void BuildIntegralImage(const cv::Mat& gray8, IntegralImage* integral) {
  const int w = gray8.cols, h = gray8.rows;
  integral->width = w;
  integral->height = h;
  integral->stride = w + 1;
  integral->data.assign(static_cast<size_t>(w + 1) * (h + 1), 0u);
  for (int y = 0; y < h; ++y) {
    const uint8_t* src = gray8.ptr<uint8_t>(y);
    const uint32_t* above = &integral->data[static_cast<size_t>(y) * (w + 1)];
    uint32_t* row = &integral->data[static_cast<size_t>(y + 1) * (w + 1)];
    uint32_t run = 0;
    row[0] = 0;
    for (int x = 0; x < w; ++x) {
      run += src[x];
      row[x + 1] = above[x + 1] + run;
    }
  }
}

}  // namespace surf_internal

namespace {

using surf_internal::IntegralImage;

constexpr int kHaarSize0 = 9;     // Filter side of the first layer of the first octave (paper 3.3).
constexpr int kHaarSizeInc = 6;   // Side increment between layers of octave 0 (doubles per octave).
constexpr int kRowsPerTask = 32;  // Grid rows of a detection task (fixed: determinism).

// ---------------------------------------------------------------------------------------------
// Box-filter geometry of one layer. OpenCV scales the 9x9 pattern of the paper's figure 1 to side
// L by rounding ratio * coordinate with ratio = (float)L / 9; the same rounding is reproduced here
// so that lobes, and therefore the responses, are the ones OpenCV computes.
struct HessianFilter {
  int size = 0;  // Filter side L in pixels.
  // Offsets (in integral-image entries, relative to the filter's top-left corner) of the corners
  // of the boxes: Dxx = (outer - 3 * middle) / lobe area, same for Dyy, Dxy from four boxes.
  int xx_outer[4], xx_mid[4], yy_outer[4], yy_mid[4], xy[4][4];
  // The same 32 corners as (x, y) pixel offsets, in the order of the arrays above.
  int corner_x[32], corner_y[32];
  float inv_area_xx = 0.f, inv_area_yy = 0.f, inv_area_xy = 0.f;
};

int ScaledCoord(int size, int v) { return cvRound(static_cast<float>(size) / 9.0f * v); }

void BoxCorners(int x0, int y0, int x1, int y1, int stride, int* out, int* xs, int* ys) {
  // Order: (x1,y1) + (x0,y0) - (x1,y0) - (x0,y1).
  const int cx[4] = {x1, x0, x1, x0}, cy[4] = {y1, y0, y0, y1};
  for (int k = 0; k < 4; ++k) {
    out[k] = cy[k] * stride + cx[k];
    xs[k] = cx[k];
    ys[k] = cy[k];
  }
}

HessianFilter MakeHessianFilter(int size, int stride) {
  HessianFilter f;
  f.size = size;
  const int c0 = ScaledCoord(size, 0), c1 = ScaledCoord(size, 1), c2 = ScaledCoord(size, 2),
            c3 = ScaledCoord(size, 3), c4 = ScaledCoord(size, 4), c5 = ScaledCoord(size, 5),
            c6 = ScaledCoord(size, 6), c7 = ScaledCoord(size, 7), c8 = ScaledCoord(size, 8),
            c9 = ScaledCoord(size, 9);
  // Filter sides are multiples of 3 (3 * (3 + 2k) * 2^o), so the three lobes of Dxx/Dyy have
  // equal areas and S_left - 2 S_mid + S_right = S_outer - 3 S_mid.
  assert(c3 - c0 == c6 - c3 && c6 - c3 == c9 - c6);
  assert(c4 - c1 == c8 - c5);
  int* xs = f.corner_x;
  int* ys = f.corner_y;
  BoxCorners(c0, c2, c9, c7, stride, f.xx_outer, xs + 0, ys + 0);
  BoxCorners(c3, c2, c6, c7, stride, f.xx_mid, xs + 4, ys + 4);
  BoxCorners(c2, c0, c7, c9, stride, f.yy_outer, xs + 8, ys + 8);
  BoxCorners(c2, c3, c7, c6, stride, f.yy_mid, xs + 12, ys + 12);
  BoxCorners(c1, c1, c4, c4, stride, f.xy[0], xs + 16, ys + 16);  // +1
  BoxCorners(c5, c1, c8, c4, stride, f.xy[1], xs + 20, ys + 20);  // -1
  BoxCorners(c1, c5, c4, c8, stride, f.xy[2], xs + 24, ys + 24);  // -1
  BoxCorners(c5, c5, c8, c8, stride, f.xy[3], xs + 28, ys + 28);  // +1
  f.inv_area_xx = 1.0f / static_cast<float>((c3 - c0) * (c7 - c2));
  f.inv_area_yy = f.inv_area_xx;
  f.inv_area_xy = 1.0f / static_cast<float>((c4 - c1) * (c4 - c1));
  return f;
}

inline uint32_t Box(const uint32_t* p, const int* o) {
  return p[o[0]] + p[o[1]] - p[o[2]] - p[o[3]];
}

// Dxx, Dyy, Dxy (normalized) of the filter whose top-left integral entry is at `p`.
inline void HessianAt(const uint32_t* p, const HessianFilter& f, float* dxx, float* dyy,
                      float* dxy) {
  const uint32_t xx = Box(p, f.xx_outer) - 3u * Box(p, f.xx_mid);
  const uint32_t yy = Box(p, f.yy_outer) - 3u * Box(p, f.yy_mid);
  const uint32_t xy = Box(p, f.xy[0]) - Box(p, f.xy[1]) - Box(p, f.xy[2]) + Box(p, f.xy[3]);
  *dxx = static_cast<float>(static_cast<int32_t>(xx)) * f.inv_area_xx;
  *dyy = static_cast<float>(static_cast<int32_t>(yy)) * f.inv_area_yy;
  *dxy = static_cast<float>(static_cast<int32_t>(xy)) * f.inv_area_xy;
}

// ---------------------------------------------------------------------------------------------
// One octave of det(H) responses on a grid of step 2^o. Grid point (r, c) of a layer with filter
// side L is the filter whose top-left pixel is (c * step - L / 2, r * step - L / 2); all layers of
// an octave have sides of one parity, so their centres coincide (c * step, or c * step - 0.5 for
// even sides, in OpenCV's pixel convention) and a true 3x3x3 neighbourhood exists.
struct Layer {
  HessianFilter filter;
  int c_min = 0, c_max = -1, r_min = 0, r_max = -1;  // Grid points where the filter fits.
  bool valid() const { return c_min <= c_max && r_min <= r_max; }
};

struct Octave {
  int index = 0;
  int step = 1;
  int grid_w = 0, grid_h = 0;
  std::vector<Layer> layers;
};

Octave MakeOctave(int index, int num_layers, const IntegralImage& integral) {
  Octave oct;
  oct.index = index;
  oct.step = 1 << index;
  oct.grid_w = (integral.width - 1) / oct.step + 1;
  oct.grid_h = (integral.height - 1) / oct.step + 1;
  for (int k = 0; k < num_layers; ++k) {
    Layer layer;
    const int size = (kHaarSize0 + kHaarSizeInc * k) << index;
    layer.filter = MakeHessianFilter(size, integral.stride);
    const int half = size / 2;
    // c * step >= half and c * step - half + size <= width.
    layer.c_min = (half + oct.step - 1) / oct.step;
    layer.r_min = layer.c_min;
    const int x_last = integral.width - (size - half);
    const int y_last = integral.height - (size - half);
    layer.c_max = x_last >= 0 ? x_last / oct.step : -1;
    layer.r_max = y_last >= 0 ? y_last / oct.step : -1;
    oct.layers.push_back(layer);
  }
  return oct;
}

// Integral-image rows as the det(H) loops read them. For a sampling step of 1 this is the integral
// image itself. For a step st > 1 the entries of each row are regrouped by column phase
// (x mod st): entry x = c * st + t of a row sits at phase (t mod st), index c + floor(t / st), so
// that for a fixed corner offset t consecutive grid columns c read consecutive memory and the
// loop vectorizes like the step-1 one.
struct PhasedRows {
  const uint32_t* data = nullptr;
  int y_first = 0;     // Integral-image row of the first stored row.
  int phase_len = 0;   // Entries per phase.
  size_t row_len = 0;  // step * phase_len (or the integral stride for step 1).
  int step = 1;
  std::vector<uint32_t> storage;

  // Pointer p such that p[c] is integral entry (c * step + t, y).
  const uint32_t* Column(int y, int t) const {
    const int phase = ((t % step) + step) % step;
    const int shift = (t - phase) / step;
    return data + static_cast<size_t>(y - y_first) * row_len +
           static_cast<size_t>(phase) * phase_len + shift;
  }
};

void MakePhasedRows(const IntegralImage& integral, int step, int y_first, int y_last,
                    PhasedRows* rows) {
  rows->step = step;
  if (step == 1) {
    rows->data = integral.data.data();
    rows->y_first = 0;
    rows->phase_len = integral.stride;
    rows->row_len = integral.stride;
    return;
  }
  y_first = std::max(0, y_first);
  y_last = std::min(integral.height, y_last);
  rows->y_first = y_first;
  rows->phase_len = (integral.stride + step - 1) / step;
  rows->row_len = static_cast<size_t>(step) * rows->phase_len;
  // Entries beyond a phase's last column are never read, so they are left unset.
  rows->storage.resize(rows->row_len * std::max(0, y_last - y_first + 1));
  for (int y = y_first; y <= y_last; ++y) {
    const uint32_t* src = integral.data.data() + static_cast<size_t>(y) * integral.stride;
    uint32_t* dst = rows->storage.data() + (y - y_first) * rows->row_len;
    for (int phase = 0; phase < step; ++phase) {
      uint32_t* out = dst + static_cast<size_t>(phase) * rows->phase_len;
      for (int k = 0, x = phase; x < integral.stride; ++k, x += step) out[k] = src[x];
    }
  }
  rows->data = rows->storage.data();
}

// Fills grid rows [r0, r1) of a det(H) layer, where the filter fits, into `det`, whose first row
// is grid row `row_offset` (grid_w floats per row). Compiled for AVX2 as well as the baseline and
// dispatched at run time; the AVX2 clone performs the same IEEE operations (no FMA), so the
// result does not depend on the CPU.
__attribute__((target_clones("avx2", "default"))) void ComputeDetRows(const PhasedRows& rows,
                                                                      const Octave& oct,
                                                                      const Layer& layer, int r0,
                                                                      int r1, int row_offset,
                                                                      float* det) {
  const HessianFilter& f = layer.filter;
  const int step = oct.step;
  const int half = f.size / 2;
  r0 = std::max(r0, layer.r_min);
  r1 = std::min(r1, layer.r_max + 1);
  const float wxx = f.inv_area_xx, wyy = f.inv_area_yy, wxy = f.inv_area_xy;
  for (int r = r0; r < r1; ++r) {
    float* __restrict out = det + static_cast<size_t>(r - row_offset) * oct.grid_w;
    const int y_top = r * step - half;
    const uint32_t* p[32];
    for (int k = 0; k < 32; ++k) p[k] = rows.Column(y_top + f.corner_y[k], f.corner_x[k] - half);
    // Named copies so that the compiler keeps them in registers and vectorizes over c.
    const uint32_t* __restrict p0 = p[0], * __restrict p1 = p[1], * __restrict p2 = p[2], * __restrict p3 = p[3], * __restrict p4 = p[4], * __restrict p5 = p[5], * __restrict p6 = p[6], * __restrict p7 = p[7];
    const uint32_t* __restrict p8 = p[8], * __restrict p9 = p[9], * __restrict p10 = p[10], * __restrict p11 = p[11], * __restrict p12 = p[12], * __restrict p13 = p[13], * __restrict p14 = p[14], * __restrict p15 = p[15];
    const uint32_t* __restrict p16 = p[16], * __restrict p17 = p[17], * __restrict p18 = p[18], * __restrict p19 = p[19], * __restrict p20 = p[20], * __restrict p21 = p[21], * __restrict p22 = p[22], * __restrict p23 = p[23];
    const uint32_t* __restrict p24 = p[24], * __restrict p25 = p[25], * __restrict p26 = p[26], * __restrict p27 = p[27], * __restrict p28 = p[28], * __restrict p29 = p[29], * __restrict p30 = p[30], * __restrict p31 = p[31];
    for (int c = layer.c_min; c <= layer.c_max; ++c) {
      const uint32_t xx = (p0[c] + p1[c] - p2[c] - p3[c]) - 3u * (p4[c] + p5[c] - p6[c] - p7[c]);
      const uint32_t yy =
          (p8[c] + p9[c] - p10[c] - p11[c]) - 3u * (p12[c] + p13[c] - p14[c] - p15[c]);
      const uint32_t xy = (p16[c] + p17[c] - p18[c] - p19[c]) -
                          (p20[c] + p21[c] - p22[c] - p23[c]) -
                          (p24[c] + p25[c] - p26[c] - p27[c]) + (p28[c] + p29[c] - p30[c] - p31[c]);
      const float dxx = static_cast<float>(static_cast<int32_t>(xx)) * wxx;
      const float dyy = static_cast<float>(static_cast<int32_t>(yy)) * wyy;
      const float dxy = static_cast<float>(static_cast<int32_t>(xy)) * wxy;
      out[c] = dxx * dyy - 0.81f * dxy * dxy;
    }
  }
}

// Solves the 3x3 system A x = b by Gaussian elimination with partial pivoting; false if singular.
bool Solve3x3(double a[3][3], double b[3], double x[3]) {
  for (int col = 0; col < 3; ++col) {
    int pivot = col;
    for (int r = col + 1; r < 3; ++r) {
      if (std::abs(a[r][col]) > std::abs(a[pivot][col])) pivot = r;
    }
    if (std::abs(a[pivot][col]) < 1e-12) return false;
    if (pivot != col) {
      for (int k = 0; k < 3; ++k) std::swap(a[col][k], a[pivot][k]);
      std::swap(b[col], b[pivot]);
    }
    for (int r = col + 1; r < 3; ++r) {
      const double m = a[r][col] / a[col][col];
      for (int k = col; k < 3; ++k) a[r][k] -= m * a[col][k];
      b[r] -= m * b[col];
    }
  }
  for (int r = 2; r >= 0; --r) {
    double v = b[r];
    for (int k = r + 1; k < 3; ++k) v -= a[r][k] * x[k];
    x[r] = v / a[r][r];
  }
  return true;
}

// Finds the strict 3x3x3 maxima above `threshold` in rows [r0, r1) of middle layer k and refines
// them (Brown & Lowe: one Newton step on the quadratic through the 27 samples, rejected when the
// offset exceeds one sample in any dimension, as OpenCV does).
// `dets[k]` holds layer k from grid row `row_offset` on, at least rows [r0 - 1, r1 + 1).
void FindMaximaRows(const IntegralImage& integral, const Octave& oct, const float* const* dets,
                    int row_offset, int k, float threshold, const cv::Mat& mask, int r0, int r1,
                    std::vector<cv::KeyPoint>* out) {
  const Layer& below = oct.layers[k - 1];
  const Layer& layer = oct.layers[k];
  const Layer& above = oct.layers[k + 1];
  if (!above.valid()) return;
  const int gw = oct.grid_w;
  const int c_lo = above.c_min + 1, c_hi = above.c_max - 1;
  r0 = std::max(r0, above.r_min + 1);
  r1 = std::min(r1, above.r_max);
  const float* d0 = dets[k - 1];
  const float* d1 = dets[k];
  const float* d2 = dets[k + 1];
  const int size = layer.filter.size;
  const int ds = size - below.filter.size;
  const int step = oct.step;
  if (c_lo > c_hi) return;
  // Candidates of a row are flagged by a branch-free (vectorizable) pass over the threshold and
  // the four in-layer neighbours, which reject most cells; only flagged cells take the branchy
  // full test, so the unpredictable branches run on a few percent of the cells.
  thread_local std::vector<uint8_t> flags;
  flags.resize(static_cast<size_t>(c_hi - c_lo + 1));
  for (int r = r0; r < r1; ++r) {
    const size_t row = static_cast<size_t>(r - row_offset) * gw;
    {
      const float* mid = d1 + row;
      const float* up = mid - gw;
      const float* down = mid + gw;
      uint8_t* flag = flags.data();
      for (int c = c_lo; c <= c_hi; ++c) {
        const float v = mid[c];
        flag[c - c_lo] = static_cast<uint8_t>((v > threshold) & (v > mid[c - 1]) &
                                              (v > mid[c + 1]) & (v > up[c]) & (v > down[c]));
      }
    }
    for (int c = c_lo; c <= c_hi; ++c) {
      if (!flags[c - c_lo]) continue;
      const float v = d1[row + c];
      float n[3][9];
      const float* planes[3] = {d0, d1, d2};
      bool is_max = true;
      for (int s = 0; s < 3 && is_max; ++s) {
        for (int dy = -1; dy <= 1; ++dy) {
          const float* p = planes[s] + row + static_cast<ptrdiff_t>(dy) * gw + c;
          for (int dx = -1; dx <= 1; ++dx) {
            n[s][(dy + 1) * 3 + dx + 1] = p[dx];
          }
        }
        for (int i = 0; i < 9; ++i) {
          if (s == 1 && i == 4) continue;
          if (!(v > n[s][i])) {
            is_max = false;
            break;
          }
        }
      }
      if (!is_max) continue;

      // Derivatives by central differences; b is the negative gradient.
      double b[3] = {-(n[1][5] - n[1][3]) / 2.0, -(n[1][7] - n[1][1]) / 2.0,
                     -(n[2][4] - n[0][4]) / 2.0};
      const double dxy = (n[1][8] - n[1][6] - n[1][2] + n[1][0]) / 4.0;
      const double dxs = (n[2][5] - n[2][3] - n[0][5] + n[0][3]) / 4.0;
      const double dys = (n[2][7] - n[2][1] - n[0][7] + n[0][1]) / 4.0;
      double a[3][3] = {{n[1][3] - 2.0 * n[1][4] + n[1][5], dxy, dxs},
                        {dxy, n[1][1] - 2.0 * n[1][4] + n[1][7], dys},
                        {dxs, dys, n[0][4] - 2.0 * n[1][4] + n[2][4]}};
      double x[3];
      if (!Solve3x3(a, b, x)) continue;
      if (!(std::abs(x[0]) <= 1.0 && std::abs(x[1]) <= 1.0 && std::abs(x[2]) <= 1.0)) continue;

      // Filter centre in OpenCV's pixel convention.
      const int half = size / 2;
      const double centre_x = c * step - half + (size - 1) * 0.5;
      const double centre_y = r * step - half + (size - 1) * 0.5;
      const float px = static_cast<float>(centre_x + x[0] * step);
      const float py = static_cast<float>(centre_y + x[1] * step);
      if (!mask.empty()) {
        const int mx = std::clamp(cvRound(px), 0, mask.cols - 1);
        const int my = std::clamp(cvRound(py), 0, mask.rows - 1);
        if (mask.at<uint8_t>(my, mx) == 0) continue;
      }
      // Sign of the Laplacian at the detected sample.
      float dxx, dyy, dxy_unused;
      HessianAt(integral.data.data() + static_cast<size_t>(r * step - half) * integral.stride +
                    (c * step - half),
                layer.filter, &dxx, &dyy, &dxy_unused);
      const float trace = dxx + dyy;
      cv::KeyPoint kp(cv::Point2f(px, py), static_cast<float>(size + x[2] * ds), -1.0f, v,
                      oct.index, trace > 0 ? 1 : -1);
      out->push_back(kp);
    }
  }
}

bool KeypointBefore(const cv::KeyPoint& a, const cv::KeyPoint& b) {
  if (a.response != b.response) return a.response > b.response;
  if (a.size != b.size) return a.size > b.size;
  if (a.octave != b.octave) return a.octave > b.octave;
  if (a.pt.y != b.pt.y) return a.pt.y < b.pt.y;
  if (a.pt.x != b.pt.x) return a.pt.x < b.pt.x;
  return a.class_id < b.class_id;
}

// The scale space is processed in bands of rows: a task computes every layer of its octave for
// its rows plus one above and one below (the 3x3x3 neighbourhood) into a per-thread buffer and
// searches it for maxima right away. Compared with whole layers (OpenCV keeps all of them, 40 MB
// for 1600x1200) this keeps the working set near the cache and costs about 2 / kRowsPerTask of
// recomputed rows.
void DetectKeypoints(const IntegralImage& integral, const SurfOptions& options, const cv::Mat& mask,
                     std::vector<cv::KeyPoint>* keypoints) {
  keypoints->clear();
  const int num_layers = options.num_octave_layers + 2;
  const float threshold = static_cast<float>(options.hessian_threshold);
  struct Band {
    int octave, r0, r1;
  };
  std::vector<Octave> octaves;
  std::vector<Band> bands;
  for (int o = 0; o < options.num_octaves; ++o) {
    Octave oct = MakeOctave(o, num_layers, integral);
    // Detection in layer k needs layers k - 1..k + 1; without layer 2 the octave finds nothing.
    if (!oct.layers[2].valid()) break;
    for (int r0 = 0; r0 < oct.grid_h; r0 += kRowsPerTask) {
      bands.push_back({o, r0, std::min(oct.grid_h, r0 + kRowsPerTask)});
    }
    octaves.push_back(std::move(oct));
  }
  std::vector<std::vector<cv::KeyPoint>> found(bands.size());
  surf_internal::RunTasks(static_cast<int>(bands.size()), options.num_threads, [&](int task) {
    const Band& band = bands[task];
    const Octave& oct = octaves[band.octave];
    const int row_offset = band.r0 - 1;
    const size_t layer_cells = static_cast<size_t>(band.r1 - band.r0 + 2) * oct.grid_w;
    // Reused across tasks of a thread; only cells written by this task are read.
    thread_local std::vector<float> buffer;
    if (buffer.size() < layer_cells * num_layers) buffer.resize(layer_cells * num_layers);
    // Integral rows this band reads: filters of the largest layer, one grid row beyond the band.
    thread_local PhasedRows rows;
    const int largest = oct.layers.back().filter.size;
    MakePhasedRows(integral, oct.step, (band.r0 - 1) * oct.step - largest / 2,
                   (band.r1 + 1) * oct.step + largest / 2 + 1, &rows);
    std::vector<const float*> dets(num_layers);
    for (int k = 0; k < num_layers; ++k) {
      float* det = buffer.data() + layer_cells * k;
      dets[k] = det;
      if (oct.layers[k].valid()) {
        ComputeDetRows(rows, oct, oct.layers[k], band.r0 - 1, band.r1 + 1, row_offset, det);
      }
    }
    for (int k = 1; k <= options.num_octave_layers; ++k) {
      FindMaximaRows(integral, oct, dets.data(), row_offset, k, threshold, mask, band.r0, band.r1,
                     &found[task]);
    }
  });
  for (const auto& f : found) keypoints->insert(keypoints->end(), f.begin(), f.end());
  std::stable_sort(keypoints->begin(), keypoints->end(), KeypointBefore);
}

Status CheckImage(const cv::Mat& gray8) {
  if (gray8.empty()) return Status::InvalidArgument("SURF: the image is empty");
  if (gray8.type() != CV_8UC1) {
    return Status::InvalidArgument(
        "SURF: the image must be 8-bit single-channel (CV_8UC1), got type " +
        std::to_string(gray8.type()) + " with " + std::to_string(gray8.channels()) + " channel(s)");
  }
  return Status::Ok();
}

}  // namespace

Status SurfOptions::Check() const {
  if (!std::isfinite(hessian_threshold) || hessian_threshold < 0.0) {
    return Status::InvalidArgument("SurfOptions.hessian_threshold must be finite and >= 0, got " +
                                   std::to_string(hessian_threshold));
  }
  if (num_octaves < 1 || num_octaves > 8) {
    return Status::InvalidArgument("SurfOptions.num_octaves must be in 1..8, got " +
                                   std::to_string(num_octaves));
  }
  if (num_octave_layers < 1 || num_octave_layers > 8) {
    return Status::InvalidArgument("SurfOptions.num_octave_layers must be in 1..8, got " +
                                   std::to_string(num_octave_layers));
  }
  if (num_threads < 0) {
    return Status::InvalidArgument("SurfOptions.num_threads must be >= 0 (0 = all cores), got " +
                                   std::to_string(num_threads));
  }
  return Status::Ok();
}

Status DetectAndComputeSurf(const cv::Mat& gray8, const SurfOptions& options,
                            std::vector<cv::KeyPoint>* keypoints, cv::Mat* descriptors,
                            const cv::Mat& mask) {
  if (keypoints == nullptr) return Status::InvalidArgument("SURF: keypoints output is null");
  HELIMAP_RETURN_IF_ERROR(options.Check());
  HELIMAP_RETURN_IF_ERROR(CheckImage(gray8));
  if (!mask.empty() && (mask.type() != CV_8UC1 || mask.size() != gray8.size())) {
    return Status::InvalidArgument(
        "SURF: the mask must be CV_8UC1 of the image size " + std::to_string(gray8.cols) + "x" +
        std::to_string(gray8.rows) + ", got " + std::to_string(mask.cols) + "x" +
        std::to_string(mask.rows) + " of type " + std::to_string(mask.type()));
  }
  IntegralImage integral;
  surf_internal::BuildIntegralImage(gray8, &integral);
  DetectKeypoints(integral, options, mask, keypoints);
  surf_internal::OrientAndDescribe(integral, options, keypoints, descriptors);
  return Status::Ok();
}

Status ComputeSurfDescriptors(const cv::Mat& gray8, const SurfOptions& options,
                              std::vector<cv::KeyPoint>* keypoints, cv::Mat* descriptors) {
  if (keypoints == nullptr) return Status::InvalidArgument("SURF: keypoints input is null");
  if (descriptors == nullptr) return Status::InvalidArgument("SURF: descriptors output is null");
  HELIMAP_RETURN_IF_ERROR(options.Check());
  HELIMAP_RETURN_IF_ERROR(CheckImage(gray8));
  for (size_t i = 0; i < keypoints->size(); ++i) {
    const cv::KeyPoint& kp = (*keypoints)[i];
    if (!(kp.size > 0.0f) || !std::isfinite(kp.size) || !std::isfinite(kp.pt.x) ||
        !std::isfinite(kp.pt.y)) {
      return Status::InvalidArgument("SURF: keypoint " + std::to_string(i) +
                                     " has a non-positive size or a non-finite position");
    }
  }
  IntegralImage integral;
  surf_internal::BuildIntegralImage(gray8, &integral);
  surf_internal::OrientAndDescribe(integral, options, keypoints, descriptors);
  return Status::Ok();
}

}  // namespace helimap::features
