// Writes degraded copies of a folder of survey stills for the map builder's robustness matrix,
// keeping every image's metadata (EXIF focal length, GPS) so that the copies are built exactly
// like the originals:
//   degrade_images --in DIR --out DIR [--grey] [--scale S] [--blur SIGMA_PX]
//                  [--exposure F --seed N] [--every K]
// --grey keeps one channel (luma), --scale resizes (area interpolation), --blur adds Gaussian blur,
// --exposure multiplies each image by a gain drawn in [1 - F, 1 + F] (deterministic from --seed),
// --every K keeps every K-th image (by sorted name). EXIF pixel dimensions are left as in the
// originals (they describe the camera's sensor readout; the map builder scales priors by the
// decoded size).
#include <OpenImageIO/imagebuf.h>
#include <OpenImageIO/imagebufalgo.h>
#include <OpenImageIO/imageio.h>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <filesystem>
#include <string>
#include <vector>

#include "base/cli.h"

namespace {
namespace fs = std::filesystem;
using helimap::ArgParser;
using helimap::Status;

// splitmix64: the same gains on every standard library.
double Uniform01(uint64_t* state) {
  uint64_t z = (*state += 0x9E3779B97F4A7C15ull);
  z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
  z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
  z ^= z >> 31;
  return static_cast<double>(z >> 11) / 9007199254740992.0;
}

struct Degrade {
  bool grey = false;
  double scale = 1.0;
  double blur_px = 0.0;
  double exposure = 0.0;
  uint64_t seed = 1;
};

Status DegradeOne(const fs::path& in, const fs::path& out, const Degrade& d, uint64_t* rng) {
  OIIO::ImageBuf src(in.string());
  if (!src.read(0, 0, true, OIIO::TypeDesc::FLOAT)) {
    return Status::IoError(in.string() + ": " + src.geterror());
  }
  OIIO::ImageBuf img = src;
  if (d.grey && img.nchannels() >= 3) {
    const float w[] = {0.299f, 0.587f, 0.114f};
    img = OIIO::ImageBufAlgo::channel_sum(img, w);
  }
  if (d.scale != 1.0) {
    const OIIO::ROI r = img.roi();
    const int w = std::max(1, static_cast<int>(r.width() * d.scale + 0.5));
    const int h = std::max(1, static_cast<int>(r.height() * d.scale + 0.5));
    img =
        OIIO::ImageBufAlgo::resize(img, "", 0.0f, OIIO::ROI(0, w, 0, h, 0, 1, 0, img.nchannels()));
  }
  if (d.blur_px > 0) {
    const float width = static_cast<float>(2 * static_cast<int>(std::ceil(3.0 * d.blur_px)) + 1);
    OIIO::ImageBuf k = OIIO::ImageBufAlgo::make_kernel("gaussian", width, width);
    img = OIIO::ImageBufAlgo::convolve(img, k);
  }
  if (d.exposure > 0) {
    const float gain = static_cast<float>(1.0 + d.exposure * (2.0 * Uniform01(rng) - 1.0));
    img = OIIO::ImageBufAlgo::mul(img, gain);
  }
  OIIO::ImageSpec spec = img.spec();
  // The original's metadata (EXIF, GPS), without its pixel layout.
  for (const auto& p : src.spec().extra_attribs)
    spec.attribute(p.name().string(), p.type(), p.data());
  spec.set_format(OIIO::TypeDesc::UINT8);
  spec.attribute("Compression", "jpeg:92");
  OIIO::ImageBuf outbuf(spec);
  OIIO::ImageBufAlgo::copy(outbuf, img, OIIO::TypeDesc::UINT8);
  outbuf.specmod() = spec;
  if (!outbuf.write(out.string(), OIIO::TypeDesc::UINT8)) {
    return Status::IoError(out.string() + ": " + outbuf.geterror());
  }
  return Status::Ok();
}

int Run(int argc, const char* const* argv) {
  ArgParser args("degrade_images", "Degraded copies of survey stills, metadata kept.");
  args.AddOption("in", "input folder", "", true);
  args.AddOption("out", "output folder (created)", "", true);
  args.AddFlag("grey", "one luma channel");
  args.AddOption("scale", "resize factor", "1");
  args.AddOption("blur", "Gaussian blur sigma, pixels (after resizing)", "0");
  args.AddOption("exposure", "per-image gain in [1-F, 1+F]", "0");
  args.AddOption("seed", "seed of the gains", "1");
  args.AddOption("every", "keep every K-th image", "1");
  if (Status s = args.Parse(argc, argv, 1); !s.ok())
    return helimap::ExitWithError("degrade_images", s);
  if (args.help_requested()) {
    std::printf("%s", args.Help().c_str());
    return 0;
  }
  Degrade d;
  d.grey = args.Flag("grey");
  auto scale = args.GetDouble("scale");
  auto blur = args.GetDouble("blur");
  auto exposure = args.GetDouble("exposure");
  auto seed = args.GetInt("seed");
  auto every = args.GetInt("every");
  for (const Status& s :
       {scale.status(), blur.status(), exposure.status(), seed.status(), every.status()}) {
    if (!s.ok()) return helimap::ExitWithError("degrade_images", s);
  }
  if (!(*scale > 0) || *blur < 0 || *exposure < 0 || *exposure >= 1 || *every < 1) {
    return helimap::ExitWithError(
        "degrade_images", Status::InvalidArgument("need scale > 0, blur >= 0, 0 <= exposure < 1, "
                                                  "every >= 1"));
  }
  d.scale = *scale;
  d.blur_px = *blur;
  d.exposure = *exposure;
  uint64_t rng = static_cast<uint64_t>(*seed);
  std::vector<fs::path> files;
  for (const auto& e : fs::directory_iterator(args.Get("in"))) {
    if (e.is_regular_file() || e.is_symlink()) files.push_back(e.path());
  }
  std::sort(files.begin(), files.end());
  fs::create_directories(args.Get("out"));
  int written = 0;
  for (size_t i = 0; i < files.size(); i += static_cast<size_t>(*every)) {
    const fs::path out = fs::path(args.Get("out")) / files[i].filename().replace_extension(".jpg");
    if (Status s = DegradeOne(files[i], out, d, &rng); !s.ok()) {
      return helimap::ExitWithError("degrade_images", s);
    }
    ++written;
  }
  std::printf("degrade_images: %d images written to %s\n", written, args.Get("out").c_str());
  return 0;
}

}  // namespace

int main(int argc, char** argv) { return Run(argc, argv); }
