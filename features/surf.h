// SURF: Speeded-Up Robust Features (Bay, Ess, Tuytelaars, Van Gool, CVIU 110(3), 2008), in house,
// because Debian's OpenCV is built without opencv_contrib's xfeatures2d.
//
// Detector ("fast-Hessian", paper section 3). The second derivatives Dxx, Dyy, Dxy of a
// Gaussian-smoothed image are approximated by box filters evaluated in constant time on an
// integral image. The smallest filter is 9x9 (Gaussian sigma 1.2); in octave o the filter side
// grows by 6 * 2^o per layer (9, 15, 21, 27 in octave 0; 18, 30, 42, 54 in octave 1; ...) and the
// responses are sampled every 2^o pixels. The blob response is the approximated determinant
// (paper eq. 4)
//     det(H_approx) = Dxx * Dyy - (0.9 * Dxy)^2.
// Samples above the threshold that are strict maxima of their 3x3x3 (x, y, scale) neighbourhood
// are refined to sub-pixel and sub-scale accuracy by one Newton step on a 3D quadratic (paper
// section 3.4, after Brown & Lowe 2002).
//
// Threshold semantics. `hessian_threshold` means exactly what OpenCV's SURF `hessianThreshold`
// (opencv_contrib xfeatures2d/src/surf.cpp) means. OpenCV sums the 8-bit intensities (0..255) of
// each lobe of a box filter on an integral image and divides each lobe's sum by the lobe's own
// area (Dxx = (S_left - 2 S_middle + S_right) / lobe_area; Dxy = (S_1 - S_2 - S_3 + S_4) /
// lobe_area), then keeps a sample when Dxx * Dyy - 0.81 * Dxy^2 > hessianThreshold. This code uses
// the same intensity range, lobe geometry (OpenCV's rounding of the 9x9 pattern to larger sizes),
// normalization and comparison, so "minHessian = 400" or "= 6000" from existing OpenCV code keeps
// a comparable number of points, and cv::KeyPoint::response is the number OpenCV would report.
// (The paper instead normalizes by the whole filter area, giving about 30x smaller numbers.)
// Checked by reading OpenCV's source and by tests: a 7x7 square of contrast C yields exactly
// response (98 C / 77)^2 at the 21x21 filter, and responses on textured images equal a
// brute-force pixel-loop evaluation of OpenCV's formula. Count-affecting choices also follow
// OpenCV: strict 3x3x3 maxima within an octave, interpolation rejected when the offset exceeds
// one sample in x, y or scale, octave o sampled every 2^o pixels. Differences from OpenCV: the
// refined `size` is not rounded to an integer, and a mask is tested at the keypoint's pixel.
//
// Orientation (section 4.1): Haar wavelet responses of side 4s in x and y are sampled on a grid of
// step s inside a circle of radius 6s around the keypoint (s = 1.2 * size / 9), weighted by a
// Gaussian of sigma 2.5s (OpenCV's value; the paper gives 2s, which finds about 2% fewer
// correct matches under rotation on the bench), and a window of angle pi/3 sliding around the
// circle (in 1-degree steps) picks the direction with the largest summed response vector.
// Wavelets are placed at sub-pixel positions (bilinear interpolation of the integral image,
// which is exact for box integrals).
// U-SURF (`upright`) skips this and sets angle = -1.
//
// Descriptor: the M-SURF layout of Agrawal, Konolige and Blas (CenSurE, ECCV 2008), used by
// OpenSURF and KAZE, instead of the paper's section 4.2 layout (OpenCV's): a square window of side
// 24s, rotated to the orientation, holds 24 x 24 Haar responses of side 2s, s apart; 4 x 4
// sub-regions of 9 x 9 responses start every 5 responses (neighbours overlap by 4), each
// contributes (sum dx, sum dy, sum |dx|, sum |dy|) under a Gaussian of sigma 2.5s centred on the
// sub-region, and the 16 sub-region vectors are weighted by a Gaussian of sigma 1.5 sub-regions
// (64 values). The overlap and the per-region weights make the descriptor change smoothly with
// small errors of position, scale and angle; on the bench (bench/features) this removes about
// half of the wrong matches of the paper's 20s layout (disjoint 5s sub-regions, one Gaussian of
// sigma 3.3s) for about 2 us more per keypoint. As in OpenCV, the rotated window is resampled to
// cells of side s (each the exact mean over an axis-aligned s x s box, from the integral image;
// boxes past the image border are shifted inside it) and the Haar responses are cell
// differences. With `extended` the dx sums are split by the sign of dy and the dy sums by the
// sign of dx (128 values). The vector is L2-normalized. The sign of the Laplacian (Dxx + Dyy) is
// stored in cv::KeyPoint::class_id: +1 for a dark blob on a brighter background, -1 for a bright
// blob, so that a matcher can skip pairs of opposite contrast.
//
// Determinism: the work is split into a fixed set of tasks that does not depend on the thread
// count, every task writes its own output, and results are merged in a fixed order, so keypoints
// and descriptors are byte-identical for any `num_threads` and across runs of the same binary.
// Every floating-point step is a fixed sequence of IEEE operations: the hot loops have SSE2 and
// AVX2 forms that perform the same operations (no FMA) as their scalar remainders, atan2 is a
// fixed polynomial and the window direction is used as a unit vector (no cos/sin), so no libm
// variant is involved; another compiler or architecture (e.g. aarch64 with FMA contraction) may
// still differ in the last bits.
//
// Cost (one core of the 2-core development VM, bench/features): the scale space and detection
// take about 12 ms for 640x480 and 80 ms for 1600x1200; orientation about 3 us and the descriptor
// about 6 us per keypoint. OpenCV's SIFT takes 4-5x longer at both sizes.
#pragma once

