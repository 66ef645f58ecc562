#include <cmath>
#include <opencv2/features2d.hpp>
#include <string>
#include <vector>

#include "features/detectors.h"

namespace helimap::features::internal {
namespace {

// Arandjelovic & Zisserman, "Three things everyone should know to improve object retrieval"
// (CVPR 2012), section 3: L1-normalize each SIFT vector and take the element-wise square root.
// The result has unit L2 norm, so the Euclidean distance between two RootSIFT vectors is a
// monotone function of the Hellinger kernel of the original histograms.
void ToRootSift(cv::Mat* descriptors) {
  for (int r = 0; r < descriptors->rows; ++r) {
    float* row = descriptors->ptr<float>(r);
    double l1 = 0.0;
    for (int c = 0; c < descriptors->cols; ++c) l1 += std::fabs(row[c]);
    const double inv = l1 > 0.0 ? 1.0 / l1 : 0.0;
    for (int c = 0; c < descriptors->cols; ++c) {
      row[c] = static_cast<float>(std::sqrt(std::fabs(row[c]) * inv));
    }
  }
}

}  // namespace

Status DetectSift(const cv::Mat& gray8, const FeatureExtractor::SiftParams& params, bool root_sift,
                  ImageFeatures* out) {
  try {
    // nfeatures = 0: OpenCV keeps all; FeatureExtractor selects afterwards with a total order.
    const int descriptor_type = (params.uint8_descriptors && !root_sift) ? CV_8U : CV_32F;
    cv::Ptr<cv::SIFT> sift =
        cv::SIFT::create(0, params.num_octave_layers, params.contrast_threshold,
                         params.edge_threshold, params.sigma, descriptor_type);
    sift->detectAndCompute(gray8, cv::noArray(), out->keypoints, out->descriptors);
  } catch (const cv::Exception& e) {
    return Status::Internal(std::string("OpenCV SIFT failed: ") + e.what());
  }
  if (out->descriptors.empty()) out->descriptors = cv::Mat(0, 128, CV_32F);
  if (root_sift) ToRootSift(&out->descriptors);
  return Status::Ok();
}

Status DetectOrb(const cv::Mat& gray8, const FeatureExtractor::OrbParams& params,
                 ImageFeatures* out) {
  try {
    cv::Ptr<cv::ORB> orb =
        cv::ORB::create(params.num_candidates, static_cast<float>(params.scale_factor),
                        params.num_levels, params.edge_threshold, /*firstLevel=*/0, /*WTA_K=*/2,
                        params.harris_score ? cv::ORB::HARRIS_SCORE : cv::ORB::FAST_SCORE,
                        params.patch_size, params.fast_threshold);
    orb->detectAndCompute(gray8, cv::noArray(), out->keypoints, out->descriptors);
  } catch (const cv::Exception& e) {
    return Status::Internal(std::string("OpenCV ORB failed: ") + e.what());
  }
  if (out->descriptors.empty()) out->descriptors = cv::Mat(0, 32, CV_8U);
  return Status::Ok();
}

Status DetectAkaze(const cv::Mat& gray8, const FeatureExtractor::AkazeParams& params,
                   ImageFeatures* out) {
  try {
    cv::Ptr<cv::AKAZE> akaze = cv::AKAZE::create(
        params.upright ? cv::AKAZE::DESCRIPTOR_MLDB_UPRIGHT : cv::AKAZE::DESCRIPTOR_MLDB,
        params.descriptor_size, params.descriptor_channels, static_cast<float>(params.threshold),
        params.num_octaves, params.num_octave_layers,
        static_cast<cv::KAZE::DiffusivityType>(params.diffusivity));
    akaze->detectAndCompute(gray8, cv::noArray(), out->keypoints, out->descriptors);
  } catch (const cv::Exception& e) {
    return Status::Internal(std::string("OpenCV AKAZE failed: ") + e.what());
  }
  return Status::Ok();
}

}  // namespace helimap::features::internal
