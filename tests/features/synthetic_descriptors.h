// Synthetic descriptor sets for the matcher tests: clustered float rows resembling real SURF/SIFT
// descriptors, and noisy copies of them as queries. Deterministic for a seed.
#pragma once

#include <cstdint>
#include <opencv2/core.hpp>

namespace helimap::features::test_data {

// `rows` float points around `num_centres` uniform random centres in `dim` dimensions (Gaussian
// spread 0.15).
inline cv::Mat ClusteredFloat(int rows, int dim, uint64_t seed, int num_centres = 50) {
  cv::RNG rng(seed);
  cv::Mat centres(num_centres, dim, CV_32F);
  rng.fill(centres, cv::RNG::UNIFORM, 0.0, 1.0);
  cv::Mat out(rows, dim, CV_32F);
  for (int r = 0; r < rows; ++r) {
    const int c = rng.uniform(0, num_centres);
    for (int d = 0; d < dim; ++d) {
      out.at<float>(r, d) = centres.at<float>(c, d) + static_cast<float>(rng.gaussian(0.15));
    }
  }
  return out;
}

// Queries: copies of the first `rows` rows of `train` (float32 or uint8) with Gaussian noise of
// `sigma` (uint8 rows are rounded and saturated back).
inline cv::Mat NoisyCopies(const cv::Mat& train, int rows, double sigma, uint64_t seed) {
  cv::RNG rng(seed);
  cv::Mat out = train.rowRange(0, rows).clone();
  if (out.type() == CV_32F) {
    cv::Mat noise(out.size(), CV_32F);
    rng.fill(noise, cv::RNG::NORMAL, 0.0, sigma);
    out += noise;
  } else {
    cv::Mat f;
    out.convertTo(f, CV_32F);
    cv::Mat n(out.size(), CV_32F);
    rng.fill(n, cv::RNG::NORMAL, 0.0, sigma);
    f += n;
    f.convertTo(out, CV_8U);
  }
  return out;
}

}  // namespace helimap::features::test_data
