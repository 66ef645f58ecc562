// Synthetic test images for the features tests: deterministic, textured, with corners and blobs
// for every detector family.
#pragma once

#include <opencv2/core.hpp>
#include <opencv2/imgproc.hpp>

namespace helimap::features::testing {

// A BGR 8-bit image of random filled circles and rectangles on a smooth gradient, blurred a
// little so that blob and corner detectors both respond. Same seed -> same pixels.
inline cv::Mat TexturedImage(int width, int height, uint64_t seed, int shapes = 120) {
  cv::Mat image(height, width, CV_8UC3);
  for (int y = 0; y < height; ++y) {
    for (int x = 0; x < width; ++x) {
      image.at<cv::Vec3b>(y, x) = cv::Vec3b(static_cast<uint8_t>(60 + x * 60 / width),
                                            static_cast<uint8_t>(80 + y * 50 / height), 100);
    }
  }
  cv::RNG rng(seed);
  for (int i = 0; i < shapes; ++i) {
    const cv::Point c(rng.uniform(0, width), rng.uniform(0, height));
    const cv::Scalar colour(rng.uniform(0, 256), rng.uniform(0, 256), rng.uniform(0, 256));
    if (i % 2 == 0) {
      cv::circle(image, c, rng.uniform(3, 14), colour, cv::FILLED, cv::LINE_8);
    } else {
      const cv::Point d(c.x + rng.uniform(4, 24), c.y + rng.uniform(4, 24));
      cv::rectangle(image, c, d, colour, cv::FILLED, cv::LINE_8);
    }
  }
  cv::GaussianBlur(image, image, cv::Size(3, 3), 0.8);
  return image;
}

}  // namespace helimap::features::testing
