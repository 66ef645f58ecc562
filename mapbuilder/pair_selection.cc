#include "mapbuilder/pair_selection.h"

#include <algorithm>
#include <cmath>
#include <numeric>
#include <opencv2/core.hpp>
#include <opencv2/flann.hpp>
#include <set>

namespace helimap {
namespace mapbuilder {

const char* PairStrategyName(PairStrategy s) {
  switch (s) {
    case PairStrategy::kAuto:
      return "auto";
    case PairStrategy::kExhaustive:
      return "exhaustive";
    case PairStrategy::kSequential:
      return "sequential";
    case PairStrategy::kSpatial:
      return "spatial";
    case PairStrategy::kRetrieval:
      return "retrieval";
  }
  return "auto";
}

Expected<PairStrategy> PairStrategyFromName(const std::string& name) {
  for (PairStrategy s : {PairStrategy::kAuto, PairStrategy::kExhaustive, PairStrategy::kSequential,
                         PairStrategy::kSpatial, PairStrategy::kRetrieval}) {
    if (name == PairStrategyName(s)) return s;
  }
  return Status::InvalidArgument("unknown pair strategy '" + name +
                                 "' (auto|exhaustive|sequential|spatial|retrieval)");
}

Status PairSelectionOptions::Check() const {
  if (exhaustive_max_images < 2) {
    return Status::InvalidArgument("PairSelectionOptions.exhaustive_max_images must be >= 2");
  }
  if (sequential_overlap < 1) {
    return Status::InvalidArgument("PairSelectionOptions.sequential_overlap must be >= 1");
  }
  if (spatial_num_neighbors < 1) {
    return Status::InvalidArgument("PairSelectionOptions.spatial_num_neighbors must be >= 1");
  }
  if (spatial_max_distance_m < 0) {
    return Status::InvalidArgument("PairSelectionOptions.spatial_max_distance_m must be >= 0");
  }
  if (spatial_sequential_overlap < 0) {
    return Status::InvalidArgument("PairSelectionOptions.spatial_sequential_overlap must be >= 0");
  }
  if (retrieval_num_neighbors < 1 || retrieval_vocabulary_size < 2 ||
      retrieval_sample_per_image < 1) {
    return Status::InvalidArgument(
        "PairSelectionOptions: retrieval_num_neighbors >= 1, retrieval_vocabulary_size >= 2, "
        "retrieval_sample_per_image >= 1");
  }
  return Status::Ok();
}

cv::Mat ComputeBowVectors(const std::vector<cv::Mat>& descriptors, int vocabulary_size,
                          int sample_per_image) {
  const int n = static_cast<int>(descriptors.size());
  int dim = 0;
  for (const auto& d : descriptors) {
    if (!d.empty()) dim = d.cols;
  }
  cv::Mat bow = cv::Mat::zeros(n, vocabulary_size, CV_32F);
  if (dim == 0) return bow;
  // Deterministic sample: evenly spaced rows of every image.
  cv::Mat sample;
  std::vector<cv::Mat> as_float(descriptors.size());
  for (int i = 0; i < n; ++i) {
    if (descriptors[i].empty() || descriptors[i].cols != dim) continue;
    descriptors[i].convertTo(as_float[i], CV_32F);
    const int rows = as_float[i].rows;
    const int take = std::min(rows, sample_per_image);
    for (int k = 0; k < take; ++k) {
      sample.push_back(as_float[i].row(static_cast<int>(static_cast<long long>(k) * rows / take)));
    }
  }
  const int k = std::min(vocabulary_size, std::max(2, sample.rows / 4));
  if (sample.rows < 2) return bow;
  cv::Mat labels, centres;
  cv::setRNGSeed(12345);
  cv::kmeans(sample, k, labels,
             cv::TermCriteria(cv::TermCriteria::COUNT | cv::TermCriteria::EPS, 20, 1e-3), 1,
             cv::KMEANS_PP_CENTERS, centres);
  cv::flann::Index index(centres, cv::flann::LinearIndexParams());
  std::vector<int> doc_freq(static_cast<size_t>(k), 0);
  for (int i = 0; i < n; ++i) {
    if (as_float[i].empty()) continue;
    cv::Mat idx, dist;
    index.knnSearch(as_float[i], idx, dist, 1, cv::flann::SearchParams());
    std::vector<bool> seen(static_cast<size_t>(k), false);
    for (int r = 0; r < idx.rows; ++r) {
      const int w = idx.at<int>(r, 0);
      bow.at<float>(i, w) += 1.0f;
      if (!seen[static_cast<size_t>(w)]) {
        seen[static_cast<size_t>(w)] = true;
        ++doc_freq[static_cast<size_t>(w)];
      }
    }
  }
  for (int i = 0; i < n; ++i) {
    for (int w = 0; w < k; ++w) {
      const float idf = std::log(static_cast<float>(n + 1) /
                                 static_cast<float>(doc_freq[static_cast<size_t>(w)] + 1));
      bow.at<float>(i, w) *= idf;
    }
    const double norm = cv::norm(bow.row(i));
    if (norm > 0) bow.row(i) /= norm;
  }
  return bow;
}

Expected<PairSelectionResult> SelectPairs(const PairSelectionInput& input,
                                          const PairSelectionOptions& options) {
  HELIMAP_RETURN_IF_ERROR(options.Check());
  const int n = input.num_images;
  if (n < 0) return Status::InvalidArgument("SelectPairs: negative image count");
  if (!input.positions.empty() && static_cast<int>(input.positions.size()) != n) {
    return Status::InvalidArgument("SelectPairs: positions size differs from image count");
  }
  if (!input.descriptors.empty() && static_cast<int>(input.descriptors.size()) != n) {
    return Status::InvalidArgument("SelectPairs: descriptors size differs from image count");
  }
  int with_gps = 0;
  for (const auto& p : input.positions) with_gps += p.has_value() ? 1 : 0;

  PairStrategy s = options.strategy;
  if (s == PairStrategy::kAuto) {
    if (input.is_video && with_gps * 2 >= n && n > options.spatial_num_neighbors + 1) {
      // A survey video with telemetry is paired like GPS-tagged stills: the video rules below
      // (all pairs up to exhaustive_max_images, then only the next frames) miss the neighbouring
      // lines of a lawnmower flight or spend their time on pairs that do not overlap (simulator
      // small scene, 40 / 47 keyframes: centres 1.00 / 1.39 cm exhaustive / sequential, 0.90 /
      // 1.15 cm spatial at 0.4-0.9x the time; docs/mapbuilder.md).
      s = PairStrategy::kSpatial;
    } else if (n <= options.exhaustive_max_images) {
      s = PairStrategy::kExhaustive;
    } else if (input.is_video) {
      s = PairStrategy::kSequential;
    } else if (with_gps * 2 >= n && n > 0) {
      s = PairStrategy::kSpatial;
    } else {
      s = PairStrategy::kRetrieval;
    }
  }
  if (s == PairStrategy::kSpatial && with_gps < 2) {
    return Status::FailedPrecondition(
        "spatial pair selection needs GPS positions; use --pairs retrieval or exhaustive");
  }
  if (s == PairStrategy::kRetrieval && static_cast<int>(input.descriptors.size()) != n) {
    return Status::InvalidArgument("retrieval pair selection needs descriptors of every image");
  }
  std::set<std::pair<int, int>> pairs;
  auto add = [&](int i, int j) {
    if (i == j || i < 0 || j < 0 || i >= n || j >= n) return;
    pairs.insert({std::min(i, j), std::max(i, j)});
  };
  switch (s) {
    case PairStrategy::kExhaustive:
    case PairStrategy::kAuto:
      for (int i = 0; i < n; ++i) {
        for (int j = i + 1; j < n; ++j) add(i, j);
      }
      break;
    case PairStrategy::kSequential:
      for (int i = 0; i < n; ++i) {
        for (int d = 1; d <= options.sequential_overlap; ++d) add(i, i + d);
      }
      break;
    case PairStrategy::kSpatial: {
      for (int i = 0; i < n; ++i) {
        for (int d = 1; d <= options.spatial_sequential_overlap; ++d) add(i, i + d);
        if (!input.positions[static_cast<size_t>(i)]) continue;
        const Eigen::Vector3d& pi = *input.positions[static_cast<size_t>(i)];
        std::vector<std::pair<double, int>> dist;
        for (int j = 0; j < n; ++j) {
          if (j == i || !input.positions[static_cast<size_t>(j)]) continue;
          const Eigen::Vector3d& pj = *input.positions[static_cast<size_t>(j)];
          dist.push_back({(pi.head<2>() - pj.head<2>()).norm(), j});
        }
        std::sort(dist.begin(), dist.end());
        for (size_t k = 0; k < dist.size() && static_cast<int>(k) < options.spatial_num_neighbors;
             ++k) {
          if (options.spatial_max_distance_m > 0 &&
              dist[k].first > options.spatial_max_distance_m) {
            break;
          }
          add(i, dist[k].second);
        }
      }
      // Images without GPS: fall back to their sequential neighbours only (added above).
      break;
    }
    case PairStrategy::kRetrieval: {
      const cv::Mat bow = ComputeBowVectors(input.descriptors, options.retrieval_vocabulary_size,
                                            options.retrieval_sample_per_image);
      const cv::Mat sim = bow * bow.t();
      for (int i = 0; i < n; ++i) {
        std::vector<std::pair<float, int>> scores;
        for (int j = 0; j < n; ++j) {
          if (j != i) scores.push_back({-sim.at<float>(i, j), j});
        }
        std::sort(scores.begin(), scores.end());
        for (size_t k = 0;
             k < scores.size() && static_cast<int>(k) < options.retrieval_num_neighbors; ++k) {
          add(i, scores[k].second);
        }
        add(i, i + 1);  // Neighbouring names are usually neighbouring captures.
      }
      break;
    }
  }
  PairSelectionResult result;
  result.strategy_used = s;
  result.pairs.assign(pairs.begin(), pairs.end());
  return result;
}

}  // namespace mapbuilder
}  // namespace helimap
