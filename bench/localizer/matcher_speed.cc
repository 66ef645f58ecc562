// matcher_speed: the localizer's descriptor search alone, on a real package and real queries
// (issue 7, docs/localizer.md "Benchmark against COLMAP image_registrator"). Loads the package's
// landmark descriptors, extracts the query images' features with the package's configuration
// once, then times, on one thread (CPU time), the kd-tree build and the k = 2 search of every
// query's descriptors for each (trees, checks) setting, and reports how often the approximate
// nearest neighbour is the exact one and how many queries pass the ratio test:
//   matcher_speed --map MAP.hmap --images DIR [--trees 4] [--checks 16,32,64] [--max-images 24]
//                 [--max-features -1] [--exact 300] [--reps 3]
#include <sys/mman.h>

#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <ctime>
#include <string>
#include <vector>

#include "base/cli.h"
#include "featuredb/package_reader.h"
#include "features/feature_config.h"
#include "features/feature_extractor.h"
#include "features/matcher.h"
#include "localizer/io.h"

namespace helimap {
namespace {

constexpr char kProgram[] = "matcher_speed";

double ThreadCpuMs() {
  timespec ts{};
  clock_gettime(CLOCK_THREAD_CPUTIME_ID, &ts);
  return 1e3 * static_cast<double>(ts.tv_sec) + 1e-6 * static_cast<double>(ts.tv_nsec);
}

std::vector<int> ParseInts(const std::string& list) {
  std::vector<int> out;
  size_t start = 0;
  while (start <= list.size()) {
    const size_t comma = list.find(',', start);
    const std::string item = list.substr(start, comma == std::string::npos ? comma : comma - start);
    if (!item.empty()) out.push_back(std::stoi(item));
    if (comma == std::string::npos) break;
    start = comma + 1;
  }
  return out;
}

int Run(int argc, const char* const* argv) {
  ArgParser a(kProgram, "Times the localizer's kd-tree build and search on a package.");
  a.AddOption("map", "package", "", true);
  a.AddOption("images", "folder of query images", "", true);
  a.AddOption("trees", "comma-separated kd-tree counts", "4");
  a.AddOption("checks", "comma-separated check budgets", "16,32,64");
  a.AddOption("max-images", "queries used", "24");
  a.AddOption("max-features", "query features kept (-1 = the package's)", "-1");
  a.AddOption("exact", "queries' descriptors checked against brute force per image", "300");
  a.AddOption("reps", "search repetitions (the fastest is reported)", "3");
  a.AddOption("rows", "use only the first N landmarks (0 = all; scaling)", "0");
  a.AddOption("copy", "rows: mapped (the package's pages), heap, or huge (2 MB pages)", "mapped");
  if (Status s = a.Parse(argc, argv, 1); !s.ok()) return ExitWithError(kProgram, s);
  cv::setNumThreads(1);
  auto reader = featuredb::PackageReader::Open(a.Get("map"));
  if (!reader.ok()) return ExitWithError(kProgram, reader.status());
  auto rows = reader->LandmarkDescriptors();
  if (!rows.ok()) return ExitWithError(kProgram, rows.status());
  const auto type = features::FromPackageDescriptorType(reader->feature_config().descriptor_type);
  if (type != features::DescriptorType::kFloat32) {
    return ExitWithError(kProgram, Status::InvalidArgument("float32 packages only"));
  }
  const int max_rows = std::stoi(a.Get("rows"));
  const int num_rows = max_rows > 0 ? std::min(max_rows, static_cast<int>(rows->rows))
                                    : static_cast<int>(rows->rows);
  cv::Mat train(num_rows, static_cast<int>(rows->row_bytes / 4), CV_32F,
                const_cast<uint8_t*>(rows->data));
  const size_t train_bytes = static_cast<size_t>(num_rows) * rows->row_bytes;
  void* huge = nullptr;
  if (a.Get("copy") == "heap") {
    train = train.clone();
  } else if (a.Get("copy") == "huge") {
    const size_t rounded = (train_bytes + (2u << 20) - 1) & ~size_t{(2u << 20) - 1};
    huge = std::aligned_alloc(2u << 20, rounded);
    madvise(huge, rounded, MADV_HUGEPAGE);
    std::memcpy(huge, rows->data, train_bytes);
    train = cv::Mat(num_rows, train.cols, CV_32F, huge);
  }
  auto eo = features::FromFeatureConfig(reader->feature_config());
  if (!eo.ok()) return ExitWithError(kProgram, eo.status());
  const int max_features = std::stoi(a.Get("max-features"));
  if (max_features >= 0) eo->max_features = max_features;
  const features::FeatureExtractor extractor(*eo);
  auto names = localizer::ListImages(a.Get("images"));
  if (!names.ok()) return ExitWithError(kProgram, names.status());
  const size_t max_images = static_cast<size_t>(std::stoi(a.Get("max-images")));
  std::vector<cv::Mat> queries;
  size_t num_features = 0;
  for (const std::string& path : *names) {
    if (queries.size() >= max_images) break;
    auto image = localizer::ReadImage(path);
    if (!image.ok()) return ExitWithError(kProgram, image.status());
    auto f = extractor.Extract(*image);
    if (!f.ok()) return ExitWithError(kProgram, f.status());
    queries.push_back(f->descriptors);
    num_features += static_cast<size_t>(f->descriptors.rows);
  }
  if (queries.empty()) return ExitWithError(kProgram, Status::NotFound("no query images"));
  const int exact_per_image = std::stoi(a.Get("exact"));
  const int reps = std::max(1, std::stoi(a.Get("reps")));
  // Exact nearest neighbours of the first `exact` descriptors of every query.
  features::MatcherOptions bo;
  bo.algorithm = features::MatchAlgorithm::kBruteForce;
  auto bf = features::Matcher::Build(train, type, bo);
  if (!bf.ok()) return ExitWithError(kProgram, bf.status());
  std::vector<std::vector<std::vector<features::Neighbor>>> exact;
  for (const cv::Mat& q : queries) {
    auto knn = bf->KnnSearch(q.rowRange(0, std::min(q.rows, exact_per_image)), 1);
    if (!knn.ok()) return ExitWithError(kProgram, knn.status());
    exact.push_back(std::move(*knn));
  }
  std::printf("%d landmarks x %d, %zu queries, %.0f features per query\n\n", train.rows, train.cols,
              queries.size(), static_cast<double>(num_features) / queries.size());
  std::printf(
      "| trees | checks | build CPU ms | search CPU ms/query | us/feature | exact 1-NN %% | "
      "ratio-test matches/query |\n|--:|--:|--:|--:|--:|--:|--:|\n");
  for (const int trees : ParseInts(a.Get("trees"))) {
    for (const int checks : ParseInts(a.Get("checks"))) {
      features::MatcherOptions o;
      o.num_trees = trees;
      o.checks = checks;
      const double b0 = ThreadCpuMs();
      auto m = features::Matcher::Build(train, type, o);
      const double build_ms = ThreadCpuMs() - b0;
      if (!m.ok()) return ExitWithError(kProgram, m.status());
      double best_ms = 1e300;
      size_t hits = 0, total = 0, matches = 0;
      for (int r = 0; r < reps; ++r) {
        hits = total = matches = 0;
        const double s0 = ThreadCpuMs();
        for (size_t i = 0; i < queries.size(); ++i) {
          auto knn = m->KnnSearch(queries[i], 2);
          if (!knn.ok()) return ExitWithError(kProgram, knn.status());
          for (size_t j = 0; j < knn->size(); ++j) {
            const auto& n = (*knn)[j];
            if (n.size() >= 2 && n[0].distance < o.ratio * n[1].distance) ++matches;
            if (j < exact[i].size()) {
              ++total;
              hits += !n.empty() && n[0].train_index == exact[i][j][0].train_index;
            }
          }
        }
        best_ms = std::min(best_ms, ThreadCpuMs() - s0);
      }
      std::printf("| %d | %d | %.0f | %.2f | %.2f | %.1f | %.0f |\n", trees, checks, build_ms,
                  best_ms / queries.size(), 1e3 * best_ms / num_features,
                  100.0 * hits / std::max<size_t>(total, 1),
                  static_cast<double>(matches) / queries.size());
    }
  }
  return 0;
}

}  // namespace
}  // namespace helimap

int main(int argc, char** argv) {
  return helimap::RunCli(helimap::kProgram, [&] { return helimap::Run(argc, argv); });
}
