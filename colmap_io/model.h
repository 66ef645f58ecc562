// COLMAP 3.8 sparse models: cameras, images and 3-D points, in COLMAP's binary and text files.
//
// COLMAP's `mapper` writes a reconstruction as three files in one folder:
//   cameras.bin / cameras.txt     intrinsics (one camera model per camera)
//   images.bin  / images.txt      registered images: cam_from_world pose, camera, name, 2-D points
//   points3D.bin/ points3D.txt    triangulated points: position, colour, error, track
// The binary layout (little-endian, no magic, no version, no checksum) is documented in
// docs/colmap_io.md and in /work/shared/reference/colmap-3.8.md. Because the files carry no
// checksum, every reader here bounds each count by the bytes that remain before it allocates, and
// a truncated or malformed file is a Status (kCorruption naming the file and the record), never a
// crash or an unbounded allocation. The in-memory parsers (Parse*Bin, Parse*Text) are the same
// code the file readers use and are what `fuzz_colmap_model` exercises.
//
// Conventions (docs/coordinate_frames.md): poses are cam_from_world, x_cam = R(q) * x_world + t,
// q = (qw, qx, qy, qz) unit Hamilton; camera axes x right, y down, z forward; pixel coordinates in
// COLMAP's convention (centre of the top-left pixel at (0.5, 0.5)).
//
// This library depends on helimap_base only and builds in HELIMAP_ROVER_ONLY mode.
#pragma once

#include <array>
#include <cstddef>
#include <cstdint>
#include <map>
#include <string>
#include <vector>

#include "base/status.h"

namespace helimap::colmap {

// ---------------------------------------------------------------------------------------------
// Camera models
// ---------------------------------------------------------------------------------------------

// COLMAP's camera model ids (the int32 stored in cameras.bin and in the database's cameras.model).
enum class CameraModelId : int32_t {
  kSimplePinhole = 0,        // f, cx, cy
  kPinhole = 1,              // fx, fy, cx, cy
  kSimpleRadial = 2,         // f, cx, cy, k
  kRadial = 3,               // f, cx, cy, k1, k2
  kOpenCv = 4,               // fx, fy, cx, cy, k1, k2, p1, p2
  kOpenCvFisheye = 5,        // fx, fy, cx, cy, k1, k2, k3, k4
  kFullOpenCv = 6,           // fx, fy, cx, cy, k1, k2, p1, p2, k3, k4, k5, k6
  kFov = 7,                  // fx, fy, cx, cy, omega
  kSimpleRadialFisheye = 8,  // f, cx, cy, k
  kRadialFisheye = 9,        // f, cx, cy, k1, k2
  kThinPrismFisheye = 10,    // fx, fy, cx, cy, k1, k2, p1, p2, k3, k4, sx1, sy1
};

// Number of camera models COLMAP 3.8 knows (ids 0 .. kNumCameraModels-1).
inline constexpr int kNumCameraModels = 11;

// True when `id` is one of the 11 model ids above.
bool IsValidCameraModelId(int32_t id);

// COLMAP's name of a model, e.g. "OPENCV"; "UNKNOWN" for an invalid id.
const char* CameraModelName(CameraModelId id);

// The model whose COLMAP name is `name` (exact, upper case, e.g. "SIMPLE_RADIAL"); NotFound
// otherwise.
Expected<CameraModelId> CameraModelIdFromName(const std::string& name);

// Number of float64 parameters of a model (3 for SIMPLE_PINHOLE ... 12 for FULL_OPENCV); 0 for an
// invalid id.
int CameraModelNumParams(CameraModelId id);

// ---------------------------------------------------------------------------------------------
// Reconstruction data model
// ---------------------------------------------------------------------------------------------

// The id COLMAP stores for "no 3-D point" (written as int64 -1 in images.bin/images.txt).
inline constexpr int64_t kInvalidPoint3DId = -1;

// One camera (intrinsics). `params` has CameraModelNumParams(model_id) entries in COLMAP's order,
// in pixels (focal lengths, principal point in COLMAP's pixel convention) and unitless distortion.
struct Camera {
  uint32_t camera_id = 0;
  CameraModelId model_id = CameraModelId::kSimplePinhole;
  uint64_t width = 0;   // Image width, pixels.
  uint64_t height = 0;  // Image height, pixels.
  std::vector<double> params;

