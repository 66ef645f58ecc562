#include "features/image_preprocessing.h"

#include <cmath>
#include <opencv2/imgproc.hpp>
#include <string>
#include <vector>

namespace helimap::features {
namespace {

// Histogram equalization of a single-channel image of unsigned type T with 2^bits levels, written
// to match OpenCV's equalizeHist (imgproc/src/histogram.cpp) exactly for 8 bits: the first
// occupied level maps to 0, the cumulative count of the following levels is scaled by
// (levels - 1) / (total - count of the first level) and rounded; an image of one level is returned
// as that level.
template <typename T>
cv::Mat EqualizeChannel(const cv::Mat& channel, int levels) {
  std::vector<int64_t> histogram(static_cast<size_t>(levels), 0);
  for (int r = 0; r < channel.rows; ++r) {
    const T* row = channel.ptr<T>(r);
    for (int c = 0; c < channel.cols; ++c) ++histogram[row[c]];
  }
  const int64_t total = static_cast<int64_t>(channel.total());
  int first = 0;
  while (first < levels && histogram[static_cast<size_t>(first)] == 0) ++first;
  std::vector<T> lut(static_cast<size_t>(levels), static_cast<T>(first));
  if (first < levels && histogram[static_cast<size_t>(first)] != total) {
    const double scale =
        (levels - 1.0) / static_cast<double>(total - histogram[static_cast<size_t>(first)]);
    lut[static_cast<size_t>(first)] = 0;
    int64_t sum = 0;
    for (int i = first + 1; i < levels; ++i) {
      sum += histogram[static_cast<size_t>(i)];
      lut[static_cast<size_t>(i)] = cv::saturate_cast<T>(static_cast<double>(sum) * scale);
    }
  }
  cv::Mat out(channel.size(), channel.type());
  for (int r = 0; r < channel.rows; ++r) {
    const T* in_row = channel.ptr<T>(r);
    T* out_row = out.ptr<T>(r);
    for (int c = 0; c < channel.cols; ++c) out_row[c] = lut[in_row[c]];
  }
  return out;
}

// Equalizes one single-channel plane of depth CV_8U or CV_16U.
cv::Mat EqualizePlane(const cv::Mat& plane, Equalization equalization, const ClaheParams& clahe) {
  if (equalization == Equalization::kGlobalLuma) {
    return plane.depth() == CV_8U ? EqualizeChannel<uint8_t>(plane, 256)
                                  : EqualizeChannel<uint16_t>(plane, 65536);
  }
  cv::Ptr<cv::CLAHE> op =
      cv::createCLAHE(clahe.clip_limit, cv::Size(clahe.tile_cols, clahe.tile_rows));
  cv::Mat out;
  op->apply(plane, out);
  return out;
}

}  // namespace

Status ClaheParams::Check() const {
  if (!(clip_limit > 0.0) || !std::isfinite(clip_limit)) {
    return Status::InvalidArgument("ClaheParams.clip_limit must be a finite number > 0, got " +
                                   std::to_string(clip_limit));
  }
  if (tile_cols < 1 || tile_cols > 256) {
    return Status::InvalidArgument("ClaheParams.tile_cols must be in 1..256, got " +
                                   std::to_string(tile_cols));
  }
  if (tile_rows < 1 || tile_rows > 256) {
    return Status::InvalidArgument("ClaheParams.tile_rows must be in 1..256, got " +
                                   std::to_string(tile_rows));
  }
  return Status::Ok();
}

const char* EqualizationName(Equalization equalization) {
  switch (equalization) {
    case Equalization::kNone:
      return "none";
    case Equalization::kGlobalLuma:
      return "global_luma";
    case Equalization::kClahe:
      return "clahe";
  }
  return "unknown";
}

Expected<Equalization> EqualizationFromName(const std::string& name) {
  for (Equalization e : {Equalization::kNone, Equalization::kGlobalLuma, Equalization::kClahe}) {
    if (name == EqualizationName(e)) return e;
  }
  return Status::InvalidArgument("unknown equalization '" + name +
                                 "' (expected none, global_luma or clahe)");
}

Status CheckSupportedImage(const cv::Mat& image) {
  if (image.empty()) return Status::InvalidArgument("image is empty");
  if (image.dims != 2) return Status::InvalidArgument("image must be 2-dimensional");
  if (image.depth() != CV_8U && image.depth() != CV_16U) {
    return Status::InvalidArgument(
        "image depth must be 8-bit or 16-bit unsigned, got OpenCV depth " +
        std::to_string(image.depth()));
  }
  const int channels = image.channels();
  if (channels != 1 && channels != 3 && channels != 4) {
    return Status::InvalidArgument("image must have 1, 3 or 4 channels, got " +
                                   std::to_string(channels));
  }
  return Status::Ok();
}

Expected<cv::Mat> EqualizeImage(const cv::Mat& image, Equalization equalization,
                                const ClaheParams& clahe) {
  HELIMAP_RETURN_IF_ERROR(CheckSupportedImage(image));
  if (equalization == Equalization::kClahe) HELIMAP_RETURN_IF_ERROR(clahe.Check());
  if (equalization == Equalization::kNone) return image.clone();
  try {
    if (image.channels() == 1) return EqualizePlane(image, equalization, clahe);
    cv::Mat bgr;
    cv::Mat alpha;
    if (image.channels() == 4) {
      cv::cvtColor(image, bgr, cv::COLOR_BGRA2BGR);
      cv::extractChannel(image, alpha, 3);
    } else {
      bgr = image;
    }
    cv::Mat ycrcb;
    cv::cvtColor(bgr, ycrcb, cv::COLOR_BGR2YCrCb);
    std::vector<cv::Mat> planes;
    cv::split(ycrcb, planes);
    planes[0] = EqualizePlane(planes[0], equalization, clahe);
    cv::merge(planes, ycrcb);
    cv::Mat out;
    cv::cvtColor(ycrcb, out, cv::COLOR_YCrCb2BGR);
    if (!alpha.empty()) {
      cv::Mat bgra;
      cv::cvtColor(out, bgra, cv::COLOR_BGR2BGRA);
      cv::insertChannel(alpha, bgra, 3);
      out = bgra;
    }
    return out;
  } catch (const cv::Exception& e) {
    return Status::Internal(std::string("equalization failed in OpenCV: ") + e.what());
  }
}

Expected<cv::Mat> ToGray8(const cv::Mat& image) {
  HELIMAP_RETURN_IF_ERROR(CheckSupportedImage(image));
  try {
    cv::Mat gray;
    if (image.channels() == 1) {
      gray = image;
    } else {
      cv::cvtColor(image, gray, image.channels() == 4 ? cv::COLOR_BGRA2GRAY : cv::COLOR_BGR2GRAY);
    }
    cv::Mat out;
    if (gray.depth() == CV_16U) {
      gray.convertTo(out, CV_8U, 1.0 / 257.0);
    } else {
      out = gray.clone();
    }
    return out;
  } catch (const cv::Exception& e) {
    return Status::Internal(std::string("grey conversion failed in OpenCV: ") + e.what());
  }
}

Expected<cv::Mat> PreprocessToGray8(const cv::Mat& image, Equalization equalization,
                                    const ClaheParams& clahe) {
  HELIMAP_ASSIGN_OR_RETURN(cv::Mat equalized, EqualizeImage(image, equalization, clahe));
  return ToGray8(equalized);
}

}  // namespace helimap::features
