#include "localizer/io.h"

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>
#include <sstream>

#include "base/file_util.h"

namespace helimap {
namespace localizer {
namespace {

constexpr double kPi = 3.14159265358979323846;

Expected<nlohmann::json> ParseJson(const std::string& path) {
  HELIMAP_ASSIGN_OR_RETURN(std::string text, ReadFileToString(path));
  nlohmann::json j = nlohmann::json::parse(text, nullptr, false);
  if (j.is_discarded() || !j.is_object()) {
    return Status::InvalidArgument(path + ": not a JSON object");
  }
  return j;
}

// Splits a CSV file into rows of doubles after checking the header; errors name file and line.
Expected<std::vector<std::vector<double>>> ReadNumericCsv(const std::string& path,
                                                          const std::string& header,
                                                          size_t columns) {
  HELIMAP_ASSIGN_OR_RETURN(std::string text, ReadFileToString(path));
  std::istringstream in(text);
  std::string line;
  if (!std::getline(in, line)) return Status::InvalidArgument(path + ": empty file");
  if (!line.empty() && line.back() == '\r') line.pop_back();
  if (line != header) {
    return Status::InvalidArgument(path + ": header is '" + line + "', expected '" + header + "'");
  }
  std::vector<std::vector<double>> rows;
  int line_no = 1;
  while (std::getline(in, line)) {
    ++line_no;
    if (!line.empty() && line.back() == '\r') line.pop_back();
    if (line.empty()) continue;
    std::vector<double> row;
    std::istringstream ls(line);
    std::string cell;
    while (std::getline(ls, cell, ',')) {
      char* end = nullptr;
      const double v = std::strtod(cell.c_str(), &end);
      if (end == cell.c_str() || *end != '\0' || !std::isfinite(v)) {
        return Status::InvalidArgument(path + ":" + std::to_string(line_no) + ": bad number '" +
                                       cell + "'");
      }
      row.push_back(v);
    }
    if (row.size() != columns) {
      return Status::InvalidArgument(path + ":" + std::to_string(line_no) + ": " +
                                     std::to_string(row.size()) + " columns, expected " +
                                     std::to_string(columns));
    }
    rows.push_back(std::move(row));
  }
  return rows;
}

}  // namespace

Expected<CameraIntrinsics> ReadCameraJson(const std::string& path) {
  HELIMAP_ASSIGN_OR_RETURN(nlohmann::json j, ParseJson(path));
  if (!j.contains("model") || !j["model"].is_string() || !j.contains("width") ||
      !j["width"].is_number_integer() || !j.contains("height") ||
      !j["height"].is_number_integer() || !j.contains("params") || !j["params"].is_array()) {
    return Status::InvalidArgument(path +
                                   ": needs \"model\" (string), \"width\", \"height\" (integers) "
                                   "and \"params\" (array)");
  }
  std::vector<double> params;
  for (const auto& p : j["params"]) {
    if (!p.is_number()) return Status::InvalidArgument(path + ": params must be numbers");
    params.push_back(p.get<double>());
  }
  auto c = CameraIntrinsics::FromColmap(j["model"].get<std::string>(), j["width"].get<int>(),
                                        j["height"].get<int>(), params);
  if (!c.ok()) return c.status().WithContext(path);
  return c;
}

Expected<CameraMount> ReadMountJson(const std::string& path) {
  HELIMAP_ASSIGN_OR_RETURN(nlohmann::json j, ParseJson(path));
  if (!j.contains("height_m") || !j["height_m"].is_number() || !j.contains("pitch_down_deg") ||
      !j["pitch_down_deg"].is_number()) {
    return Status::InvalidArgument(path + ": needs numbers \"height_m\" and \"pitch_down_deg\"");
  }
  CameraMount m;
  m.height_m = j["height_m"].get<double>();
  m.pitch_down_rad = j["pitch_down_deg"].get<double>() * kPi / 180.0;
  if (j.contains("forward_m") && j["forward_m"].is_number())
    m.forward_m = j["forward_m"].get<double>();
  Status s = m.Check();
  if (!s.ok()) return s.WithContext(path);
  return m;
}

Expected<std::vector<OdometryRow>> ReadOdometryCsv(const std::string& path) {
  HELIMAP_ASSIGN_OR_RETURN(auto rows,
                           ReadNumericCsv(path, "step,time_s,dx_m,dy_m,dheading_rad", 5));
  std::vector<OdometryRow> out;
  for (const auto& r : rows) {
    out.push_back({static_cast<int>(r[0]), r[1], {r[2], r[3], r[4]}});
  }
  return out;
}

Expected<std::vector<TruthRow>> ReadPathCsv(const std::string& path) {
  HELIMAP_ASSIGN_OR_RETURN(auto rows,
                           ReadNumericCsv(path, "step,time_s,x_m,y_m,z_m,heading_rad,slip", 7));
  std::vector<TruthRow> out;
  for (const auto& r : rows) out.push_back({static_cast<int>(r[0]), {r[2], r[3], r[5]}});
  return out;
}

Expected<cv::Mat> ReadImage(const std::string& path) {
  if (!PathExists(path)) return Status::NotFound(path + ": no such image");
  cv::Mat img = cv::imread(path, cv::IMREAD_COLOR);
  if (img.empty()) return Status::InvalidArgument(path + ": cannot decode the image");
  return img;
}

Expected<std::vector<std::string>> ListImages(const std::string& dir) {
  std::error_code ec;
  if (!std::filesystem::is_directory(dir, ec)) {
    return Status::NotFound(dir + ": not a directory");
  }
  std::vector<std::string> out;
  for (const auto& e : std::filesystem::directory_iterator(dir, ec)) {
    const std::string ext = e.path().extension().string();
    if (ext == ".png" || ext == ".jpg" || ext == ".jpeg" || ext == ".PNG" || ext == ".JPG") {
      out.push_back(e.path().string());
    }
  }
  if (ec) return Status::IoError(dir + ": " + ec.message());
  std::sort(out.begin(), out.end());
  return out;
}

}  // namespace localizer
}  // namespace helimap
