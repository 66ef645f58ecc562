// Benchmark: the in-house SURF beside OpenCV's SIFT, ORB and AKAZE.
//
// For synthetic terrain and for real aerial images (../shared/datasets/caliterra/images), at
// 640x480 and 1600x1200: time per image (single-threaded thread CPU time, so that other load on
// the machine counts less; the minimum over --repeats runs, summed over the images), wall time
// with 2 threads, number of keypoints, and correct matches after rotating the image by 30 degrees
// and after scaling it by 0.7: nearest-neighbour matching with Lowe's ratio test (0.8; L2 for
// float descriptors, Hamming for binary ones), a match being correct when it lands within 3
// pixels of the true transformed position. Reported per transform: correct / matches, precision
// (correct / matches) and correct matches per keypoint of the original image (a recall-like
// figure that rewards neither many weak keypoints nor a strict ratio test alone). The last
// column is SIFT's single-thread time over the method's ("x SIFT": the speed-up). A second table
// splits SURF's single-thread time into scale space + detection, orientation and descriptor.
// Methods: surf-T = in-house SURF at hessian_threshold T ("s": matching restricted to equal signs
// of the Laplacian, as SURF intends), u-surf = upright SURF, OpenCV SIFT / ORB (5000 features) /
// AKAZE with default parameters.

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <ctime>
#include <filesystem>
#include <functional>
#include <iostream>
#include <memory>
#include <opencv2/core/utility.hpp>
#include <opencv2/features2d.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <string>
#include <vector>

#include "base/cli.h"
#include "features/surf.h"