  bool operator==(const Camera& o) const;
  bool operator!=(const Camera& o) const { return !(*this == o); }
};

// One 2-D observation of an image: pixel position (COLMAP convention) and the 3-D point it
// observes, or kInvalidPoint3DId.
struct Point2D {
  double x = 0.0;  // Pixels, centre of the top-left pixel at 0.5.
  double y = 0.0;  // Pixels.
  int64_t point3d_id = kInvalidPoint3DId;

  bool has_point3d() const { return point3d_id != kInvalidPoint3DId; }
  bool operator==(const Point2D& o) const;
};

// One registered image: cam_from_world pose (x_cam = R(qvec) * x_world + tvec, metres in the model
// frame), its camera, its file name relative to the image folder, and its 2-D points.
struct Image {
  uint32_t image_id = 0;
  std::array<double, 4> qvec = {1.0, 0.0, 0.0, 0.0};  // qw, qx, qy, qz (unit, Hamilton).
  std::array<double, 3> tvec = {0.0, 0.0, 0.0};       // Translation of cam_from_world.
  uint32_t camera_id = 0;
  std::string name;  // No '\0'; no whitespace if the model is to be written as text.
  std::vector<Point2D> points2d;

  bool operator==(const Image& o) const;
  bool operator!=(const Image& o) const { return !(*this == o); }
};

// One observation of a 3-D point: the image and the index into that image's points2d.
struct TrackElement {
  uint32_t image_id = 0;
  uint32_t point2d_idx = 0;

  bool operator==(const TrackElement& o) const {
    return image_id == o.image_id && point2d_idx == o.point2d_idx;
  }
};

// One triangulated point: world position (metres in the model frame), colour, mean reprojection
// error (pixels; COLMAP writes -1 when unknown) and its track.
struct Point3D {
  int64_t point3d_id = 0;  // Non-negative (uint64 in points3D.bin, values above 2^63 rejected).
  std::array<double, 3> xyz = {0.0, 0.0, 0.0};
  std::array<uint8_t, 3> rgb = {0, 0, 0};
  double error = -1.0;  // Pixels.
  std::vector<TrackElement> track;

  bool operator==(const Point3D& o) const;
  bool operator!=(const Point3D& o) const { return !(*this == o); }
};

// A whole sparse model. Maps are keyed by id (ordered, so writes are deterministic). Plain value
// type; thread-compatible.
struct Reconstruction {
  std::map<uint32_t, Camera> cameras;
  std::map<uint32_t, Image> images;
  std::map<int64_t, Point3D> points3d;

