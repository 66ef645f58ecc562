#include "geomatch/check_orbital_command.h"

#include <iostream>
#include <opencv2/imgcodecs.hpp>
#include <optional>

#include "base/cli.h"
#include "base/file_util.h"
#include "featuredb/package_reader.h"
#include "featuredb/package_writer.h"
#include "geomatch/orbital_check.h"

namespace helimap::geomatch {
namespace {

constexpr char kProgram[] = "check-orbital";

// Sets *exit_code to 0 (the map passed) or kCheckOrbitalUnverified.
Status Run(int argc, const char* const* argv, int* exit_code) {
  ArgParser args(
      kProgram,
      "Checks a map package against an orbital image region by region (MST + shared edges), "
      "refines failing regions by robust ICP, keeps a correction only where the corrected region "
      "passes, applies the main group of agreeing corrections as one similarity to the whole "
      "map (rigidly; --piecewise: one similarity per group) and writes the corrected package.\n"
      "Exit status: 0 = every scored region passes on the map as written; 3 = the map was "
      "checked (and written with --out) but some region does not pass, or none could be scored "
      "(unverified); 2 = bad arguments; 1 = other errors. The last line of the report says "
      "whether the map was corrected and improved (more regions pass, none lost): use the "
      "corrected package only then.");
  args.AddPositional("PKG", "the map package (.hmap)");
  args.AddOption("orbital", "the orbital image", "", true);
  args.AddOption("georef", "geo-reference JSON of the orbital image (default: beside it)");
  args.AddOption("ortho",
                 "the map's orthophoto (e.g. tiler orthomosaic; map_from_pixel JSON "
                 "beside it); default: the package's tile ortho patches, if any");
  args.AddOption("roi", "region size W,H in metres (default: the images' ground footprint)");
  args.AddOption("threshold", "shared-edge fraction at which a region passes", "0.2");
  args.AddOption("tolerance", "edge end-point tolerance, orbital pixels", "2");
  args.AddOption("detector", "sift|surf", "sift");
  args.AddFlag("no-refine", "score only, do not correct");
  args.AddFlag("piecewise",
               "correct disagreeing groups of regions separately (a drifted segment; changes the "
               "map's shape) when every scored region then passes; default: one similarity, "
               "applied to the whole map");
  args.AddOption("out", "write the corrected package here (atomically)");
  args.AddOption("report", "write the report as JSON here (verdict, corrected, improved, regions)");
  HELIMAP_RETURN_IF_ERROR(args.Parse(argc, argv));
  if (args.help_requested()) {
    std::cout << args.Help();
    return Status::Ok();
  }
  OrbitalCheckOptions o;
  if (args.Has("roi")) {
    HELIMAP_ASSIGN_OR_RETURN(std::vector<double> roi, args.GetDoubles("roi"));
    if (roi.size() != 2 || !(roi[0] > 0) || !(roi[1] > 0)) {
      return Status::InvalidArgument("--roi must be W,H with positive metres");
    }
    o.roi_width_m = roi[0];
    o.roi_height_m = roi[1];
  }
  HELIMAP_ASSIGN_OR_RETURN(o.pass_threshold, args.GetDouble("threshold"));
  HELIMAP_ASSIGN_OR_RETURN(o.edge_tolerance_px, args.GetDouble("tolerance"));
  if (args.Get("detector") == "sift") {
    o.detector = features::FeatureType::kSift;
  } else if (args.Get("detector") == "surf") {
    o.detector = features::FeatureType::kSurf;
  } else {
    return Status::InvalidArgument("--detector must be sift|surf");
  }
  o.refine = !args.Flag("no-refine");
  o.piecewise = args.Flag("piecewise");
  HELIMAP_RETURN_IF_ERROR(o.Check());

  const std::string orbital_path = args.Get("orbital");
  MapGeoref georef;
  if (args.Has("georef")) {
    HELIMAP_ASSIGN_OR_RETURN(georef, ReadGeorefJson(args.Get("georef")));
  } else {
    HELIMAP_ASSIGN_OR_RETURN(std::optional<MapGeoref> found, FindGeorefBeside(orbital_path));
    if (!found) {
      return Status::InvalidArgument(orbital_path +
                                     ": no geo-reference found beside it; pass --georef FILE");
    }
    georef = *found;
  }
  const cv::Mat orbital = cv::imread(orbital_path, cv::IMREAD_UNCHANGED);
  if (orbital.empty()) {
    if (!PathExists(orbital_path)) return Status::NotFound(orbital_path + ": no such image");
    return Status::InvalidArgument(orbital_path + ": not a readable image");
  }
  const std::string pkg_path = args.Get("PKG");
  HELIMAP_ASSIGN_OR_RETURN(featuredb::PackageReader reader,
                           featuredb::PackageReader::Open(pkg_path));
  HELIMAP_ASSIGN_OR_RETURN(featuredb::MapPackage package, reader.ReadAll());
  std::optional<MapOrthophoto> ortho;
  if (args.Has("ortho")) {
    const std::string path = args.Get("ortho");
    HELIMAP_ASSIGN_OR_RETURN(std::optional<MapGeoref> og, FindGeorefBeside(path));
    if (!og) return Status::InvalidArgument(path + ": no map_from_pixel JSON found beside it");
    cv::Mat img = cv::imread(path, cv::IMREAD_UNCHANGED);
    if (img.empty() || img.depth() != CV_8U || (img.channels() != 3 && img.channels() != 4)) {
      return Status::InvalidArgument(path + ": not a readable 8-bit BGR(A) image");
    }
    MapOrthophoto m;
    if (img.channels() == 4) {
      std::vector<cv::Mat> ch;
      cv::split(img, ch);
      m.alpha = ch[3];
      cv::merge(std::vector<cv::Mat>{ch[0], ch[1], ch[2]}, m.bgr);
    } else {
      m.bgr = img;
    }
    m.map_from_pixel = og->world_from_pixel;
    ortho = std::move(m);
  } else {
    Expected<MapOrthophoto> patches = OrthophotoFromTilePatches(package);
    if (patches.ok()) {
      ortho = std::move(*patches);
    } else if (patches.status().code() != StatusCode::kNotFound) {
      return patches.status().WithContext(pkg_path);
    }
  }
  if (!ortho) std::cerr << "check-orbital: no orthophoto; rendering landmarks (less reliable)\n";
  Expected<OrbitalCheckReport> report =
      CheckOrbital(&package, orbital, georef, o, ortho ? &*ortho : nullptr);
  if (!report.ok()) return report.status().WithContext(pkg_path);
  std::cout << FormatReport(*report);
  if (args.Has("report")) {
    HELIMAP_RETURN_IF_ERROR(WriteFileAtomically(args.Get("report"), ReportToJson(*report)));
  }
  if (args.Has("out")) {
    featuredb::WriteOptions wo;
    wo.fresh_package_id = true;
    package.metadata.extra.emplace_back(
        "orbital_check",
        std::string(report->verdict == MapVerdict::kPassed ? "passed" : "unverified") + ", " +
            std::to_string(report->num_passed) + " of " + std::to_string(report->num_scored) +
            " scored regions pass, " + std::to_string(report->num_refined) + " refined");
    HELIMAP_ASSIGN_OR_RETURN(featuredb::WriteSummary ws,
                             featuredb::WritePackage(package, args.Get("out"), wo));
    std::cout << "wrote " << args.Get("out") << " (" << ws.file_size << " bytes)\n";
  }
  *exit_code = report->verdict == MapVerdict::kPassed ? 0 : kCheckOrbitalUnverified;
  return Status::Ok();
}

}  // namespace

int RunCheckOrbitalCommand(int argc, const char* const* argv) {
  return RunCli(kProgram, [&]() {
    int exit_code = 0;
    const Status s = Run(argc, argv, &exit_code);
    if (!s.ok()) return ExitWithError(kProgram, s);
    return exit_code;
  });
}

}  // namespace helimap::geomatch
