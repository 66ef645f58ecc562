// Image input for the map builder: listing a folder of stills, reading their EXIF through
// OpenImageIO (focal length, focal-plane resolution, capture time, GPS), turning that into an
// intrinsics prior scaled to the pixel size actually decoded, and decoding pixels for the feature
// extractor (8-bit, whatever the file's bit depth).
//
// Why the scaling matters: EXIF FocalPlaneX/YResolution and PixelX/YDimension usually describe the
// sensor's original image. A user who resized 4000x3000 photographs to 1600x1200 (as in
// ../shared/datasets/caliterra) keeps that EXIF, so a focal length in pixels computed from it must
// be multiplied by decoded_width / exif_width.
#pragma once

#include <opencv2/core.hpp>
#include <optional>
#include <string>
#include <vector>

#include "base/status.h"

namespace helimap {
namespace mapbuilder {

// A camera model and its parameters in COLMAP's order and pixel convention (centre of the
// top-left pixel at (0.5, 0.5)), for a given image size.
struct CameraIntrinsics {
  std::string model = "SIMPLE_RADIAL";  // COLMAP model name (SIMPLE_PINHOLE, PINHOLE, ...).
  int width = 0;                        // Pixels.
  int height = 0;                       // Pixels.
  std::vector<double> params;           // COLMAP parameter order for `model`.
  std::string source;                   // Where it came from ("exif focal plane", "cameras.json").
  // Focal length in pixels (params[0] for every supported model).
  double focal_px() const { return params.empty() ? 0.0 : params[0]; }
};

// Number of parameters of a COLMAP camera model, or -1 when the name is unknown.
int CameraModelNumParams(const std::string& model);
// COLMAP's numeric model id (SIMPLE_PINHOLE 0 ... THIN_PRISM_FISHEYE 10), or -1.
int CameraModelId(const std::string& model);
// COLMAP model name of an id, or "" when unknown.
std::string CameraModelName(int model_id);

// Reads a `cameras.json` of the project's form {"model":..,"width":..,"height":..,"params":[..]}.
// Errors name the file and the problem (unknown model, wrong parameter count, ...).
Expected<CameraIntrinsics> ReadCamerasJson(const std::string& path);
// ReadCamerasJson() on text already read; `origin` (the path) prefixes the errors and becomes
// CameraIntrinsics::source.
Expected<CameraIntrinsics> ParseCamerasJson(const std::string& text, const std::string& origin);

// Rescales intrinsics to a new image size (focal lengths and principal point scale with the
// size; distortion coefficients are dimensionless and stay).
CameraIntrinsics ScaleIntrinsics(const CameraIntrinsics& in, int new_width, int new_height);

// A geodetic GPS fix from EXIF or a telemetry file.
struct GpsFix {
  double lat_deg = 0.0;
  double lon_deg = 0.0;
  double alt_m = 0.0;    // Above the ellipsoid or sea level as the source gives it.
  bool has_alt = false;  // False when the source had no altitude.
};

// What EXIF says about one image (fields absent from the file stay unset).
struct ExifInfo {
  std::optional<double> focal_length_mm;
  std::optional<double> focal_length_35mm;            // 35 mm-equivalent focal length.
  std::optional<double> focal_plane_x_res_px_per_mm;  // Converted from the EXIF unit.
  std::optional<double> focal_plane_y_res_px_per_mm;
  std::optional<int> exif_width;  // PixelXDimension (often the original's).
  std::optional<int> exif_height;
  std::optional<double> capture_time_s;  // DateTimeOriginal (+ sub-seconds), Unix seconds UTC.
  std::optional<GpsFix> gps;
  std::string make;
  std::string camera_model;
};

// One input image, as listed and probed (header and EXIF only; pixels are decoded later).
struct ImageRecord {
  std::string path;  // Full path to the file.
  std::string name;  // Name relative to the image folder (unique; COLMAP's image name).
  int width = 0;     // Decoded pixel size.
  int height = 0;
  int channels = 0;
  std::string format;  // OpenImageIO format name ("jpeg", "png", "tiff").
  int bits_per_sample = 8;
  ExifInfo exif;
  std::optional<double> time_s;  // Capture time (EXIF, video timestamp or telemetry), seconds.
  std::optional<GpsFix> gps;     // GPS for this image from EXIF or a side file.
};

// An image that was not used, and why.
struct SkippedImage {
  std::string name;
  std::string reason;
};

// Options of the folder scan.
struct ImageScanOptions {
  bool recursive = false;  // Descend into sub-folders (names keep the relative path).
  int max_images = 0;      // Keep the first N (sorted by name); 0 keeps all.
  Status Check() const;
};

// The usable images of a folder and the files that were skipped.
struct ImageScanResult {
  std::vector<ImageRecord> images;  // Sorted by name.
  std::vector<SkippedImage> skipped;
};

// Lists image files (by extension: jpg jpeg png tif tiff bmp pnm ppm pgm exr) in `dir`, sorted
// by name, and probes each one's header and EXIF. A file whose header cannot be read is put in
// `skipped` with the reason; NotFound when `dir` does not exist.
Expected<ImageScanResult> ScanImageFolder(const std::string& dir, const ImageScanOptions& options);

// Probes one file's header and EXIF without decoding the pixels.
Expected<ImageRecord> ProbeImage(const std::string& path, const std::string& name);

// Parses an EXIF "YYYY:MM:DD HH:MM:SS" time (+ optional sub-second digits) as UTC Unix seconds.
std::optional<double> ParseExifDateTime(const std::string& text, const std::string& subsec = "");

// The intrinsics prior of an image: from EXIF focal length and focal-plane resolution (scaled to
// the decoded size), else from the 35 mm-equivalent focal length, else COLMAP's default guess
// (focal = 1.2 * max(width, height)). `model` is SIMPLE_PINHOLE, SIMPLE_RADIAL, RADIAL, PINHOLE or
// OPENCV; distortion starts at zero, the principal point at the image centre.
CameraIntrinsics IntrinsicsPriorFromExif(const ImageRecord& image,
                                         const std::string& model = "SIMPLE_RADIAL");

// Decodes an image into an 8-bit cv::Mat (1 channel for gray files, 3 channels BGR otherwise);
// 16-bit and float files are rescaled to 8 bits. A truncated or corrupt file is an IoError or
// Corruption naming the path, never a crash.
Expected<cv::Mat> LoadImage8(const std::string& path);

}  // namespace mapbuilder
}  // namespace helimap
