#include "mapbuilder/pair_matching.h"

#include <optional>

#include "base/logging.h"
#include "base/parallel.h"
#include "colmap_io/model.h"

namespace helimap {
namespace mapbuilder {

Status PairMatchingOptions::Check() const {
  HELIMAP_RETURN_IF_ERROR(matcher.Check());
  HELIMAP_RETURN_IF_ERROR(verification.Check());
  if (num_threads < 1)
    return Status::InvalidArgument("PairMatchingOptions.num_threads must be >= 1");
  return Status::Ok();
}

cv::Mat CalibrationMatrix(const std::string& model, const std::vector<double>& params) {
  cv::Mat k = cv::Mat::eye(3, 3, CV_64F);
  auto id = colmap::CameraModelIdFromName(model);
  const int n = id.ok() ? colmap::CameraModelNumParams(*id) : -1;
  if (n < 3 || static_cast<int>(params.size()) < n) return cv::Mat();
  const bool single_f = n == 3 || model == "SIMPLE_RADIAL" || model == "RADIAL" ||
                        model == "SIMPLE_RADIAL_FISHEYE" || model == "RADIAL_FISHEYE";
  k.at<double>(0, 0) = params[0];
  k.at<double>(1, 1) = single_f ? params[0] : params[1];
  k.at<double>(0, 2) = single_f ? params[1] : params[2];
  k.at<double>(1, 2) = single_f ? params[2] : params[3];
  return k;
}

namespace {

// Putative matches of a -> b: a's descriptors searched in b's index, and with the mutual check
// b's searched in a's, keeping the pairs that chose each other.
std::vector<std::pair<int, int>> PutativeMatches(
    const MatchingImages& images, const std::vector<std::optional<features::Matcher>>& index, int a,
    int b, bool mutual) {
  std::vector<std::pair<int, int>> m;
  auto ab =
      index[static_cast<size_t>(b)]->Match(images.features[static_cast<size_t>(a)].descriptors);
  if (!ab.ok()) return m;
  if (!mutual) {
    for (const auto& d : *ab) m.push_back({d.queryIdx, d.trainIdx});
    return m;
  }
  auto ba =
      index[static_cast<size_t>(a)]->Match(images.features[static_cast<size_t>(b)].descriptors);
  if (!ba.ok()) return m;
  std::vector<int> back(images.features[static_cast<size_t>(b)].keypoints.size(), -1);
  for (const auto& d : *ba) back[static_cast<size_t>(d.queryIdx)] = d.trainIdx;
  for (const auto& d : *ab) {
    if (back[static_cast<size_t>(d.trainIdx)] == d.queryIdx) m.push_back({d.queryIdx, d.trainIdx});
  }
  return m;
}

}  // namespace

Expected<std::vector<MatchedPair>> MatchAndVerify(const MatchingImages& images,
                                                  const std::vector<std::pair<int, int>>& pairs,
                                                  const PairMatchingOptions& options) {
  HELIMAP_RETURN_IF_ERROR(options.Check());
  const int n = static_cast<int>(images.features.size());
  if (images.calibration.size() != images.features.size()) {
    return Status::InvalidArgument("MatchAndVerify: one calibration per image expected");
  }
  std::vector<char> needed(static_cast<size_t>(n), 0);
  for (const auto& [a, b] : pairs) {
    if (a < 0 || b < 0 || a >= n || b >= n || a == b) {
      return Status::InvalidArgument("MatchAndVerify: pair (" + std::to_string(a) + ", " +
                                     std::to_string(b) + ") outside the " + std::to_string(n) +
                                     " images");
    }
    needed[static_cast<size_t>(a)] = needed[static_cast<size_t>(b)] = 1;
  }
  // One index per image that takes part, built once and shared by all its pairs.
  std::vector<std::optional<features::Matcher>> index(static_cast<size_t>(n));
  std::vector<Status> errors(static_cast<size_t>(n));
  ParallelFor(n, options.num_threads, [&](int u) {
    if (!needed[static_cast<size_t>(u)]) return;
    const auto& f = images.features[static_cast<size_t>(u)];
    auto m = features::Matcher::Build(f.descriptors, f.info.type, options.matcher);
    if (m.ok()) {
      index[static_cast<size_t>(u)] = std::move(m).value();
    } else {
      errors[static_cast<size_t>(u)] = m.status();
    }
  });
  for (const auto& e : errors) HELIMAP_RETURN_IF_ERROR(e);
  // Keypoints in COLMAP's pixel convention, as the database stores them.
  std::vector<std::vector<cv::Point2f>> points(static_cast<size_t>(n));
  for (int u = 0; u < n; ++u) {
    if (!needed[static_cast<size_t>(u)]) continue;
    for (const auto& kp : images.features[static_cast<size_t>(u)].keypoints) {
      points[static_cast<size_t>(u)].push_back(kp.pt + cv::Point2f(0.5f, 0.5f));
    }
  }
  std::vector<MatchedPair> out(pairs.size());
  Progress progress("matching: pairs", static_cast<long long>(pairs.size()));
  ParallelFor(static_cast<int>(pairs.size()), options.num_threads, [&](int p) {
    MatchedPair& mp = out[static_cast<size_t>(p)];
    mp.a = pairs[static_cast<size_t>(p)].first;
    mp.b = pairs[static_cast<size_t>(p)].second;
    mp.matches = PutativeMatches(images, index, mp.a, mp.b, options.mutual_matches);
    mp.verified = VerifyPair(points[static_cast<size_t>(mp.a)], points[static_cast<size_t>(mp.b)],
                             mp.matches, images.calibration[static_cast<size_t>(mp.a)],
                             images.calibration[static_cast<size_t>(mp.b)], options.verification);
    progress.Increment();
  });
  return out;
}

Expected<long long> WriteMatchedPairs(colmap::Database* db, const std::vector<MatchedPair>& pairs) {
  HELIMAP_RETURN_IF_ERROR(db->BeginTransaction());
  long long num_verified = 0;
  for (const MatchedPair& p : pairs) {
    const uint32_t id1 = static_cast<uint32_t>(p.a + 1);
    const uint32_t id2 = static_cast<uint32_t>(p.b + 1);
    std::vector<colmap::FeatureMatch> fm;
    fm.reserve(p.matches.size());
    for (const auto& [i, k] : p.matches) {
      fm.push_back({static_cast<uint32_t>(i), static_cast<uint32_t>(k)});
    }
    HELIMAP_RETURN_IF_ERROR(db->WriteMatches(id1, id2, fm));
    const VerifiedPair& v = p.verified;
    if (v.config == VerifiedConfig::kDegenerate) continue;
    colmap::TwoViewGeometry g;
    g.config = static_cast<colmap::TwoViewConfig>(static_cast<int>(v.config));
    for (const auto& [i, k] : v.inliers) {
      g.inlier_matches.push_back({static_cast<uint32_t>(i), static_cast<uint32_t>(k)});
    }
    g.F = v.F;
    g.E = v.E;
    g.H = v.H;
    HELIMAP_RETURN_IF_ERROR(db->WriteTwoViewGeometry(id1, id2, g));
    ++num_verified;
  }
  HELIMAP_RETURN_IF_ERROR(db->CommitTransaction());
  return num_verified;
}

}  // namespace mapbuilder
}  // namespace helimap
