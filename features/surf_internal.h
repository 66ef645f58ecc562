// Internals of the in-house SURF shared by the detector (surf.cc) and the orientation/descriptor
// stage (surf_describe.cc), exposed here so that tests can check them against brute-force
// references. Not part of the public API: use features/surf.h.
#pragma once

#include <cstddef>
#include <cstdint>
#include <functional>
#include <opencv2/core.hpp>
#include <vector>

#include "features/surf.h"

namespace helimap::features::surf_internal {

// Integral image. Sums are kept modulo 2^32: a box sum computed with unsigned wrap-around
// arithmetic is exact whenever the true sum fits in 32 bits (any box under 16.8 million pixels of
// 8-bit data), whatever the size of the image, and 32-bit entries halve the memory traffic of the
// Hessian loops compared with int64 or double.
struct IntegralImage {
  int width = 0;   // Image width; the table has width + 1 columns.
  int height = 0;  // Image height; the table has height + 1 rows.
  int stride = 0;  // width + 1.
  std::vector<uint32_t> data;

  // Entry (x, y) = sum of pixels [0, x) x [0, y).
  uint32_t At(int x, int y) const { return data[static_cast<size_t>(y) * stride + x]; }

  // Sum of pixels in [x0, x1) x [y0, y1); exact, see above.
  int32_t BoxSum(int x0, int y0, int x1, int y1) const {
    return static_cast<int32_t>(At(x1, y1) - At(x1, y0) - At(x0, y1) + At(x0, y0));
  }
};

// Fills `integral` from an 8-bit single-channel image.
void BuildIntegralImage(const cv::Mat& gray8, IntegralImage* integral);

// Runs task(0) .. task(num_tasks - 1) on `num_threads` threads (0: OpenCV's pool, 1: the calling
// thread). The task list never depends on the thread count and each task must write only its own
// outputs, so that results are the same for any number of threads.
void RunTasks(int num_tasks, int num_threads, const std::function<void(int)>& task);

// Means of the image over n axis-aligned squares of side `side` pixels centred at (x[k], y[k])
// (OpenCV pixel convention: pixel (i, j) covers [i - 0.5, i + 0.5) x [j - 0.5, j + 0.5)), written
// to mean[k]. Corners are real-valued: the integral image of a piecewise-constant image is
// bilinear inside each cell, so its bilinear interpolation gives the exact area integral. A
// square reaching past the border is shifted to lie inside the image (a side longer than the
// image is cut to it), which extends the box-filtered image by its border values. The integer
// parts of the integral are combined exactly first (all within a few pixels of the box, so
// exact for any image size), and only the fractional weights use float arithmetic; deterministic
// (a fixed sequence of IEEE operations). Non-finite coordinates are treated as 0.
void SampleBoxMeans(const IntegralImage& integral, const float* x, const float* y, int n,
                    float side, float* mean);

// Dominant direction of the SURF orientation window (paper section 4.1) at (cx, cy) (OpenCV pixel
// convention) and scale s: the unit vector (*cos_a, *sin_a) in image axes (x right, y down) of
// the largest summed Haar response in a pi/3 window, and its angle in radians in (-pi, pi]. A
// window without any response gives angle 0, direction (1, 0).
double DominantOrientation(const IntegralImage& integral, double cx, double cy, double s,
                           double* cos_a, double* sin_a);

// SURF descriptor (paper section 4.2) of the window at (cx, cy), scale s, whose x axis is the
// image direction (cos_a, sin_a): 64 floats, or 128 if `extended`, L2-normalized, into `vec`.
void DescribeWindow(const IntegralImage& integral, double cx, double cy, double s, double cos_a,
                    double sin_a, bool extended, float* vec);

// Orientation (unless options.upright, which sets angle = -1) and, if `descriptors` is not null,
// descriptors of every keypoint, in the order of `keypoints`.
void OrientAndDescribe(const IntegralImage& integral, const SurfOptions& options,
                       std::vector<cv::KeyPoint>* keypoints, cv::Mat* descriptors);

// atan2(y, x) in (-pi, pi] by a fixed polynomial (max error 1e-5 rad; atan2(0, 0) = 0).
double Atan2(double y, double x);

}  // namespace helimap::features::surf_internal