  bool operator==(const Reconstruction& o) const;
  bool operator!=(const Reconstruction& o) const { return !(*this == o); }
};

// ---------------------------------------------------------------------------------------------
// Files
// ---------------------------------------------------------------------------------------------

// Reads cameras.bin, images.bin and points3D.bin from `dir` (e.g. "sparse/0"), then checks the
// cross-references with ValidateReconstruction(). NotFound when a file is missing; Corruption
// (naming the file and the record) when a file is truncated, has trailing bytes, an unknown camera
// model, a duplicate id or a dangling reference.
Expected<Reconstruction> ReadBinaryModel(const std::string& dir);

// Writes cameras.bin, images.bin and points3D.bin into `dir` (created if missing), each file
// atomically (temporary + fsync + rename), in COLMAP 3.8's layout, ids in ascending order. Fails
// with InvalidArgument, before writing anything, when `rec` does not pass ValidateReconstruction().
Status WriteBinaryModel(const Reconstruction& rec, const std::string& dir);

// Reads cameras.txt, images.txt and points3D.txt from `dir`, as `colmap model_converter
// --output_type TXT` writes them ('#' comment lines, one line per camera/point, two lines per
// image), then validates as ReadBinaryModel() does. Errors name the file and the line number.
Expected<Reconstruction> ReadTextModel(const std::string& dir);

// Writes cameras.txt, images.txt and points3D.txt into `dir` (created if missing), atomically per
// file, in COLMAP 3.8's text format with the shortest decimal that reads back to the same double
// (round-trips exactly). InvalidArgument if `rec` fails validation or an image name contains
// whitespace.
Status WriteTextModel(const Reconstruction& rec, const std::string& dir);

// In-memory parsers of the binary files (`data` may be null when `size` is 0). They accept exactly
// the bytes COLMAP writes: a truncated buffer, trailing bytes, a count larger than the bytes left,
// an unknown camera model, a duplicate id or a name without its '\0' is a Corruption error naming
// the record. They do not check cross-references (see ValidateReconstruction()). Used by the file
// readers and by the fuzzer.
Expected<std::map<uint32_t, Camera>> ParseCamerasBin(const uint8_t* data, size_t size);
Expected<std::map<uint32_t, Image>> ParseImagesBin(const uint8_t* data, size_t size);
Expected<std::map<int64_t, Point3D>> ParsePoints3DBin(const uint8_t* data, size_t size);

// Serializers producing exactly the bytes of cameras.bin, images.bin and points3D.bin.
std::string SerializeCamerasBin(const std::map<uint32_t, Camera>& cameras);
std::string SerializeImagesBin(const std::map<uint32_t, Image>& images);
std::string SerializePoints3DBin(const std::map<int64_t, Point3D>& points3d);

// In-memory parsers and serializers of the text files. Parse errors name the line number.
Expected<std::map<uint32_t, Camera>> ParseCamerasText(const std::string& text);
Expected<std::map<uint32_t, Image>> ParseImagesText(const std::string& text);
Expected<std::map<int64_t, Point3D>> ParsePoints3DText(const std::string& text);
std::string SerializeCamerasText(const std::map<uint32_t, Camera>& cameras);
std::string SerializeImagesText(const std::map<uint32_t, Image>& images);
std::string SerializePoints3DText(const std::map<int64_t, Point3D>& points3d);

// Checks that `rec` is self-consistent: each camera's params match its model's count; each image's
// camera exists; each observed point3d_id exists and its track contains that (image, index); each
// track element names an existing image and a points2d index in range that points back to the
// point. Corruption with a message naming the first offending id otherwise.
Status ValidateReconstruction(const Reconstruction& rec);

// ---------------------------------------------------------------------------------------------
// Small helpers
// ---------------------------------------------------------------------------------------------

// Row-major 3x3 rotation matrix of a unit quaternion (qw, qx, qy, qz), Hamilton convention. The
// quaternion is normalized first; a zero quaternion gives the identity.
std::array<double, 9> RotationMatrixFromQuaternion(const std::array<double, 4>& qvec);

// Camera centre in world coordinates, -R(q)^T t (metres in the model frame).
std::array<double, 3> ImageCentre(const Image& image);

// Mean of the points' stored reprojection errors (pixels), over points with error >= 0, as
// `colmap model_analyzer` reports it; 0 when no point has an error.
double MeanReprojectionError(const Reconstruction& rec);

// Number of registered images. COLMAP writes only registered images into a model, so this is
// rec.images.size(); kept as a named helper so that callers say what they mean.
size_t NumRegisteredImages(const Reconstruction& rec);

// Total number of 2-D observations that have a 3-D point (the sum of all track lengths).
size_t NumObservations(const Reconstruction& rec);

// Mean track length over all 3-D points; 0 for a model without points.
double MeanTrackLength(const Reconstruction& rec);

}  // namespace helimap::colmap
