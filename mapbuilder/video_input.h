// Keyframes from an aerial video.
//
// A survey video has far more frames than SfM needs, and some are useless (motion blur, black
// frames at start-up, duplicates while hovering). SelectKeyframes() decodes the video with OpenCV,
// tracks corners frame to frame (Shi-Tomasi corners, pyramidal Lucas-Kanade) from the last
// keyframe, and estimates the overlap with it from the median image motion (dx, dy):
// overlap = (1 - |dx| / W) (1 - |dy| / H). A new keyframe is taken when the overlap falls below
// `target_overlap` (or too few tracks survive), choosing a sharp frame: sharpness is the variance
// of the Laplacian, and a frame below `blur_ratio` times the median of recent frames is skipped as
// blurred (if no sharp frame comes before `min_overlap`, the sharpest candidate is taken). Black or
// flat frames (low mean or contrast) are never keyframes; frames with almost no motion are
// duplicates and never chosen. Keyframes are written as PNG files with their timestamps.
#pragma once

#include <opencv2/core.hpp>
#include <string>
#include <vector>

#include "base/status.h"

namespace helimap {
namespace mapbuilder {

struct KeyframeOptions {
  double target_overlap = 0.90;     // Take a keyframe when overlap with the last one drops below.
  double min_overlap = 0.55;        // Never let the overlap fall below this waiting for sharpness.
  double blur_ratio = 0.5;          // Sharpness below this x recent median: blurred, skipped.
  double black_mean_level = 12.0;   // Mean grey below this (0..255): black frame.
  double flat_stddev_level = 4.0;   // Grey standard deviation below this: flat frame.
  int analysis_width = 480;         // Frames are analysed at this width, pixels.
  int max_corners = 400;            // Corners tracked from each keyframe.
  double min_track_fraction = 0.3;  // Fewer of the keyframe's corners tracked: force a keyframe.
  int max_keyframes = 0;            // Stop after N keyframes; 0 = no limit.
  int frame_step = 1;               // Analyse every N-th frame (1 = all).
  Status Check() const;
};

struct Keyframe {
  int frame_index = 0;                 // Index of the frame in the video, 0-based.
  double time_s = 0.0;                 // Presentation time, seconds from the start.
  std::string path;                    // PNG written into the output folder.
  std::string name;                    // File name (relative to the output folder).
  double sharpness = 0.0;              // Variance of the Laplacian at analysis width.
  double overlap_with_previous = 1.0;  // Estimated overlap with the previous keyframe.
};

struct KeyframeResult {
  std::vector<Keyframe> keyframes;
  int frames_decoded = 0;
  int frames_black = 0;
  int frames_blurred = 0;
  int frames_duplicate = 0;
  double fps = 0.0;
  int width = 0;
  int height = 0;
};

// Decodes `video_path` and writes the selected keyframes as `out_dir`/frame_NNNNNN.png. NotFound
// or Corruption when the video cannot be opened or has no decodable frame; a decode error part way
// keeps the keyframes found so far (logged).
Expected<KeyframeResult> SelectKeyframes(const std::string& video_path, const std::string& out_dir,
                                         const KeyframeOptions& options);

// Variance of the Laplacian of an 8-bit grey image (a standard focus measure).
double Sharpness(const cv::Mat& gray8);

}  // namespace mapbuilder
}  // namespace helimap
