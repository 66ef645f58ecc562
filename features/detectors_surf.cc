// The SURF wrapper lives in its own file so that the rest of the library builds while surf.cc is
// being written.
#include "features/detectors.h"
#include "features/surf.h"

namespace helimap::features::internal {

Status DetectSurf(const cv::Mat& gray8, const SurfOptions& options, ImageFeatures* out) {
  HELIMAP_RETURN_IF_ERROR(
      DetectAndComputeSurf(gray8, options, &out->keypoints, &out->descriptors, cv::Mat()));
  return Status::Ok();
}

}  // namespace helimap::features::internal
