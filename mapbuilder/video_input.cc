#include "mapbuilder/video_input.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <deque>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <opencv2/video/tracking.hpp>
#include <opencv2/videoio.hpp>

#include "base/file_util.h"
#include "base/logging.h"

namespace helimap {
namespace mapbuilder {

Status KeyframeOptions::Check() const {
  if (!(target_overlap > 0.0 && target_overlap < 1.0)) {
    return Status::InvalidArgument("KeyframeOptions.target_overlap must be in (0, 1)");
  }
  if (!(min_overlap > 0.0 && min_overlap <= target_overlap)) {
    return Status::InvalidArgument("KeyframeOptions.min_overlap must be in (0, target_overlap]");
  }
  if (!(blur_ratio >= 0.0 && blur_ratio < 1.0)) {
    return Status::InvalidArgument("KeyframeOptions.blur_ratio must be in [0, 1)");
  }
  if (analysis_width < 64) {
    return Status::InvalidArgument("KeyframeOptions.analysis_width must be >= 64");
  }
  if (max_corners < 20) return Status::InvalidArgument("KeyframeOptions.max_corners must be >= 20");
  if (!(min_track_fraction > 0.0 && min_track_fraction < 1.0)) {
    return Status::InvalidArgument("KeyframeOptions.min_track_fraction must be in (0, 1)");
  }
  if (max_keyframes < 0) return Status::InvalidArgument("KeyframeOptions.max_keyframes >= 0");
  if (frame_step < 1) return Status::InvalidArgument("KeyframeOptions.frame_step must be >= 1");
  return Status::Ok();
}

double Sharpness(const cv::Mat& gray8) {
  cv::Mat lap;
  cv::Laplacian(gray8, lap, CV_32F);
  cv::Scalar mean, stddev;
  cv::meanStdDev(lap, mean, stddev);
  return stddev[0] * stddev[0];
}

namespace {

double Median(std::vector<double> v) {
  if (v.empty()) return 0.0;
  std::nth_element(v.begin(), v.begin() + static_cast<long>(v.size() / 2), v.end());
  return v[v.size() / 2];
}

}  // namespace

Expected<KeyframeResult> SelectKeyframes(const std::string& video_path, const std::string& out_dir,
                                         const KeyframeOptions& options) {
  HELIMAP_RETURN_IF_ERROR(options.Check());
  if (!PathExists(video_path)) return Status::NotFound(video_path + ": no such video file");
  cv::VideoCapture cap(video_path);
  if (!cap.isOpened()) {
    return Status::Corruption(video_path + ": cannot open video (unsupported codec or corrupt)");
  }
  HELIMAP_RETURN_IF_ERROR(CreateDirectories(out_dir));
  KeyframeResult result;
  result.fps = cap.get(cv::CAP_PROP_FPS);
  if (!(result.fps > 0.0 && result.fps < 1000.0)) result.fps = 30.0;
  const double total_frames = cap.get(cv::CAP_PROP_FRAME_COUNT);
  Progress progress("video: frames analysed",
                    total_frames > 0 ? static_cast<long long>(total_frames) : 0);

  // State relative to the last keyframe.
  cv::Mat prev_small;
  cv::Mat window;  // Hanning window of the phase correlation, at the analysis size.
  std::vector<cv::Point2f> key_pts, cur_pts;
  std::deque<double> recent_sharpness;
  bool waiting = false;  // Overlap below target: looking for a sharp frame.
  cv::Mat best_candidate;
  int best_candidate_index = -1;
  double best_candidate_time = 0.0, best_candidate_sharpness = -1.0, best_candidate_overlap = 1.0;
  double scale = 1.0;

  auto write_keyframe = [&](const cv::Mat& frame, int index, double time_s, double sharpness,
                            double overlap) -> Status {
    char name[64];
    std::snprintf(name, sizeof(name), "frame_%06d.png", index);
    Keyframe k;
    k.frame_index = index;
    k.time_s = time_s;
    k.name = name;
    k.path = out_dir + "/" + name;
    k.sharpness = sharpness;
    k.overlap_with_previous = overlap;
    std::vector<uchar> png;
    if (!cv::imencode(".png", frame, png)) {
      return Status::IoError(k.path + ": PNG encoding failed");
    }
    HELIMAP_RETURN_IF_ERROR(WriteFileAtomically(k.path, png.data(), png.size()));
    result.keyframes.push_back(k);
    return Status::Ok();
  };
  size_t key_corners = 0;  // Corners found at the last keyframe.
  auto reset_tracks = [&](const cv::Mat& small) {
    key_pts.clear();
    cv::goodFeaturesToTrack(small, key_pts, options.max_corners, 0.01, 8.0);
    cur_pts = key_pts;
    key_corners = key_pts.size();
  };

  cv::Mat frame;
  int index = -1;
  while (true) {
    bool ok = false;
    try {
      ok = cap.read(frame);
    } catch (const cv::Exception& e) {
      HLOG(WARNING) << video_path << ": decode error after frame " << index << ": " << e.what();
      break;
    }
    if (!ok || frame.empty()) break;
    ++index;
    ++result.frames_decoded;
    if (total_frames > 0)
      progress.Update(std::min<long long>(index + 1, static_cast<long long>(total_frames)));
    if (index % options.frame_step != 0) continue;
    double time_s = cap.get(cv::CAP_PROP_POS_MSEC) / 1000.0;
    if (!(time_s >= 0.0) || (index > 0 && time_s == 0.0)) time_s = index / result.fps;
    // OpenCV reports the time of the next frame with some backends; the index is exact.
    time_s = index / result.fps;
    if (result.width == 0) {
      result.width = frame.cols;
      result.height = frame.rows;
      scale = std::min(1.0, static_cast<double>(options.analysis_width) / frame.cols);
    }
    cv::Mat gray, small;
    if (frame.channels() == 3) {
      cv::cvtColor(frame, gray, cv::COLOR_BGR2GRAY);
    } else if (frame.channels() == 4) {
      cv::cvtColor(frame, gray, cv::COLOR_BGRA2GRAY);
    } else {
      gray = frame;
    }
    if (gray.depth() != CV_8U) gray.convertTo(gray, CV_8U, 1.0 / 256.0);
    cv::resize(gray, small, cv::Size(), scale, scale, cv::INTER_AREA);
    cv::Scalar mean, stddev;
    cv::meanStdDev(small, mean, stddev);
    if (mean[0] < options.black_mean_level || stddev[0] < options.flat_stddev_level) {
      ++result.frames_black;
      continue;  // Keep tracking state: the next good frame is compared with prev_small.
    }
    const double sharp = Sharpness(small);
    recent_sharpness.push_back(sharp);
    if (recent_sharpness.size() > 31) recent_sharpness.pop_front();
    const double median_sharp =
        Median(std::vector<double>(recent_sharpness.begin(), recent_sharpness.end()));
    const bool blurred = sharp < options.blur_ratio * median_sharp;

    if (result.keyframes.empty()) {
      if (blurred) {
        ++result.frames_blurred;
        continue;
      }
      HELIMAP_RETURN_IF_ERROR(write_keyframe(frame, index, time_s, sharp, 1.0));
      reset_tracks(small);
      prev_small = small;
      continue;
    }
    // Track from the previous analysed frame.
    double overlap = 1.0;
    int alive = 0;
    if (!cur_pts.empty() && !prev_small.empty()) {
      // The global shift by phase correlation seeds the tracks: a sparse survey video moves by a
      // quarter of the frame or more between frames, beyond what the LK pyramid captures on its
      // own (its tracks then slide to near-zero motion and the overlap reads far too high).
      cv::Mat a, b;
      prev_small.convertTo(a, CV_32F);
      small.convertTo(b, CV_32F);
      if (window.size() != a.size()) cv::createHanningWindow(window, a.size(), CV_32F);
      const cv::Point2d shift = cv::phaseCorrelate(a, b, window);
      std::vector<cv::Point2f> next(cur_pts.size());
      for (size_t i = 0; i < cur_pts.size(); ++i) {
        next[i] =
            cur_pts[i] + cv::Point2f(static_cast<float>(shift.x), static_cast<float>(shift.y));
      }
      std::vector<uchar> st;
      std::vector<float> err;
      cv::calcOpticalFlowPyrLK(
          prev_small, small, cur_pts, next, st, err, cv::Size(21, 21), 3,
          cv::TermCriteria(cv::TermCriteria::COUNT | cv::TermCriteria::EPS, 30, 0.01),
          cv::OPTFLOW_USE_INITIAL_FLOW);
      std::vector<cv::Point2f> k2, c2;
      std::vector<double> dx, dy;
      for (size_t i = 0; i < next.size(); ++i) {
        if (!st[i]) continue;
        if (next[i].x < 0 || next[i].y < 0 || next[i].x >= small.cols || next[i].y >= small.rows) {
          continue;
        }
        k2.push_back(key_pts[i]);
        c2.push_back(next[i]);
        dx.push_back(next[i].x - key_pts[i].x);
        dy.push_back(next[i].y - key_pts[i].y);
      }
      key_pts = k2;
      cur_pts = c2;
      alive = static_cast<int>(c2.size());
      if (!dx.empty()) {
        const double mdx = std::abs(Median(dx)), mdy = std::abs(Median(dy));
        overlap = std::max(0.0, 1.0 - mdx / small.cols) * std::max(0.0, 1.0 - mdy / small.rows);
      }
    }
    prev_small = small;
    // Lost: too few of the keyframe's own corners survive (a 256x192 frame has fewer corners than
    // max_corners, so a fraction of max_corners read every frame as lost: all became keyframes).
    const bool lost =
        alive < options.min_track_fraction * static_cast<double>(key_corners) || alive < 12;
    if (lost && alive < 12) overlap = std::min(overlap, options.min_overlap);
    if (overlap > 0.995 && !lost) {
      ++result.frames_duplicate;
      continue;
    }
    if (overlap >= options.target_overlap && !lost) continue;
    waiting = true;
    if (blurred) ++result.frames_blurred;
    if (sharp > best_candidate_sharpness) {
      best_candidate = frame.clone();
      best_candidate_index = index;
      best_candidate_time = time_s;
      best_candidate_sharpness = sharp;
      best_candidate_overlap = overlap;
    }
    const bool take_now = !blurred;
    const bool forced = overlap <= options.min_overlap || lost;
    if (take_now || forced) {
      if (take_now) {
        HELIMAP_RETURN_IF_ERROR(write_keyframe(frame, index, time_s, sharp, overlap));
      } else {
        HLOG(WARNING) << video_path << ": no sharp frame before the overlap fell to " << overlap
                      << "; taking frame " << best_candidate_index;
        HELIMAP_RETURN_IF_ERROR(write_keyframe(best_candidate, best_candidate_index,
                                               best_candidate_time, best_candidate_sharpness,
                                               best_candidate_overlap));
      }
      waiting = false;
      best_candidate.release();
      best_candidate_sharpness = -1.0;
      reset_tracks(small);
      if (options.max_keyframes > 0 &&
          static_cast<int>(result.keyframes.size()) >= options.max_keyframes) {
        break;
      }
    }
  }
  (void)waiting;
  if (result.frames_decoded == 0) {
    return Status::Corruption(video_path + ": no decodable frame");
  }
  if (result.keyframes.empty()) {
    return Status::FailedPrecondition(video_path + ": every frame was black, flat or blurred");
  }
  HLOG(INFO) << video_path << ": " << result.frames_decoded << " frames, "
             << result.keyframes.size() << " keyframes (" << result.frames_black << " black, "
             << result.frames_blurred << " blurred, " << result.frames_duplicate << " duplicate)";
  return result;
}

}  // namespace mapbuilder
}  // namespace helimap