#include <opencv2/core.hpp>
#include <vector>

#include "base/status.h"

namespace helimap::features {

// Configuration of the SURF detector and descriptor.
struct SurfOptions {
  // Minimum det(H) of a kept blob, in OpenCV `hessianThreshold` units (8-bit intensities, lobe sums
  // divided by lobe area); higher keeps fewer, stronger points. Must be >= 0.
  double hessian_threshold = 6000.0;
  // Number of octaves (each doubles the filter growth and the sampling step); 1..8.
  int num_octaves = 4;
  // Layers per octave in which maxima are searched (OpenCV's nOctaveLayers; each octave computes
  // num_octave_layers + 2 filter responses); 1..8.
  int num_octave_layers = 3;
  // If true, 128-dimensional descriptors (sums split by sign), else 64-dimensional.
  bool extended = false;
  // If true, U-SURF: no orientation assignment, angle = -1, descriptor window axis-aligned.
  bool upright = false;
  // Worker threads; 0 uses OpenCV's thread pool (all cores). Output identical for any value; >= 0.
  int num_threads = 0;

  // Returns InvalidArgument naming the first field out of range.
  Status Check() const;
};

// Detects SURF keypoints on an 8-bit single-channel image `gray8` (CV_8UC1; the caller converts
// colour images and equalizes contrast) and computes their descriptors.
//
// Fills each cv::KeyPoint like OpenCV's SURF does:
//   pt       sub-pixel position, OpenCV pixel convention (centre of the top-left pixel at (0,0));
//   size     interpolated box-filter side in pixels (9 for the smallest filter); the blob's scale
//            is s = 1.2 * size / 9 (OpenCV rounds size to an integer; we keep the fraction);
//   angle    direction of the dominant Haar response in degrees in [0, 360), measured from the
//            image +x axis towards +y (clockwise as displayed), as OpenCV's SURF; -1 if upright;
//   response det(H) at the detected sample, in the units of hessian_threshold;
//   octave   octave index (0 = finest);  class_id  sign of the Laplacian (+1 / -1).
// Keypoints are sorted by decreasing response, ties broken by size, octave and position.
//
// `descriptors` (may be null to skip description) receives CV_32F rows of 64 or 128 values, one
// per keypoint, L2-normalized. Keypoints near the border are kept: the descriptor window is
// sampled with clamping to the image. `mask` (optional, CV_8UC1 of the image size): keypoints
// whose (rounded) centre pixel is zero in the mask are dropped.
// Returns InvalidArgument for an empty image, a wrong type, a mask of another size or type, or
// options that fail Check(). Thread-safe: may be called concurrently.
Status DetectAndComputeSurf(const cv::Mat& gray8, const SurfOptions& options,
                            std::vector<cv::KeyPoint>* keypoints, cv::Mat* descriptors,
                            const cv::Mat& mask = cv::Mat());

// Computes descriptors for given keypoints (e.g. read back from a map package) on `gray8`. If
// options.upright is false, the orientation is recomputed and keypoints[i].angle overwritten, as
// OpenCV does; otherwise angle is set to -1. The number and order of keypoints is unchanged, and
// row i of `descriptors` (CV_32F, 64 or 128 columns) describes keypoints[i].
// Returns InvalidArgument for an empty image, a wrong type, or a keypoint with size <= 0 or a
// non-finite position. Thread-safe: may be called concurrently.
Status ComputeSurfDescriptors(const cv::Mat& gray8, const SurfOptions& options,
                              std::vector<cv::KeyPoint>* keypoints, cv::Mat* descriptors);

}  // namespace helimap::features