namespace helimap::features {
namespace {

// Same generator as tests/features/surf_test.cc: albedo, mottling, rocks of many sizes, blur.
cv::Mat MakeTerrain(int width, int height, uint64_t seed) {
  cv::RNG rng(seed);
  cv::Mat low(height / 24 + 2, width / 24 + 2, CV_32F);
  rng.fill(low, cv::RNG::UNIFORM, 70, 180);
  cv::Mat base;
  cv::resize(low, base, cv::Size(width, height), 0, 0, cv::INTER_CUBIC);
  cv::Mat mid(height / 5 + 2, width / 5 + 2, CV_32F);
  rng.fill(mid, cv::RNG::NORMAL, 0, 10);
  cv::Mat mid_up;
  cv::resize(mid, mid_up, cv::Size(width, height), 0, 0, cv::INTER_CUBIC);
  base += mid_up;
  cv::Mat img;
  base.convertTo(img, CV_8U);
  const int rocks = width * height / 700;
  for (int i = 0; i < rocks; ++i) {
    const cv::Point2f c(rng.uniform(0.f, static_cast<float>(width)),
                        rng.uniform(0.f, static_cast<float>(height)));
    const double r = std::exp(rng.uniform(std::log(1.5), std::log(12.0)));
    const double aspect = rng.uniform(0.5, 1.0);
    const double delta = (rng.uniform(0, 2) == 0 ? -1 : 1) * rng.uniform(30.0, 90.0);
    const int shift = 4;
    const cv::Point ci(cvRound(c.x * (1 << shift)), cvRound(c.y * (1 << shift)));
    const cv::Size axes(cvRound(r * (1 << shift)), cvRound(r * aspect * (1 << shift)));
    const int x = std::clamp(cvRound(c.x), 0, width - 1);
    const int y = std::clamp(cvRound(c.y), 0, height - 1);
    const double v = std::clamp(img.at<uint8_t>(y, x) + delta, 0.0, 255.0);
    cv::ellipse(img, ci, axes, rng.uniform(0.0, 180.0), 0, 360, cv::Scalar(v), cv::FILLED,
                cv::LINE_AA, shift);
  }
  cv::GaussianBlur(img, img, cv::Size(0, 0), 0.8);
  return img;
}

double ThreadCpuSeconds() {
  timespec ts;
  clock_gettime(CLOCK_THREAD_CPUTIME_ID, &ts);
  return ts.tv_sec + 1e-9 * ts.tv_nsec;
}

double WallSeconds() {
  return std::chrono::duration<double>(std::chrono::steady_clock::now().time_since_epoch()).count();
}

struct Method {
  std::string name;
  int norm;                     // cv::NORM_L2 or cv::NORM_HAMMING.
  bool laplacian_sign = false;  // Match only keypoints of equal class_id (SURF's contrast sign).
  // Detects and describes with `threads` threads (1 or 2).
  std::function<void(const cv::Mat&, int, std::vector<cv::KeyPoint>*, cv::Mat*)> run;
};

std::vector<Method> Methods() {
  std::vector<Method> m;
  auto surf = [](double threshold, bool upright) {
    return [threshold, upright](const cv::Mat& img, int threads, std::vector<cv::KeyPoint>* k,
                                cv::Mat* d) {
      SurfOptions o;
      o.hessian_threshold = threshold;
      o.upright = upright;
      o.num_threads = threads;
      const Status s = DetectAndComputeSurf(img, o, k, d);
      if (!s.ok()) std::cerr << s.ToString() << "\n";
    };
  };
  auto opencv = [](cv::Ptr<cv::Feature2D> f) {
    return [f](const cv::Mat& img, int threads, std::vector<cv::KeyPoint>* k, cv::Mat* d) {
      cv::setNumThreads(threads);
      f->detectAndCompute(img, cv::noArray(), *k, *d);
    };
  };
  m.push_back({"surf-400", cv::NORM_L2, false, surf(400.0, false)});
  m.push_back({"surf-400s", cv::NORM_L2, true, surf(400.0, false)});
  m.push_back({"surf-100s", cv::NORM_L2, true, surf(100.0, false)});
  m.push_back({"surf-6000", cv::NORM_L2, false, surf(6000.0, false)});
  m.push_back({"u-surf-400", cv::NORM_L2, false, surf(400.0, true)});
  m.push_back({"sift", cv::NORM_L2, false, opencv(cv::SIFT::create())});
  m.push_back({"orb-5000", cv::NORM_HAMMING, false, opencv(cv::ORB::create(5000))});
  m.push_back({"akaze", cv::NORM_HAMMING, false, opencv(cv::AKAZE::create())});
  return m;
}

// Correct ratio-test matches from image 1 to image 2 = affine(image 1); also the match count.
void CountCorrect(const std::vector<cv::KeyPoint>& k1, const cv::Mat& d1,
                  const std::vector<cv::KeyPoint>& k2, const cv::Mat& d2, int norm,
                  bool laplacian_sign, const cv::Matx23d& a, int* correct, int* total) {
  *correct = *total = 0;
  if (k1.empty() || k2.size() < 2) return;
  cv::BFMatcher matcher(norm);
  std::vector<std::vector<cv::DMatch>> knn;
  cv::Mat mask;
  if (laplacian_sign) {
    mask.create(static_cast<int>(k1.size()), static_cast<int>(k2.size()), CV_8U);
    for (int i = 0; i < mask.rows; ++i) {
      uint8_t* row = mask.ptr<uint8_t>(i);
      for (int j = 0; j < mask.cols; ++j) row[j] = k1[i].class_id == k2[j].class_id ? 1 : 0;
    }
  }
  matcher.knnMatch(d1, d2, knn, 2, mask);
  for (const auto& m : knn) {
    if (m.size() < 2 || m[0].distance >= 0.8f * m[1].distance) continue;
    ++*total;
    const cv::Point2f p = k1[m[0].queryIdx].pt;
    const cv::Point2d q(a(0, 0) * p.x + a(0, 1) * p.y + a(0, 2),
                        a(1, 0) * p.x + a(1, 1) * p.y + a(1, 2));
    const cv::Point2f r = k2[m[0].trainIdx].pt;
    if (std::hypot(r.x - q.x, r.y - q.y) <= 3.0) ++*correct;
  }
}

struct Row {
  std::string method;
  double cpu_ms = 0, wall2_ms = 0, keypoints = 0;
  double rot_correct = 0, rot_total = 0, scale_correct = 0, scale_total = 0;
  int images = 0;
};

// Minimum single-thread CPU time of `repeats` calls of `f`, in ms.
double MinCpuMs(int repeats, const std::function<void()>& f) {
  double best = 1e300;
  for (int r = 0; r < repeats; ++r) {
    const double t0 = ThreadCpuSeconds();
    f();
    best = std::min(best, (ThreadCpuSeconds() - t0) * 1e3);
  }
  return best;
}

double Ratio(double a, double b) { return b > 0 ? a / b : 0.0; }

void PrintRow(const std::string& set, cv::Size size, const Row& row, double sift_ms) {
  const double m = std::max(1, row.images);
  const double kpts = row.keypoints / m;
  std::printf(
      "%-10s %4dx%-4d %-10s %8.1f %8.1f %6.0f %6.0f/%-6.0f %5.1f%% %5.3f %6.0f/%-6.0f %5.1f%% "
      "%5.3f %6.2f\n",
      set.c_str(), size.width, size.height, row.method.c_str(), row.cpu_ms / m, row.wall2_ms / m,
      kpts, row.rot_correct / m, row.rot_total / m, 100.0 * Ratio(row.rot_correct, row.rot_total),
      Ratio(row.rot_correct, row.keypoints), row.scale_correct / m, row.scale_total / m,
      100.0 * Ratio(row.scale_correct, row.scale_total), Ratio(row.scale_correct, row.keypoints),
      Ratio(sift_ms, row.cpu_ms));
}

int Main(int argc, char** argv) {
  ArgParser args("bench_features_surf",
                 "Times the in-house SURF beside OpenCV SIFT/ORB/AKAZE and counts correct matches "
                 "under rotation and scale.");
  args.AddOption("caliterra", "folder of real aerial JPEGs", "../shared/datasets/caliterra/images");
  args.AddOption("images", "images per set", "3");
  args.AddOption("repeats", "timed runs per image and method (the minimum counts)", "3");
  args.AddOption("methods", "comma-separated subset of method names (empty: all)", "");
  if (Status s = args.Parse(argc, argv); !s.ok()) return ExitWithError("bench_features_surf", s);
  if (args.help_requested()) {
    std::cout << args.Help();
    return 0;
  }
  auto n_or = args.GetInt("images");
  if (!n_or.ok()) return ExitWithError("bench_features_surf", n_or.status());
  auto repeats_or = args.GetInt("repeats");
  if (!repeats_or.ok()) return ExitWithError("bench_features_surf", repeats_or.status());
  const int n = static_cast<int>(*n_or);
  const int repeats = std::max(1, static_cast<int>(*repeats_or));

  std::vector<cv::Mat> real;
  std::vector<std::string> files;
  std::error_code ec;
  for (const auto& e : std::filesystem::directory_iterator(args.Get("caliterra"), ec)) {
    if (e.path().extension() == ".jpg" || e.path().extension() == ".JPG") {
      files.push_back(e.path().string());
    }
  }
  std::sort(files.begin(), files.end());
  for (int i = 0; i < n && !files.empty(); ++i) {
    // Spread over the sequence (climbing and cruising frames).
    const std::string& f = files[(files.size() * (2 * i + 1)) / (2 * n)];
    cv::Mat img = cv::imread(f, cv::IMREAD_GRAYSCALE);
    if (!img.empty()) real.push_back(img);
  }
  if (real.empty()) std::cerr << "no images in " << args.Get("caliterra") << ": synthetic only\n";

  std::vector<Method> methods;
  const std::string wanted = "," + args.Get("methods") + ",";
  for (Method& m : Methods()) {
    if (wanted == ",," || wanted.find("," + m.name + ",") != std::string::npos) {
      methods.push_back(std::move(m));
    }
  }
  std::printf("%-10s %-9s %-10s %8s %8s %6s %13s %6s %5s %13s %6s %5s %6s\n", "set", "size",
              "method", "ms(1thr)", "ms(2thr)", "kpts", "rot30 ok/mat", "prec", "ok/kp",
              "scale.7 ok/mat", "prec", "ok/kp", "xSIFT");
  struct StageRow {
    std::string set;
    cv::Size size;
    double keypoints = 0, detect_ms = 0, orient_ms = 0, describe_ms = 0;
  };
  std::vector<StageRow> stages;
  for (const std::string set : {"synthetic", "caliterra"}) {
    for (const cv::Size size : {cv::Size(640, 480), cv::Size(1600, 1200)}) {
      std::vector<cv::Mat> images;
      for (int i = 0; i < n; ++i) {
        if (set == "synthetic") {
          images.push_back(MakeTerrain(size.width, size.height, 100 + i));
        } else if (i < static_cast<int>(real.size())) {
          cv::Mat r;
          cv::resize(real[i], r, size, 0, 0, cv::INTER_AREA);
          images.push_back(r);
        }
      }
      if (images.empty()) continue;
      std::vector<Row> rows;
      double sift_ms = 0;
      for (const Method& method : methods) {
        Row row;
        row.method = method.name;
        for (const cv::Mat& img : images) {
          std::vector<cv::KeyPoint> k1, k2;
          cv::Mat d1, d2;
          row.cpu_ms += MinCpuMs(repeats, [&] { method.run(img, 1, &k1, &d1); });
          const double t0 = WallSeconds();
          method.run(img, 2, &k2, &d2);
          row.wall2_ms += (WallSeconds() - t0) * 1e3;
          row.keypoints += static_cast<double>(k1.size());
          // Rotation by 30 degrees about the centre (counter-clockwise as displayed).
          const cv::Point2f c((img.cols - 1) / 2.f, (img.rows - 1) / 2.f);
          const cv::Matx23d rot(cv::getRotationMatrix2D(c, 30.0, 1.0));
          cv::Mat rotated;
          cv::warpAffine(img, rotated, cv::Mat(rot), img.size(), cv::INTER_LINEAR,
                         cv::BORDER_CONSTANT);
          method.run(rotated, 2, &k2, &d2);
          int ok = 0, total = 0;
          CountCorrect(k1, d1, k2, d2, method.norm, method.laplacian_sign, rot, &ok, &total);
          row.rot_correct += ok;
          row.rot_total += total;
          // Scale by 0.7 (pixel-centre convention of cv::resize).
          const double f = 0.7;
          cv::Mat scaled;
          cv::resize(img, scaled, cv::Size(), f, f, cv::INTER_AREA);
          const cv::Matx23d sc(f, 0, 0.5 * f - 0.5, 0, f, 0.5 * f - 0.5);
          method.run(scaled, 2, &k2, &d2);
          CountCorrect(k1, d1, k2, d2, method.norm, method.laplacian_sign, sc, &ok, &total);
          row.scale_correct += ok;
          row.scale_total += total;
          ++row.images;
        }
        if (method.name == "sift") sift_ms = row.cpu_ms;
        rows.push_back(row);
      }
      for (const Row& row : rows) PrintRow(set, size, row, sift_ms);
      std::fflush(stdout);
      // SURF stages at threshold 400, single thread: detection alone (upright, no descriptor),
      // then with orientation, then with orientation and descriptor.
      StageRow st{set, size};
      for (const cv::Mat& img : images) {
        SurfOptions o;
        o.hessian_threshold = 400.0;
        o.num_threads = 1;
        std::vector<cv::KeyPoint> k;
        cv::Mat d;
        SurfOptions up = o;
        up.upright = true;
        const double detect =
            MinCpuMs(repeats, [&] { (void)DetectAndComputeSurf(img, up, &k, nullptr); });
        const double orient =
            MinCpuMs(repeats, [&] { (void)DetectAndComputeSurf(img, o, &k, nullptr); });
        const double full = MinCpuMs(repeats, [&] { (void)DetectAndComputeSurf(img, o, &k, &d); });
        st.keypoints += static_cast<double>(k.size());
        st.detect_ms += detect;
        st.orient_ms += orient - detect;
        st.describe_ms += full - orient;
      }
      const double m = static_cast<double>(images.size());
      st.keypoints /= m;
      st.detect_ms /= m;
      st.orient_ms /= m;
      st.describe_ms /= m;
      stages.push_back(st);
    }
  }
  std::printf("\nsurf-400 stages (ms per image, single-thread CPU; us per keypoint in brackets)\n");
  std::printf("%-10s %-9s %6s %10s %18s %18s\n", "set", "size", "kpts", "detect", "orientation",
              "descriptor");
  for (const StageRow& st : stages) {
    const double per = st.keypoints > 0 ? 1e3 / st.keypoints : 0.0;
    std::printf("%-10s %4dx%-4d %6.0f %10.1f %8.1f (%5.2f us) %8.1f (%5.2f us)\n", st.set.c_str(),
                st.size.width, st.size.height, st.keypoints, st.detect_ms, st.orient_ms,
                st.orient_ms * per, st.describe_ms, st.describe_ms * per);
  }
  return 0;
}

}  // namespace
}  // namespace helimap::features

int main(int argc, char** argv) {
  return helimap::RunCli("bench_features_surf",
                         [&] { return helimap::features::Main(argc, argv); });
}
