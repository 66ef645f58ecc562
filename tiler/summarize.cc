#include "tiler/summarize.h"

#include <algorithm>
#include <bitset>
#include <cmath>
#include <cstring>
#include <limits>
#include <numeric>
#include <string>

#include "features/matcher.h"

namespace helimap::tiler {

using featuredb::DescriptorType;

Status SummarizeOptions::Check() const {
  if (min_track_length < 0) {
    return Status::InvalidArgument("SummarizeOptions.min_track_length must be >= 0");
  }
  if (max_medoid_track < 2) {
    return Status::InvalidArgument("SummarizeOptions.max_medoid_track must be >= 2");
  }
  if (max_landmarks_per_tile < 0) {
    return Status::InvalidArgument("SummarizeOptions.max_landmarks_per_tile must be >= 0");
  }
  if (!(distinctiveness_weight >= 0 && distinctiveness_weight <= 1)) {
    return Status::InvalidArgument("SummarizeOptions.distinctiveness_weight must be in [0, 1]");
  }
  return Status::Ok();
}

features::DescriptorType ToFeaturesType(DescriptorType type) {
  switch (type) {
    case DescriptorType::kFloat32:
      return features::DescriptorType::kFloat32;
    case DescriptorType::kUint8:
      return features::DescriptorType::kUint8;
    case DescriptorType::kBinary:
      break;
  }
  return features::DescriptorType::kBinary;
}

cv::Mat DescriptorMatrix(const featuredb::FeatureConfig& config, const uint8_t* rows,
                         size_t count) {
  const int n = static_cast<int>(count);
  switch (config.descriptor_type) {
    case DescriptorType::kFloat32: {
      cv::Mat m(n, static_cast<int>(config.descriptor_dim), CV_32F);
      if (n > 0) std::memcpy(m.data, rows, count * config.DescriptorBytes());
      return m;
    }
    case DescriptorType::kUint8:
    case DescriptorType::kBinary: {
      cv::Mat m(n, static_cast<int>(config.DescriptorBytes()), CV_8U);
      if (n > 0) std::memcpy(m.data, rows, count * config.DescriptorBytes());
      return m;
    }
  }
  return cv::Mat();
}

double DescriptorDistance(const featuredb::FeatureConfig& config, const uint8_t* a,
                          const uint8_t* b) {
  const size_t dim = config.descriptor_dim;
  switch (config.descriptor_type) {
    case DescriptorType::kFloat32: {
      double s = 0;
      for (size_t i = 0; i < dim; ++i) {
        float x, y;
        std::memcpy(&x, a + 4 * i, 4);
        std::memcpy(&y, b + 4 * i, 4);
        s += double(x - y) * double(x - y);
      }
      return std::sqrt(s);
    }
    case DescriptorType::kUint8: {
      double s = 0;
      for (size_t i = 0; i < dim; ++i) s += double(int(a[i]) - int(b[i])) * (int(a[i]) - int(b[i]));
      return std::sqrt(s);
    }
    case DescriptorType::kBinary: {
      int bits = 0;
      for (size_t i = 0; i < dim / 8; ++i) bits += std::bitset<8>(a[i] ^ b[i]).count();
      return bits;
    }
  }
  return 0;
}

Expected<std::vector<uint8_t>> TrackMedoid(
    const featuredb::MapPackage& package, const featuredb::Landmark& landmark,
    const std::unordered_map<uint32_t, size_t>& image_index_by_id, int max_track) {
  const size_t row_bytes = package.feature_config.DescriptorBytes();
  std::vector<const uint8_t*> rows;
  const size_t n = landmark.track.size();
  const size_t take = std::min<size_t>(n, static_cast<size_t>(std::max(max_track, 2)));
  for (size_t k = 0; k < take; ++k) {
    const featuredb::TrackElement& e = landmark.track[k * n / take];
    auto it = image_index_by_id.find(e.image_id);
    if (it == image_index_by_id.end()) {
      return Status::NotFound("landmark " + std::to_string(landmark.landmark_id) +
                              ": track refers to unknown image " + std::to_string(e.image_id));
    }
    const featuredb::MapImage& image = package.images[it->second];
    if (e.keypoint_index >= image.keypoints.size() ||
        (e.keypoint_index + 1) * row_bytes > image.descriptors.size()) {
      return Status::NotFound("landmark " + std::to_string(landmark.landmark_id) +
                              ": track refers to keypoint " + std::to_string(e.keypoint_index) +
                              " beyond image '" + image.name + "'");
    }
    rows.push_back(image.descriptors.data() + e.keypoint_index * row_bytes);
  }
  if (rows.empty()) return landmark.descriptor;
  if (rows.size() <= 2) return std::vector<uint8_t>(rows[0], rows[0] + row_bytes);
  size_t best = 0;
  double best_sum = std::numeric_limits<double>::infinity();
  std::vector<double> d(rows.size() * rows.size(), 0.0);
  for (size_t i = 0; i < rows.size(); ++i) {
    for (size_t j = i + 1; j < rows.size(); ++j) {
      d[i * rows.size() + j] = d[j * rows.size() + i] =
          DescriptorDistance(package.feature_config, rows[i], rows[j]);
    }
  }
  for (size_t i = 0; i < rows.size(); ++i) {
    double s = 0;
    for (size_t j = 0; j < rows.size(); ++j) s += d[i * rows.size() + j];
    if (s < best_sum) best_sum = s, best = i;
  }
  return std::vector<uint8_t>(rows[best], rows[best] + row_bytes);
}

namespace {
// Rank of each value in [0, 1] (0 = smallest), ties sharing the lowest rank.
std::vector<double> Ranks(const std::vector<double>& v) {
  std::vector<size_t> order(v.size());
  std::iota(order.begin(), order.end(), 0);
  std::stable_sort(order.begin(), order.end(), [&](size_t a, size_t b) { return v[a] < v[b]; });
  std::vector<double> rank(v.size(), 0.0);
  const double denom = v.size() > 1 ? double(v.size() - 1) : 1.0;
  for (size_t k = 0; k < order.size();) {
    size_t j = k;
    while (j + 1 < order.size() && v[order[j + 1]] == v[order[k]]) ++j;
    for (size_t i = k; i <= j; ++i) rank[order[i]] = k / denom;
    k = j + 1;
  }
  return rank;
}
}  // namespace

Expected<std::vector<uint32_t>> SelectTileLandmarks(const featuredb::MapPackage& package,
                                                    const std::vector<uint32_t>& candidates,
                                                    const SummarizeOptions& options) {
  HELIMAP_RETURN_IF_ERROR(options.Check());
  std::vector<uint32_t> sorted = candidates;
  std::sort(sorted.begin(), sorted.end());
  const size_t cap = static_cast<size_t>(options.max_landmarks_per_tile);
  if (cap == 0 || sorted.size() <= cap) return sorted;

  const featuredb::FeatureConfig& config = package.feature_config;
  const size_t row_bytes = config.DescriptorBytes();
  std::vector<uint8_t> rows(sorted.size() * row_bytes);
  std::vector<double> observations(sorted.size());
  for (size_t k = 0; k < sorted.size(); ++k) {
    const featuredb::Landmark& l = package.landmarks[sorted[k]];
    if (l.descriptor.size() != row_bytes) {
      return Status::InvalidArgument("landmark " + std::to_string(l.landmark_id) +
                                     ": descriptor has " + std::to_string(l.descriptor.size()) +
                                     " bytes, expected " + std::to_string(row_bytes));
    }
    std::memcpy(rows.data() + k * row_bytes, l.descriptor.data(), row_bytes);
    observations[k] = static_cast<double>(l.track.size());
  }
  // Distinctiveness = distance to the nearest *other* descriptor of the tile (2-NN over itself).
  const cv::Mat m = DescriptorMatrix(config, rows.data(), sorted.size());
  features::MatcherOptions mo;
  mo.algorithm = config.descriptor_type == DescriptorType::kBinary
                     ? features::MatchAlgorithm::kFlannHierarchical
                     : features::MatchAlgorithm::kFlannKdTree;
  mo.checks = 128;
  HELIMAP_ASSIGN_OR_RETURN(features::Matcher matcher,
                           features::Matcher::Build(m, ToFeaturesType(config.descriptor_type), mo));
  HELIMAP_ASSIGN_OR_RETURN(auto knn, matcher.KnnSearch(m, 2));
  std::vector<double> distinct(sorted.size(), 0.0);
  for (size_t k = 0; k < sorted.size(); ++k) {
    for (const features::Neighbor& nb : knn[k]) {
      if (nb.train_index != static_cast<int>(k)) {
        distinct[k] = nb.distance;
        break;
      }
    }
  }
  const std::vector<double> r_obs = Ranks(observations), r_dist = Ranks(distinct);
  const double w = options.distinctiveness_weight;
  std::vector<size_t> order(sorted.size());
  std::iota(order.begin(), order.end(), 0);
  std::vector<double> score(sorted.size());
  for (size_t k = 0; k < sorted.size(); ++k) score[k] = (1 - w) * r_obs[k] + w * r_dist[k];
  std::stable_sort(order.begin(), order.end(),
                   [&](size_t a, size_t b) { return score[a] > score[b]; });
  std::vector<uint32_t> kept;
  kept.reserve(cap);
  for (size_t k = 0; k < cap; ++k) kept.push_back(sorted[order[k]]);
  std::sort(kept.begin(), kept.end());
  return kept;
}

}  // namespace helimap::tiler
