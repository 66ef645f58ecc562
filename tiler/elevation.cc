#include "tiler/elevation.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <string>

namespace helimap::tiler {

namespace {
constexpr float kNaN = std::numeric_limits<float>::quiet_NaN();

float Median(std::vector<float>* v) {
  const size_t mid = v->size() / 2;
  std::nth_element(v->begin(), v->begin() + mid, v->end());
  float m = (*v)[mid];
  if (v->size() % 2 == 0) {
    m = 0.5f * (m + *std::max_element(v->begin(), v->begin() + mid));
  }
  return m;
}
}  // namespace

Status ElevationOptions::Check() const {
  if (!(cell_size_m >= 0))
    return Status::InvalidArgument("ElevationOptions.cell_size_m must be >= 0");
  if (!(margin_m >= 0)) return Status::InvalidArgument("ElevationOptions.margin_m must be >= 0");
  if (!(outlier_k > 0)) return Status::InvalidArgument("ElevationOptions.outlier_k must be > 0");
  if (!(min_outlier_dev_m > 0)) {
    return Status::InvalidArgument("ElevationOptions.min_outlier_dev_m must be > 0");
  }
  if (max_cells <= 0) return Status::InvalidArgument("ElevationOptions.max_cells must be > 0");
  return Status::Ok();
}

Expected<featuredb::ElevationModel> BuildElevationModel(
    const std::vector<featuredb::Landmark>& landmarks, const ElevationOptions& options,
    const Box2& region_in) {
  HELIMAP_RETURN_IF_ERROR(options.Check());
  Box2 region =
      region_in.empty() ? LandmarkExtent(landmarks).Expanded(options.margin_m) : region_in;
  size_t inside = 0;
  for (const auto& l : landmarks) inside += region.Contains(l.position[0], l.position[1]);
  if (region.empty() || inside == 0) {
    return Status::FailedPrecondition("elevation model: no landmarks in the region");
  }
  double cell = options.cell_size_m;
  if (cell == 0) {
    const double area =
        std::max(1e-6, (region.max_x - region.min_x) * (region.max_y - region.min_y));
    cell = std::max(0.02, 2.0 * std::sqrt(area / double(inside)));
  }
  featuredb::ElevationModel dem;
  dem.cell_size_m = cell;
  dem.origin_x_m = region.min_x;
  dem.origin_y_m = region.min_y;
  const double cols = std::floor((region.max_x - region.min_x) / cell + 0.5) + 1;
  const double rows = std::floor((region.max_y - region.min_y) / cell + 0.5) + 1;
  if (cols * rows > options.max_cells) {
    return Status::InvalidArgument("elevation model: " + std::to_string(cols * rows) +
                                   " cells exceed ElevationOptions.max_cells; use a larger cell");
  }
  dem.num_cols = static_cast<uint32_t>(cols);
  dem.num_rows = static_cast<uint32_t>(rows);
  const int nc = static_cast<int>(dem.num_cols), nr = static_cast<int>(dem.num_rows);
  std::vector<std::vector<float>> buckets(size_t(nc) * nr);
  for (const auto& l : landmarks) {
    if (!std::isfinite(l.position[2])) continue;
    const int c = static_cast<int>(std::floor((l.position[0] - dem.origin_x_m) / cell + 0.5));
    const int r = static_cast<int>(std::floor((l.position[1] - dem.origin_y_m) / cell + 0.5));
    if (c < 0 || r < 0 || c >= nc || r >= nr) continue;
    buckets[size_t(r) * nc + c].push_back(static_cast<float>(l.position[2]));
  }
  std::vector<float> h(size_t(nc) * nr, kNaN);
  for (size_t i = 0; i < h.size(); ++i) {
    if (!buckets[i].empty()) h[i] = Median(&buckets[i]);
  }
  // Outlier cells against their 5x5 neighbourhood.
  std::vector<float> cleaned = h;
  std::vector<float> nb;
  for (int r = 0; r < nr; ++r) {
    for (int c = 0; c < nc; ++c) {
      const float z = h[size_t(r) * nc + c];
      if (std::isnan(z)) continue;
      nb.clear();
      for (int dr = -2; dr <= 2; ++dr) {
        for (int dc = -2; dc <= 2; ++dc) {
          if (dr == 0 && dc == 0) continue;
          const int rr = r + dr, cc = c + dc;
          if (rr < 0 || cc < 0 || rr >= nr || cc >= nc) continue;
          const float v = h[size_t(rr) * nc + cc];
          if (!std::isnan(v)) nb.push_back(v);
        }
      }
      if (nb.size() < 4) continue;
      const float med = Median(&nb);
      for (float& v : nb) v = std::abs(v - med);
      const double dev = std::max(options.min_outlier_dev_m, 1.4826 * Median(&nb));
      if (std::abs(z - med) > options.outlier_k * dev) cleaned[size_t(r) * nc + c] = kNaN;
    }
  }
  // Fill holes ring by ring.
  h = std::move(cleaned);
  for (int pass = 0; pass < nc + nr; ++pass) {
    std::vector<float> next = h;
    bool any_missing = false, changed = false;
    for (int r = 0; r < nr; ++r) {
      for (int c = 0; c < nc; ++c) {
        if (!std::isnan(h[size_t(r) * nc + c])) continue;
        double s = 0;
        int n = 0;
        for (int dr = -1; dr <= 1; ++dr) {
          for (int dc = -1; dc <= 1; ++dc) {
            const int rr = r + dr, cc = c + dc;
            if (rr < 0 || cc < 0 || rr >= nr || cc >= nc) continue;
            const float v = h[size_t(rr) * nc + cc];
            if (!std::isnan(v)) s += v, ++n;
          }
        }
        if (n > 0) {
          next[size_t(r) * nc + c] = static_cast<float>(s / n);
          changed = true;
        } else {
          any_missing = true;
        }
      }
    }
    h = std::move(next);
    if (!any_missing || !changed) break;
  }
  dem.heights_m = std::move(h);
  return dem;
}

double ElevationAt(const featuredb::ElevationModel& dem, double x_m, double y_m) {
  if (dem.num_cols == 0 || dem.num_rows == 0) return std::numeric_limits<double>::quiet_NaN();
  const double fx = std::clamp((x_m - dem.origin_x_m) / dem.cell_size_m, 0.0, dem.num_cols - 1.0);
  const double fy = std::clamp((y_m - dem.origin_y_m) / dem.cell_size_m, 0.0, dem.num_rows - 1.0);
  const int c0 = std::min(static_cast<int>(fx), static_cast<int>(dem.num_cols) - 1);
  const int r0 = std::min(static_cast<int>(fy), static_cast<int>(dem.num_rows) - 1);
  const int c1 = std::min(c0 + 1, static_cast<int>(dem.num_cols) - 1);
  const int r1 = std::min(r0 + 1, static_cast<int>(dem.num_rows) - 1);
  const double ax = fx - c0, ay = fy - r0;
  const auto at = [&](int c, int r) { return double(dem.heights_m[size_t(r) * dem.num_cols + c]); };
  return (1 - ay) * ((1 - ax) * at(c0, r0) + ax * at(c1, r0)) +
         ay * ((1 - ax) * at(c0, r1) + ax * at(c1, r1));
}

featuredb::ElevationModel CropElevation(const featuredb::ElevationModel& dem, const Box2& box) {
  featuredb::ElevationModel out;
  out.cell_size_m = dem.cell_size_m;
  if (dem.num_cols == 0 || box.empty()) return out;
  const auto idx = [&](double v, double o, uint32_t n, bool up) {
    const double f = (v - o) / dem.cell_size_m;
    const double k = up ? std::ceil(f) + 1 : std::floor(f) - 1;
    return static_cast<int>(std::clamp(k, 0.0, n - 1.0));
  };
  const int c0 = idx(box.min_x, dem.origin_x_m, dem.num_cols, false);
  const int c1 = idx(box.max_x, dem.origin_x_m, dem.num_cols, true);
  const int r0 = idx(box.min_y, dem.origin_y_m, dem.num_rows, false);
  const int r1 = idx(box.max_y, dem.origin_y_m, dem.num_rows, true);
  out.origin_x_m = dem.origin_x_m + c0 * dem.cell_size_m;
  out.origin_y_m = dem.origin_y_m + r0 * dem.cell_size_m;
  out.num_cols = static_cast<uint32_t>(c1 - c0 + 1);
  out.num_rows = static_cast<uint32_t>(r1 - r0 + 1);
  out.heights_m.reserve(size_t(out.num_cols) * out.num_rows);
  for (int r = r0; r <= r1; ++r) {
    for (int c = c0; c <= c1; ++c)
      out.heights_m.push_back(dem.heights_m[size_t(r) * dem.num_cols + c]);
  }
  return out;
}

}  // namespace helimap::tiler
