// Internal: the per-family detect-and-describe steps behind FeatureExtractor (one .cc per family,
// so that the SURF wrapper builds separately from the OpenCV ones). Not part of the public API;
// use FeatureExtractor.
#pragma once

#include <opencv2/core.hpp>

#include "base/status.h"
#include "features/feature_extractor.h"

namespace helimap::features::internal {

// Each function runs one detector on the 8-bit grey image `gray8` and fills `out->keypoints` and
// `out->descriptors` (unsorted, unselected); `out->info` is set by the caller. They return
// Internal when the underlying library fails. Thread-safe.
Status DetectSurf(const cv::Mat& gray8, const SurfOptions& options, ImageFeatures* out);
Status DetectSift(const cv::Mat& gray8, const FeatureExtractor::SiftParams& params, bool root_sift,
                  ImageFeatures* out);
Status DetectOrb(const cv::Mat& gray8, const FeatureExtractor::OrbParams& params,
                 ImageFeatures* out);
Status DetectAkaze(const cv::Mat& gray8, const FeatureExtractor::AkazeParams& params,
                   ImageFeatures* out);

}  // namespace helimap::features::internal
