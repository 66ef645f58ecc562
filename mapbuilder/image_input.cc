#include "mapbuilder/image_input.h"

#include <OpenImageIO/imageio.h>

#include <algorithm>
#include <cctype>
#include <cmath>
#include <ctime>
#include <filesystem>
#include <nlohmann/json.hpp>
#include <opencv2/imgproc.hpp>

#include "base/file_util.h"
#include "base/logging.h"

namespace helimap {
namespace mapbuilder {
namespace {

struct ModelSpec {
  const char* name;
  int id;
  int num_params;
};
constexpr ModelSpec kModels[] = {
    {"SIMPLE_PINHOLE", 0, 3},
    {"PINHOLE", 1, 4},
    {"SIMPLE_RADIAL", 2, 4},
    {"RADIAL", 3, 5},
    {"OPENCV", 4, 8},
    {"OPENCV_FISHEYE", 5, 8},
    {"FULL_OPENCV", 6, 12},
    {"FOV", 7, 5},
    {"SIMPLE_RADIAL_FISHEYE", 8, 4},
    {"RADIAL_FISHEYE", 9, 5},
    {"THIN_PRISM_FISHEYE", 10, 12},
};

std::string Lower(std::string s) {
  for (char& c : s) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  return s;
}

bool HasImageExtension(const std::filesystem::path& p) {
  static const char* kExt[] = {".jpg", ".jpeg", ".png", ".tif", ".tiff", ".bmp",
                               ".pnm", ".ppm",  ".pgm", ".exr", ".jp2"};
  const std::string ext = Lower(p.extension().string());
  for (const char* e : kExt) {
    if (ext == e) return true;
  }
  return false;
}

// Degrees from an EXIF rational triple (degrees, minutes, seconds).
std::optional<double> DmsAttribute(const OIIO::ImageSpec& spec, const char* name) {
  const OIIO::ParamValue* p = spec.find_attribute(name);
  if (p == nullptr) return std::nullopt;
  if (p->type() == OIIO::TypeDesc(OIIO::TypeDesc::FLOAT, 3)) {
    const float* v = static_cast<const float*>(p->data());
    return v[0] + v[1] / 60.0 + v[2] / 3600.0;
  }
  if (p->type().basetype == OIIO::TypeDesc::FLOAT && p->type().numelements() == 1) {
    return *static_cast<const float*>(p->data());
  }
  return std::nullopt;
}

std::optional<double> FloatAttribute(const OIIO::ImageSpec& spec, const char* name) {
  const OIIO::ParamValue* p = spec.find_attribute(name);
  if (p == nullptr) return std::nullopt;
  const float v = spec.get_float_attribute(name, std::nanf(""));
  if (!std::isfinite(v)) return std::nullopt;
  return static_cast<double>(v);
}

ExifInfo ReadExif(const OIIO::ImageSpec& spec) {
  ExifInfo e;
  e.make = spec.get_string_attribute("Make");
  e.camera_model = spec.get_string_attribute("Model");
  if (auto f = FloatAttribute(spec, "Exif:FocalLength"); f && *f > 0) e.focal_length_mm = f;
  if (auto f = FloatAttribute(spec, "Exif:FocalLengthIn35mmFilm"); f && *f > 0) {
    e.focal_length_35mm = f;
  }
  // EXIF FocalPlaneResolutionUnit: 2 = inch, 3 = cm, 4 = mm, 5 = micrometre.
  double mm_per_unit = 25.4;
  switch (spec.get_int_attribute("Exif:FocalPlaneResolutionUnit", 2)) {
    case 3:
      mm_per_unit = 10.0;
      break;
    case 4:
      mm_per_unit = 1.0;
      break;
    case 5:
      mm_per_unit = 0.001;
      break;
    default:
      mm_per_unit = 25.4;
      break;
  }
  if (auto r = FloatAttribute(spec, "Exif:FocalPlaneXResolution"); r && *r > 0) {
    e.focal_plane_x_res_px_per_mm = *r / mm_per_unit;
  }
  if (auto r = FloatAttribute(spec, "Exif:FocalPlaneYResolution"); r && *r > 0) {
    e.focal_plane_y_res_px_per_mm = *r / mm_per_unit;
  }
  if (int w = spec.get_int_attribute("Exif:PixelXDimension", 0); w > 0) e.exif_width = w;
  if (int h = spec.get_int_attribute("Exif:PixelYDimension", 0); h > 0) e.exif_height = h;
  std::string dt = spec.get_string_attribute("Exif:DateTimeOriginal");
  if (dt.empty()) dt = spec.get_string_attribute("DateTime");
  if (!dt.empty()) {
    e.capture_time_s = ParseExifDateTime(dt, spec.get_string_attribute("Exif:SubsecTimeOriginal"));
  }
  auto lat = DmsAttribute(spec, "GPS:Latitude");
  auto lon = DmsAttribute(spec, "GPS:Longitude");
  if (lat && lon) {
    GpsFix g;
    g.lat_deg = *lat * (Lower(spec.get_string_attribute("GPS:LatitudeRef")) == "s" ? -1.0 : 1.0);
    g.lon_deg = *lon * (Lower(spec.get_string_attribute("GPS:LongitudeRef")) == "w" ? -1.0 : 1.0);
    if (auto alt = FloatAttribute(spec, "GPS:Altitude")) {
      g.alt_m = *alt * (spec.get_int_attribute("GPS:AltitudeRef", 0) == 1 ? -1.0 : 1.0);
      g.has_alt = true;
    }
    if (std::isfinite(g.lat_deg) && std::isfinite(g.lon_deg) && std::abs(g.lat_deg) <= 90.0 &&
        !(g.lat_deg == 0.0 && g.lon_deg == 0.0)) {
      e.gps = g;
    }
  }
  return e;
}

}  // namespace

int CameraModelNumParams(const std::string& model) {
  for (const auto& m : kModels) {
    if (model == m.name) return m.num_params;
  }
  return -1;
}

int CameraModelId(const std::string& model) {
  for (const auto& m : kModels) {
    if (model == m.name) return m.id;
  }
  return -1;
}

std::string CameraModelName(int model_id) {
  for (const auto& m : kModels) {
    if (model_id == m.id) return m.name;
  }
  return "";
}

Expected<CameraIntrinsics> ReadCamerasJson(const std::string& path) {
  HELIMAP_ASSIGN_OR_RETURN(const std::string text, ReadFileToString(path));
  return ParseCamerasJson(text, path);
}

Expected<CameraIntrinsics> ParseCamerasJson(const std::string& text, const std::string& path) {
  nlohmann::json j;
  try {
    j = nlohmann::json::parse(text);
  } catch (const std::exception& e) {
    return Status::Corruption(path + ": not valid JSON (" + e.what() + ")");
  }
  CameraIntrinsics c;
  try {
    c.model = j.at("model").get<std::string>();
    c.width = j.at("width").get<int>();
    c.height = j.at("height").get<int>();
    c.params = j.at("params").get<std::vector<double>>();
  } catch (const std::exception& e) {
    return Status::Corruption(path + ": expected {model, width, height, params}: " + e.what());
  }
  const int n = CameraModelNumParams(c.model);
  if (n < 0) return Status::Corruption(path + ": unknown camera model '" + c.model + "'");
  if (static_cast<int>(c.params.size()) != n) {
    return Status::Corruption(path + ": model " + c.model + " needs " + std::to_string(n) +
                              " params, file has " + std::to_string(c.params.size()));
  }
  if (c.width <= 0 || c.height <= 0 || !(c.params[0] > 0.0)) {
    return Status::Corruption(path + ": width, height and focal length must be positive");
  }
  c.source = path;
  return c;
}

CameraIntrinsics ScaleIntrinsics(const CameraIntrinsics& in, int new_width, int new_height) {
  CameraIntrinsics out = in;
  if (in.width == new_width && in.height == new_height) return out;
  const double sx = static_cast<double>(new_width) / in.width;
  const double sy = static_cast<double>(new_height) / in.height;
  out.width = new_width;
  out.height = new_height;
  auto& p = out.params;
  const std::string& m = in.model;
  if (m == "SIMPLE_PINHOLE" || m == "SIMPLE_RADIAL" || m == "RADIAL" ||
      m == "SIMPLE_RADIAL_FISHEYE" || m == "RADIAL_FISHEYE" || m == "FOV") {
    p[0] *= 0.5 * (sx + sy);
    p[1] *= sx;
    p[2] *= sy;
  } else {  // fx, fy, cx, cy first.
    p[0] *= sx;
    p[1] *= sy;
    p[2] *= sx;
    p[3] *= sy;
  }
  return out;
}

Status ImageScanOptions::Check() const {
  if (max_images < 0) return Status::InvalidArgument("ImageScanOptions.max_images must be >= 0");
  return Status::Ok();
}

std::optional<double> ParseExifDateTime(const std::string& text, const std::string& subsec) {
  std::tm tm{};
  int y = 0, mo = 0, d = 0, h = 0, mi = 0, s = 0;
  if (std::sscanf(text.c_str(), "%d:%d:%d %d:%d:%d", &y, &mo, &d, &h, &mi, &s) != 6 &&
      std::sscanf(text.c_str(), "%d-%d-%d %d:%d:%d", &y, &mo, &d, &h, &mi, &s) != 6) {
    return std::nullopt;
  }
  if (y < 1900 || mo < 1 || mo > 12 || d < 1 || d > 31) return std::nullopt;
  tm.tm_year = y - 1900;
  tm.tm_mon = mo - 1;
  tm.tm_mday = d;
  tm.tm_hour = h;
  tm.tm_min = mi;
  tm.tm_sec = s;
  double t = static_cast<double>(timegm(&tm));
  std::string digits;
  for (char c : subsec) {
    if (std::isdigit(static_cast<unsigned char>(c))) digits.push_back(c);
  }
  if (!digits.empty()) t += std::stod("0." + digits);
  return t;
}

Expected<ImageRecord> ProbeImage(const std::string& path, const std::string& name) {
  auto in = OIIO::ImageInput::open(path);
  if (!in) {
    std::string err = OIIO::geterror();
    if (!PathExists(path)) return Status::NotFound(path + ": no such file");
    return Status::Corruption(path + ": cannot read image header (" + err + ")");
  }
  const OIIO::ImageSpec& spec = in->spec();
  ImageRecord r;
  r.path = path;
  r.name = name;
  r.width = spec.width;
  r.height = spec.height;
  r.channels = spec.nchannels;
  r.format = in->format_name();
  r.bits_per_sample = static_cast<int>(spec.format.size() * 8);
  if (r.width <= 0 || r.height <= 0 || r.channels <= 0) {
    return Status::Corruption(path + ": image has no pixels");
  }
  r.exif = ReadExif(spec);
  r.time_s = r.exif.capture_time_s;
  r.gps = r.exif.gps;
  in->close();
  return r;
}

Expected<ImageScanResult> ScanImageFolder(const std::string& dir, const ImageScanOptions& options) {
  HELIMAP_RETURN_IF_ERROR(options.Check());
  namespace fs = std::filesystem;
  std::error_code ec;
  if (!fs::is_directory(dir, ec)) {
    return Status::NotFound(dir + ": not a directory (give --images a folder of images)");
  }
  std::vector<fs::path> files;
  auto add = [&](const fs::directory_entry& e) {
    if (e.is_regular_file() && HasImageExtension(e.path())) files.push_back(e.path());
  };
  if (options.recursive) {
    for (const auto& e : fs::recursive_directory_iterator(dir, ec)) add(e);
  } else {
    for (const auto& e : fs::directory_iterator(dir, ec)) add(e);
  }
  if (ec) return Status::IoError(dir + ": cannot list (" + ec.message() + ")");
  std::sort(files.begin(), files.end());
  if (options.max_images > 0 && static_cast<int>(files.size()) > options.max_images) {
    files.resize(static_cast<size_t>(options.max_images));
  }
  ImageScanResult result;
  for (const auto& f : files) {
    // Lexical, not fs::relative(): a folder of symlinks (e.g. a subset of a survey) keeps the
    // links' names instead of paths to their targets.
    const std::string name = f.lexically_relative(fs::path(dir)).generic_string();
    auto rec = ProbeImage(f.string(), name);
    if (!rec.ok()) {
      HLOG(WARNING) << name << ": skipped: " << rec.status().message();
      result.skipped.push_back({name, rec.status().message()});
      continue;
    }
    result.images.push_back(std::move(rec).value());
  }
  return result;
}

CameraIntrinsics IntrinsicsPriorFromExif(const ImageRecord& image, const std::string& model) {
  CameraIntrinsics c;
  c.model = CameraModelNumParams(model) > 0 ? model : "SIMPLE_RADIAL";
  c.width = image.width;
  c.height = image.height;
  const int w = image.width, h = image.height;
  double focal_px = 0.0;
  const ExifInfo& e = image.exif;
  if (e.focal_length_mm && e.focal_plane_x_res_px_per_mm) {
    // The focal-plane resolution describes the EXIF (original) width; rescale to decoded pixels.
    double exif_w = e.exif_width ? *e.exif_width : w;
    double exif_h = e.exif_height ? *e.exif_height : h;
    // A rotated original (EXIF 3000x4000 decoded as 1600x1200 landscape): swap to match.
    if ((exif_w > exif_h) != (w > h) && exif_w != exif_h) std::swap(exif_w, exif_h);
    focal_px = *e.focal_length_mm * *e.focal_plane_x_res_px_per_mm * (w / exif_w);
    c.source = "EXIF focal length and focal-plane resolution";
    if (e.exif_width && *e.exif_width != w) {
      c.source += " (scaled from " + std::to_string(static_cast<int>(exif_w)) + " to " +
                  std::to_string(w) + " px wide)";
    }
  } else if (e.focal_length_35mm) {
    // 35 mm-equivalent focal length relates to the 43.27 mm diagonal of a full-frame sensor.
    focal_px = *e.focal_length_35mm / 43.2666 * std::hypot(w, h);
    c.source = "EXIF 35 mm-equivalent focal length";
  }
  if (!(focal_px > 0.0) || !std::isfinite(focal_px) || focal_px > 20.0 * std::max(w, h) ||
      focal_px < 0.1 * std::max(w, h)) {
    focal_px = 1.2 * std::max(w, h);
    c.source = "default guess 1.2 * max(width, height)";
  }
  const double cx = 0.5 * w, cy = 0.5 * h;
  if (c.model == "SIMPLE_PINHOLE") {
    c.params = {focal_px, cx, cy};
  } else if (c.model == "PINHOLE") {
    c.params = {focal_px, focal_px, cx, cy};
  } else if (c.model == "RADIAL") {
    c.params = {focal_px, cx, cy, 0.0, 0.0};
  } else if (c.model == "OPENCV") {
    c.params = {focal_px, focal_px, cx, cy, 0.0, 0.0, 0.0, 0.0};
  } else {
    c.model = "SIMPLE_RADIAL";
    c.params = {focal_px, cx, cy, 0.0};
  }
  return c;
}

Expected<cv::Mat> LoadImage8(const std::string& path) {
  auto in = OIIO::ImageInput::open(path);
  if (!in) {
    const std::string err = OIIO::geterror();
    if (!PathExists(path)) return Status::NotFound(path + ": no such file");
    return Status::Corruption(path + ": cannot decode (" + err + ")");
  }
  const OIIO::ImageSpec& spec = in->spec();
  const int nch = spec.nchannels;
  if (spec.width <= 0 || spec.height <= 0 || nch <= 0) {
    return Status::Corruption(path + ": image has no pixels");
  }
  const int keep = nch >= 3 ? 3 : 1;
  cv::Mat pixels(spec.height, spec.width, keep == 3 ? CV_8UC3 : CV_8UC1);
  // OpenImageIO converts 16-bit and float data to UINT8 with proper rescaling.
  const bool ok = in->read_image(0, 0, 0, keep, OIIO::TypeDesc::UINT8, pixels.data);
  const std::string err = in->geterror();
  in->close();
  if (!ok || !err.empty()) {
    return Status::Corruption(path + ": truncated or corrupt image (" +
                              (err.empty() ? std::string("read failed") : err) + ")");
  }
  if (keep == 3) cv::cvtColor(pixels, pixels, cv::COLOR_RGB2BGR);
  return pixels;
}

}  // namespace mapbuilder
}  // namespace helimap
