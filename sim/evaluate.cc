#include "sim/evaluate.h"

#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <functional>
#include <limits>
#include <map>
#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <sstream>

#include "base/file_util.h"
#include "sim/camera.h"

namespace helimap {
namespace sim {
namespace {

constexpr double kPi = 3.14159265358979323846;

std::string Trim(const std::string& s) {
  size_t a = 0, b = s.size();
  while (a < b && std::isspace(static_cast<unsigned char>(s[a]))) ++a;
  while (b > a && std::isspace(static_cast<unsigned char>(s[b - 1]))) --b;
  return s.substr(a, b - a);
}

std::vector<std::string> SplitCsv(const std::string& line) {
  std::vector<std::string> out;
  std::string cur;
  std::istringstream is(line);
  while (std::getline(is, cur, ',')) out.push_back(Trim(cur));
  if (!line.empty() && line.back() == ',') out.emplace_back();
  return out;
}

bool ParseDouble(const std::string& s, double* v) {
  if (s.empty()) return false;
  char* end = nullptr;
  *v = std::strtod(s.c_str(), &end);
  return end == s.c_str() + s.size() && std::isfinite(*v);
}

// A step number: a finite integer-valued double within int's range (casting one outside it is
// undefined behaviour).
bool ParseStep(const std::string& s, int* step) {
  double v = 0.0;
  if (!ParseDouble(s, &v) || v != std::floor(v) || v < std::numeric_limits<int>::min() ||
      v > std::numeric_limits<int>::max()) {
    return false;
  }
  *step = static_cast<int>(v);
  return true;
}

bool IsInteger(const std::string& s) {
  if (s.empty()) return false;
  return std::all_of(s.begin(), s.end(),
                     [](char c) { return std::isdigit(static_cast<unsigned char>(c)); });
}

std::string BaseName(const std::string& s) {
  const size_t p = s.rfind('/');
  return p == std::string::npos ? s : s.substr(p + 1);
}

// Lines of a CSV file with a header; calls row(fields, line_number) for each data row.
Status ForEachCsvRow(const std::string& text, const std::string& origin,
                     std::vector<std::string>* header,
                     const std::function<Status(const std::vector<std::string>&, int)>& row) {
  std::istringstream is(text);
  std::string line;
  int line_no = 0;
  bool have_header = false;
  while (std::getline(is, line)) {
    ++line_no;
    const std::string t = Trim(line);
    if (t.empty() || t[0] == '#') continue;
    if (!have_header) {
      *header = SplitCsv(t);
      have_header = true;
      continue;
    }
    const std::vector<std::string> f = SplitCsv(t);
    if (f.size() != header->size()) {
      return Status::Corruption(origin + ":" + std::to_string(line_no) + ": expected " +
                                std::to_string(header->size()) + " fields, got " +
                                std::to_string(f.size()));
    }
    HELIMAP_RETURN_IF_ERROR(row(f, line_no));
  }
  if (!have_header) return Status::Corruption(origin + ": empty file (no header line)");
  return Status::Ok();
}

int Column(const std::vector<std::string>& header, std::initializer_list<const char*> names) {
  for (size_t i = 0; i < header.size(); ++i) {
    for (const char* n : names) {
      if (header[i] == n) return static_cast<int>(i);
    }
  }
  return -1;
}

double WrapAbs(double a) {
  a = std::fmod(a + kPi, 2.0 * kPi);
  if (a < 0) a += 2.0 * kPi;
  return std::abs(a - kPi);
}

std::string Fmt(double v, int decimals = 3) {
  if (!std::isfinite(v)) return "n/a";
  char buf[64];
  std::snprintf(buf, sizeof(buf), "%.*f", decimals, v);
  return buf;
}

}  // namespace

Expected<std::vector<PoseEstimate>> ParseEstimates(const std::string& text,
                                                   const std::string& origin) {
  std::vector<std::string> header;
  std::vector<PoseEstimate> out;
  int ck = -1, cx = -1, cy = -1, cz = -1, ch = -1, cc = -1;
  Status s = ForEachCsvRow(text, origin, &header, [&](const std::vector<std::string>& f, int line) {
    if (ck < 0) {
      ck = Column(header, {"name_or_step", "name", "step", "frame"});
      cx = Column(header, {"x_m"});
      cy = Column(header, {"y_m"});
      cz = Column(header, {"z_m"});
      ch = Column(header, {"heading_rad"});
      cc = Column(header, {"converged"});
      if (ck < 0 || cx < 0 || cy < 0) {
        return Status::Corruption(origin + ": header must name name_or_step, x_m and y_m columns");
      }
    }
    PoseEstimate e;
    e.key = f[ck];
    const std::string where = origin + ":" + std::to_string(line) + ": ";
    if (e.key.empty()) return Status::Corruption(where + "empty name_or_step");
    if (!ParseDouble(f[cx], &e.x_m) || !ParseDouble(f[cy], &e.y_m)) {
      return Status::Corruption(where + "x_m/y_m must be finite numbers");
    }
    if (cz >= 0 && !f[cz].empty() && !ParseDouble(f[cz], &e.z_m)) {
      return Status::Corruption(where + "z_m is not a number");
    }
    if (ch >= 0 && !f[ch].empty() && !ParseDouble(f[ch], &e.heading_rad)) {
      return Status::Corruption(where + "heading_rad is not a number");
    }
    if (cc >= 0) {
      if (f[cc] != "0" && f[cc] != "1")
        return Status::Corruption(where + "converged must be 0 or 1");
      e.converged = f[cc] == "1" ? 1 : 0;
    }
    out.push_back(e);
    return Status::Ok();
  });
  HELIMAP_RETURN_IF_ERROR(s);
  if (ck < 0) {
    // Header only: still validate it.
    if (Column(header, {"name_or_step", "name", "step", "frame"}) < 0 ||
        Column(header, {"x_m"}) < 0 || Column(header, {"y_m"}) < 0) {
      return Status::Corruption(origin + ": header must name name_or_step, x_m and y_m columns");
    }
  }
  return out;
}

Expected<std::vector<PoseEstimate>> ReadEstimates(const std::string& path) {
  HELIMAP_ASSIGN_OR_RETURN(std::string text, ReadFileToString(path));
  return ParseEstimates(text, path);
}

const TruthFrame* GroundTruth::Find(const std::string& key) const {
  if (IsInteger(key)) {
    const long step = std::strtol(key.c_str(), nullptr, 10);
    for (const TruthFrame& f : rover) {
      if (f.step == step) return &f;
    }
    return nullptr;
  }
  const std::string base = BaseName(key);
  const bool want_aerial =
      key.rfind("aerial/", 0) == 0 || key.find("/aerial/") != std::string::npos;
  if (!want_aerial) {
    for (const TruthFrame& f : rover) {
      if (f.name == base) return &f;
    }
  }
  for (const TruthFrame& f : aerial) {
    if (f.name == base) return &f;
  }
  return nullptr;
}

Expected<GroundTruth> ReadGroundTruth(const std::string& dir) {
  GroundTruth truth;
  truth.dir = dir;
  const std::string path_csv = dir + "/rover/path.csv";
  HELIMAP_ASSIGN_OR_RETURN(std::string path_text, ReadFileToString(path_csv));
  std::vector<std::string> header;
  HELIMAP_RETURN_IF_ERROR(
      ForEachCsvRow(path_text, path_csv, &header, [&](const std::vector<std::string>& f, int line) {
        const int cs = Column(header, {"step"}), cx = Column(header, {"x_m"}),
                  cy = Column(header, {"y_m"}), cz = Column(header, {"z_m"}),
                  ch = Column(header, {"heading_rad"});
        if (cs < 0 || cx < 0 || cy < 0 || cz < 0 || ch < 0) {
          return Status::Corruption(path_csv +
                                    ": header must be step,time_s,x_m,y_m,z_m,heading_rad,slip");
        }
        TruthFrame t;
        if (!ParseStep(f[cs], &t.step) || !ParseDouble(f[cx], &t.x_m) ||
            !ParseDouble(f[cy], &t.y_m) || !ParseDouble(f[cz], &t.z_m) ||
            !ParseDouble(f[ch], &t.heading_rad)) {
          return Status::Corruption(path_csv + ":" + std::to_string(line) + ": bad number");
        }
        truth.rover.push_back(t);
        return Status::Ok();
      }));
  // Rover image names, row i <-> step i.
  const std::string rposes = dir + "/rover/poses.csv";
  if (PathExists(rposes)) {
    HELIMAP_ASSIGN_OR_RETURN(std::string text, ReadFileToString(rposes));
    size_t i = 0;
    HELIMAP_RETURN_IF_ERROR(
        ForEachCsvRow(text, rposes, &header, [&](const std::vector<std::string>& f, int) {
          if (i < truth.rover.size()) truth.rover[i].name = f[0];
          ++i;
          return Status::Ok();
        }));
  }
  const std::string aposes = dir + "/aerial/poses.csv";
  if (PathExists(aposes)) {
    HELIMAP_ASSIGN_OR_RETURN(std::string text, ReadFileToString(aposes));
    HELIMAP_RETURN_IF_ERROR(
        ForEachCsvRow(text, aposes, &header, [&](const std::vector<std::string>& f, int line) {
          if (f.size() < 9) return Status::Corruption(aposes + ": expected 9 columns");
          double v[7];
          for (int k = 0; k < 7; ++k) {
            if (!ParseDouble(f[2 + k], &v[k])) {
              return Status::Corruption(aposes + ":" + std::to_string(line) + ": bad number");
            }
          }
          Pose p;
          p.q = Eigen::Quaterniond(v[0], v[1], v[2], v[3]).normalized();
          p.t = Eigen::Vector3d(v[4], v[5], v[6]);
          const Eigen::Vector3d c = p.Centre();
          TruthFrame t;
          t.name = f[0];
          t.aerial = true;
          t.x_m = c.x();
          t.y_m = c.y();
          t.z_m = c.z();
          truth.aerial.push_back(t);
          return Status::Ok();
        }));
  }
  if (truth.rover.empty() && truth.aerial.empty()) {
    return Status::Corruption(dir + ": no frames in rover/path.csv or aerial/poses.csv");
  }
  return truth;
}

Status EvaluationOptions::Check() const {
  if (!(wrong_place_m > 0.0)) return Status::InvalidArgument("evaluate: wrong_place_m must be > 0");
  if (!(settle_m > 0.0)) return Status::InvalidArgument("evaluate: settle_m must be > 0");
  return Status::Ok();
}

double Percentile(std::vector<double> v, double p) {
  if (v.empty()) return std::numeric_limits<double>::quiet_NaN();
  std::sort(v.begin(), v.end());
  const double pos = std::clamp(p, 0.0, 100.0) / 100.0 * (v.size() - 1);
  const size_t i = static_cast<size_t>(std::floor(pos));
  const double f = pos - i;
  if (i + 1 >= v.size()) return v.back();
  return v[i] * (1.0 - f) + v[i + 1] * f;
}

Expected<EvaluationResult> Evaluate(const GroundTruth& truth,
                                    const std::vector<PoseEstimate>& estimates,
                                    const EvaluationOptions& options) {
  HELIMAP_RETURN_IF_ERROR(options.Check());
  EvaluationResult r;
  std::vector<double> pos, head;
  for (const PoseEstimate& e : estimates) {
    const TruthFrame* t = truth.Find(e.key);
    if (t == nullptr) {
      ++r.unmatched;
      continue;
    }
    FrameError fe;
    fe.key = e.key;
    fe.step = t->step;
    fe.truth_x_m = t->x_m;
    fe.truth_y_m = t->y_m;
    fe.est_x_m = e.x_m;
    fe.est_y_m = e.y_m;
    fe.position_error_m = std::hypot(e.x_m - t->x_m, e.y_m - t->y_m);
    if (std::isfinite(e.z_m)) fe.z_error_m = std::abs(e.z_m - t->z_m);
    if (std::isfinite(e.heading_rad) && std::isfinite(t->heading_rad)) {
      fe.heading_error_rad = WrapAbs(e.heading_rad - t->heading_rad);
      head.push_back(fe.heading_error_rad * 180.0 / kPi);
    }
    fe.converged = e.converged;
    pos.push_back(fe.position_error_m);
    r.frames.push_back(fe);
  }
  if (r.frames.empty()) {
    return Status::FailedPrecondition(
        "no estimate row matches a frame of " + truth.dir +
        " (keys must be rover steps, rover image names or aerial/<image name>)");
  }
  r.median_position_m = Percentile(pos, 50);
  r.p95_position_m = Percentile(pos, 95);
  r.max_position_m = *std::max_element(pos.begin(), pos.end());
  r.has_heading = !head.empty();
  if (r.has_heading) {
    r.median_heading_deg = Percentile(head, 50);
    r.p95_heading_deg = Percentile(head, 95);
  }
  auto recall = [&](double t_m, double a_deg) {
    int ok = 0;
    for (const FrameError& f : r.frames) {
      const bool heading_ok =
          !std::isfinite(f.heading_error_rad) || f.heading_error_rad * 180.0 / kPi < a_deg;
      if (f.position_error_m < t_m && heading_ok) ++ok;
    }
    return 100.0 * ok / r.frames.size();
  };
  r.recall_025_2 = recall(0.25, 2.0);
  r.recall_05_5 = recall(0.5, 5.0);
  r.recall_5_10 = recall(5.0, 10.0);
  for (size_t i = 0; i < r.frames.size(); ++i) {
    const FrameError& f = r.frames[i];
    if (f.converged < 0) continue;
    r.has_convergence = true;
    if (f.converged == 1) {
      if (r.updates_to_converge < 0) r.updates_to_converge = static_cast<int>(i) + 1;
      if (f.position_error_m > options.wrong_place_m) {
        r.converged_to_wrong_place = true;
        ++r.wrong_place_updates;
      }
    }
  }
  // Settling: the first update after which the error never again exceeds settle_m.
  int settle = -1;
  for (int i = static_cast<int>(r.frames.size()) - 1; i >= 0; --i) {
    if (r.frames[i].position_error_m >= options.settle_m) break;
    settle = i + 1;
  }
  r.updates_to_settle = settle;
  return r;
}

std::string EvaluationToJson(const EvaluationResult& r) {
  nlohmann::json j;
  auto num = [](double v) {
    return std::isfinite(v) ? nlohmann::json(v) : nlohmann::json(nullptr);
  };
  j["frames"] = r.frames.size();
  j["unmatched"] = r.unmatched;
  j["position_error_m"] = {{"median", num(r.median_position_m)},
                           {"p95", num(r.p95_position_m)},
                           {"max", num(r.max_position_m)}};
  j["heading_error_deg"] = {{"median", num(r.median_heading_deg)}, {"p95", num(r.p95_heading_deg)}};
  j["recall_percent"] = {
      {"0.25m_2deg", r.recall_025_2}, {"0.5m_5deg", r.recall_05_5}, {"5m_10deg", r.recall_5_10}};
  if (r.has_convergence) {
    j["convergence"] = {{"updates_to_converge", r.updates_to_converge},
                        {"converged", r.updates_to_converge > 0},
                        {"converged_to_wrong_place", r.converged_to_wrong_place},
                        {"wrong_place_updates", r.wrong_place_updates}};
  } else {
    j["convergence"] = nullptr;
  }
  j["updates_to_settle"] = r.updates_to_settle;
  nlohmann::json per = nlohmann::json::array();
  for (const FrameError& f : r.frames) {
    per.push_back({{"key", f.key},
                   {"step", f.step},
                   {"position_error_m", f.position_error_m},
                   {"z_error_m", num(f.z_error_m)},
                   {"heading_error_deg", num(f.heading_error_rad * 180.0 / kPi)},
                   {"converged", f.converged}});
  }
  j["per_frame"] = per;
  return j.dump(2) + "\n";
}

std::string EvaluationToText(const EvaluationResult& r) {
  std::ostringstream os;
  os << "frames evaluated        " << r.frames.size() << " (unmatched rows: " << r.unmatched
     << ")\n"
     << "position error m        median " << Fmt(r.median_position_m) << "  p95 "
     << Fmt(r.p95_position_m) << "  max " << Fmt(r.max_position_m) << "\n"
     << "heading error deg       median " << Fmt(r.median_heading_deg, 2) << "  p95 "
     << Fmt(r.p95_heading_deg, 2) << "\n"
     << "recall (0.25 m, 2 deg)  " << Fmt(r.recall_025_2, 1) << " %\n"
     << "recall (0.5 m, 5 deg)   " << Fmt(r.recall_05_5, 1) << " %\n"
     << "recall (5 m, 10 deg)    " << Fmt(r.recall_5_10, 1) << " %\n";
  if (r.has_convergence) {
    os << "updates to converge     "
       << (r.updates_to_converge > 0 ? std::to_string(r.updates_to_converge) : "never") << "\n"
       << "converged to wrong place " << (r.converged_to_wrong_place ? "YES" : "no") << " ("
       << r.wrong_place_updates << " updates)\n";
  }
  os << "updates to settle       "
     << (r.updates_to_settle > 0 ? std::to_string(r.updates_to_settle) : "never") << "\n";
  return os.str();
}

Expected<std::vector<Particle>> ReadParticles(const std::string& path) {
  HELIMAP_ASSIGN_OR_RETURN(std::string text, ReadFileToString(path));
  return ParseParticles(text, path);
}

Expected<std::vector<Particle>> ParseParticles(const std::string& text, const std::string& path) {
  std::vector<std::string> header;
  std::vector<Particle> out;
  HELIMAP_RETURN_IF_ERROR(
      ForEachCsvRow(text, path, &header, [&](const std::vector<std::string>& f, int line) {
        const int cs = Column(header, {"step"}), cx = Column(header, {"x_m"}),
                  cy = Column(header, {"y_m"}), cw = Column(header, {"weight"});
        if (cs < 0 || cx < 0 || cy < 0)
          return Status::Corruption(path + ": header must be step,x_m,y_m[,weight]");
        Particle p;
        if (!ParseStep(f[cs], &p.step) || !ParseDouble(f[cx], &p.x_m) ||
            !ParseDouble(f[cy], &p.y_m) || (cw >= 0 && !ParseDouble(f[cw], &p.weight))) {
          return Status::Corruption(path + ":" + std::to_string(line) + ": bad number");
        }
        out.push_back(p);
        return Status::Ok();
      }));
  return out;
}

Expected<cv::Mat> DrawTrajectory(const GroundTruth& truth, const EvaluationResult& result,
                                 const std::vector<Particle>& particles) {
  // Georeference: world x = a*u + c, y = e*v + f (COLMAP pixel convention).
  double a = 0.01, c = 0.0, e = -0.01, f = 0.0;
  cv::Mat canvas;
  const std::string ortho_png = truth.dir + "/truth/orthophoto.png";
  const std::string ortho_json = truth.dir + "/truth/orthophoto.json";
  if (PathExists(ortho_png) && PathExists(ortho_json)) {
    HELIMAP_ASSIGN_OR_RETURN(std::string jt, ReadFileToString(ortho_json));
    nlohmann::json j = nlohmann::json::parse(jt, nullptr, false);
    if (j.is_discarded() || !j.contains("world_from_pixel") || !j["world_from_pixel"].is_array() ||
        j["world_from_pixel"].size() != 6) {
      return Status::Corruption(ortho_json + ": missing world_from_pixel[6]");
    }
    a = j["world_from_pixel"][0].get<double>();
    c = j["world_from_pixel"][2].get<double>();
    e = j["world_from_pixel"][4].get<double>();
    f = j["world_from_pixel"][5].get<double>();
    canvas = cv::imread(ortho_png, cv::IMREAD_COLOR);
    if (canvas.empty()) return Status::Corruption(ortho_png + ": cannot decode");
  }
  if (canvas.empty()) {
    double xmax = 1, ymax = 1;
    for (const TruthFrame& t : truth.rover) {
      xmax = std::max(xmax, t.x_m + 1);
      ymax = std::max(ymax, t.y_m + 1);
    }
    a = 0.01;
    e = -0.01;
    c = 0;
    f = ymax;
    canvas = cv::Mat(static_cast<int>(ymax / 0.01), static_cast<int>(xmax / 0.01), CV_8UC3,
                     cv::Scalar(90, 90, 90));
  }
  const double scale = std::min(1.0, 1600.0 / std::max(canvas.cols, canvas.rows));
  if (scale < 1.0) cv::resize(canvas, canvas, cv::Size(), scale, scale, cv::INTER_AREA);
  auto to_px = [&](double x, double y) {
    // COLMAP pixel -> OpenCV pixel: subtract 0.5, then scale.
    const double u = (x - c) / a - 0.5, v = (y - f) / e - 0.5;
    return cv::Point2d((u + 0.5) * scale - 0.5, (v + 0.5) * scale - 0.5);
  };
  const int shift = 4;
  auto fixed = [&](const cv::Point2d& p) {
    return cv::Point(static_cast<int>(std::lround(p.x * (1 << shift))),
                     static_cast<int>(std::lround(p.y * (1 << shift))));
  };
  const int thick = std::max(1, static_cast<int>(std::lround(canvas.cols / 600.0)));
  std::vector<cv::Point> tp;
  for (const TruthFrame& t : truth.rover) tp.push_back(fixed(to_px(t.x_m, t.y_m)));
  if (tp.size() > 1)
    cv::polylines(canvas, tp, false, cv::Scalar(60, 200, 60), thick + 1, cv::LINE_AA, shift);
  if (!particles.empty()) {
    int last = particles.back().step;
    for (const Particle& p : particles) last = std::max(last, p.step);
    for (const Particle& p : particles) {
      if (p.step != last) continue;
      cv::circle(canvas, fixed(to_px(p.x_m, p.y_m)), thick << shift, cv::Scalar(230, 120, 40), -1,
                 cv::LINE_AA, shift);
    }
  }
  std::vector<cv::Point> ep;
  for (const FrameError& fe : result.frames) ep.push_back(fixed(to_px(fe.est_x_m, fe.est_y_m)));
  if (ep.size() > 1)
    cv::polylines(canvas, ep, false, cv::Scalar(40, 40, 230), thick, cv::LINE_AA, shift);
  for (size_t i = 0; i < result.frames.size(); ++i) {
    const bool conv = result.frames[i].converged == 1;
    cv::circle(canvas, ep[i], (thick + 1) << shift, cv::Scalar(40, 40, 230), conv ? -1 : 1,
               cv::LINE_AA, shift);
  }
  if (!tp.empty())
    cv::circle(canvas, tp.front(), (thick + 3) << shift, cv::Scalar(255, 255, 255), thick,
               cv::LINE_AA, shift);
  return canvas;
}

std::string EvaluationToHtml(const EvaluationResult& r, const std::string& title,
                             const std::string& plot_png_relative) {
  std::ostringstream os;
  os << "<!DOCTYPE html>\n<html><head><meta charset=\"utf-8\"><title>" << title
     << "</title>\n<style>body{font-family:sans-serif;margin:2em}td,th{padding:2px 10px;"
        "text-align:left}table{border-collapse:collapse}tr:nth-child(even){background:#eee}"
        "</style></head><body>\n<h1>"
     << title << "</h1>\n<table>\n";
  auto row = [&](const std::string& k, const std::string& v) {
    os << "<tr><th>" << k << "</th><td>" << v << "</td></tr>\n";
  };
  row("frames evaluated",
      std::to_string(r.frames.size()) + " (unmatched " + std::to_string(r.unmatched) + ")");
  row("position error median / p95 / max (m)",
      Fmt(r.median_position_m) + " / " + Fmt(r.p95_position_m) + " / " + Fmt(r.max_position_m));
  row("heading error median / p95 (deg)",
      Fmt(r.median_heading_deg, 2) + " / " + Fmt(r.p95_heading_deg, 2));
  row("recall (0.25 m, 2&deg;)", Fmt(r.recall_025_2, 1) + " %");
  row("recall (0.5 m, 5&deg;)", Fmt(r.recall_05_5, 1) + " %");
  row("recall (5 m, 10&deg;)", Fmt(r.recall_5_10, 1) + " %");
  if (r.has_convergence) {
    row("updates to converge",
        r.updates_to_converge > 0 ? std::to_string(r.updates_to_converge) : "never");
    row("converged to wrong place", r.converged_to_wrong_place ? "YES" : "no");
  }
  row("updates to settle", r.updates_to_settle > 0 ? std::to_string(r.updates_to_settle) : "never");
  os << "</table>\n<h2>Position error per update</h2>\n";
  // Inline SVG chart of the error per update (log-free, clipped at 2x the p95).
  const int w = 800, h = 220;
  const double ymax = std::max(0.5, 1.2 * r.max_position_m);
  os << "<svg width=\"" << w << "\" height=\"" << h + 20 << "\" style=\"background:#fafafa\">\n";
  os << "<polyline fill=\"none\" stroke=\"#c22\" stroke-width=\"1.5\" points=\"";
  for (size_t i = 0; i < r.frames.size(); ++i) {
    const double x = r.frames.size() > 1 ? 10.0 + (w - 20.0) * i / (r.frames.size() - 1) : w / 2.0;
    const double y = h - (h - 10.0) * std::min(1.0, r.frames[i].position_error_m / ymax);
    os << Fmt(x, 1) << "," << Fmt(y, 1) << " ";
  }
  os << "\"/>\n<text x=\"10\" y=\"" << h + 15 << "\" font-size=\"12\">0 .. " << Fmt(ymax, 2)
     << " m over " << r.frames.size() << " updates</text>\n</svg>\n";
  if (!plot_png_relative.empty()) {
    os << "<h2>Trajectory</h2>\n<p>green: truth, red: estimate (filled: converged), blue: "
          "particles</p>\n<img src=\""
       << plot_png_relative << "\" style=\"max-width:100%\">\n";
  }
  os << "</body></html>\n";
  return os.str();
}

Expected<MapAlignment> AlignMapToTruth(
    const GroundTruth& truth,
    const std::vector<std::pair<std::string, Eigen::Vector3d>>& map_centres) {
  std::vector<Eigen::Vector3d> src, dst;
  for (const auto& [name, centre] : map_centres) {
    const std::string base = name.substr(name.find_last_of('/') + 1);
    for (const TruthFrame& f : truth.aerial) {
      if (f.name.substr(f.name.find_last_of('/') + 1) == base) {
        src.push_back(centre);
        dst.emplace_back(f.x_m, f.y_m, f.z_m);
        break;
      }
    }
  }
  if (src.size() < 3) {
    return Status::FailedPrecondition(
        truth.dir + ": only " + std::to_string(src.size()) +
        " map images match the scene's aerial stills by name; need 3 to align the map");
  }
  Eigen::Matrix3Xd a(3, src.size()), b(3, src.size());
  for (size_t i = 0; i < src.size(); ++i) {
    a.col(static_cast<Eigen::Index>(i)) = src[i];
    b.col(static_cast<Eigen::Index>(i)) = dst[i];
  }
  const Eigen::Matrix4d T = Eigen::umeyama(a, b, /*with_scaling=*/true);
  MapAlignment out;
  const Eigen::Matrix3d sR = T.topLeftCorner<3, 3>();
  out.scale = std::cbrt(sR.determinant());
  out.R = sR / out.scale;
  out.t = T.topRightCorner<3, 1>();
  out.num_images = static_cast<int>(src.size());
  double sq = 0.0;
  for (size_t i = 0; i < src.size(); ++i) {
    sq += (out.scale * out.R * src[i] + out.t - dst[i]).squaredNorm();
  }
  out.rms_m = std::sqrt(sq / static_cast<double>(src.size()));
  out.yaw_rad = std::atan2(out.R(1, 0), out.R(0, 0));
  return out;
}

void ApplyAlignment(const MapAlignment& alignment, std::vector<PoseEstimate>* estimates) {
  for (PoseEstimate& e : *estimates) {
    const double z = std::isnan(e.z_m) ? 0.0 : e.z_m;
    const Eigen::Vector3d w =
        alignment.scale * alignment.R * Eigen::Vector3d(e.x_m, e.y_m, z) + alignment.t;
    e.x_m = w.x();
    e.y_m = w.y();
    if (!std::isnan(e.z_m)) e.z_m = w.z();
    if (!std::isnan(e.heading_rad)) {
      e.heading_rad = std::remainder(e.heading_rad + alignment.yaw_rad, 2.0 * M_PI);
    }
  }
}

}  // namespace sim
}  // namespace helimap
