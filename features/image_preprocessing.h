// Image preprocessing shared by the map builder and the rover: contrast equalization and the one
// conversion to 8-bit grey that every detector sees.
//
// The flight-video paper (papers/000, Algorithm 1) equalizes the histogram of the luminance of both
// images before SURF: convert BGR to YCrCb, equalize Y, convert back. Equalizing only the luma
// leaves hue and saturation alone; the detector then runs on the grey conversion of the result.
// CLAHE (contrast-limited adaptive histogram equalization, Zuiderveld 1994) is offered as a local
// alternative that does not let one large dark or bright area dictate the mapping.
//
// Supported inputs everywhere in this library: 8-bit (CV_8U) or 16-bit (CV_16U) images with 1
// (grey), 3 (BGR) or 4 (BGRA, alpha ignored) channels. Equalization runs at the input's depth (a
// 16-bit image is equalized with 65536 bins before it is reduced to 8 bits, so narrow 16-bit ranges
// keep their levels); the reduction 16 -> 8 bits is round(v / 257), which maps 65535 to 255.
#pragma once

#include <opencv2/core.hpp>
#include <string>

#include "base/status.h"

namespace helimap::features {

// Contrast step applied before detection.
enum class Equalization {
  kNone,        // Use the image as it is.
  kGlobalLuma,  // Global histogram equalization of the luminance (Y of YCrCb) channel.
  kClahe,       // CLAHE on the luminance channel (see ClaheParams).
};

// Parameters of CLAHE (cv::CLAHE).
struct ClaheParams {
  double clip_limit = 2.0;  // Contrast limit, a multiple of the mean bin height; > 0.
  int tile_cols = 8;        // Tiles across the image width; 1..256.
  int tile_rows = 8;        // Tiles across the image height; 1..256.

  // Returns InvalidArgument naming the first field out of range.
  Status Check() const;
};

// Returns "none", "global_luma" or "clahe".
const char* EqualizationName(Equalization equalization);
// Parses a name written by EqualizationName(); InvalidArgument for anything else.
Expected<Equalization> EqualizationFromName(const std::string& name);

// Returns OK when `image` is a supported input (see the header comment), else InvalidArgument
// saying what is wrong (empty, depth, channel count).
Status CheckSupportedImage(const cv::Mat& image);

// Equalizes histogram(s) of a grey image, or of the Y channel of a colour image (BGR/BGRA ->
// YCrCb -> equalize Y -> BGR; alpha is kept). Returns an image of the same size, depth and channel
// count as `image`. For 8-bit grey input with kGlobalLuma the result equals cv::equalizeHist.
// Thread-safe.
Expected<cv::Mat> EqualizeImage(const cv::Mat& image, Equalization equalization,
                                const ClaheParams& clahe = ClaheParams());

// Converts a supported image to 8-bit single-channel grey (cv::COLOR_BGR2GRAY weights for colour,
// round(v / 257) for 16-bit). The same function is used by builder and rover so that both see the
// same grey values. Returns a new matrix (never shares data with `image`). Thread-safe.
Expected<cv::Mat> ToGray8(const cv::Mat& image);

// EqualizeImage() followed by ToGray8(): the exact image every detector in this library receives.
Expected<cv::Mat> PreprocessToGray8(const cv::Mat& image, Equalization equalization,
                                    const ClaheParams& clahe = ClaheParams());

}  // namespace helimap::features
