// The orbital check's no-harm figures on the real chain (issue 14 item 1), run by hand: for each
// scene `simulate scene` -> `mapbuilder build` -> `tiler build --images` (ortho patches, the
// check's top-down view) -> `mapbuilder check-orbital --report`, then the map's aerial camera
// centres before and after the check against the scene's truth (sim::AlignMapToTruth, the best 3-D
// similarity, as `evaluate --map`): RMS after the similarity (rigidity: the check must never raise
// it), and the similarity's scale and yaw (the GPS registration error the check is there to
// remove).
//   orbital_noharm [--work DIR] [--scenes small:rich:1,yard:poor:2,...] [--bin build/bin]
// The simulated scenes and the maps are kept in DIR and reused; the check is always re-run.
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <iostream>
#include <nlohmann/json.hpp>
#include <sstream>
#include <string>
#include <vector>

#include "base/cli.h"
#include "base/file_util.h"
#include "featuredb/package_reader.h"
#include "sim/evaluate.h"

namespace helimap {
namespace {

constexpr char kProgram[] = "orbital_noharm";
constexpr char kDefaultScenes[] =
    "small:rich:1,small:rich:2,small:rich:3,small:poor:1,small:poor:2,small:repetitive:1,"
    "small:repetitive:2,yard:rich:1,yard:poor:1,yard:repetitive:1";

// Runs `command` with its output appended to `log`; returns the exit code.
int RunTool(const std::string& command, const std::string& log) {
  const int rc = std::system((command + " >>" + log + " 2>&1").c_str());
  return WIFEXITED(rc) ? WEXITSTATUS(rc) : -1;
}

struct Frame {
  double rms_m = 0, scale = 0, yaw_deg = 0;
};

Expected<Frame> FrameOf(const std::string& package, const sim::GroundTruth& truth) {
  HELIMAP_ASSIGN_OR_RETURN(featuredb::PackageReader reader,
                           featuredb::PackageReader::Open(package));
  HELIMAP_ASSIGN_OR_RETURN(featuredb::MapPackage pkg, reader.ReadAll());
  std::vector<std::pair<std::string, Eigen::Vector3d>> centres;
  for (const auto& im : pkg.images) {
    const std::array<double, 3> c = featuredb::CameraCentre(im);
    centres.push_back({im.name, Eigen::Vector3d(c[0], c[1], c[2])});
  }
  HELIMAP_ASSIGN_OR_RETURN(sim::MapAlignment a, sim::AlignMapToTruth(truth, centres));
  return Frame{a.rms_m, a.scale, a.yaw_rad * 180.0 / M_PI};
}

Status Run(int argc, const char* const* argv) {
  ArgParser args(kProgram, "The orbital check on mapbuilder maps of simulated scenes: no harm?");
  args.AddOption("work", "folder for scenes, maps and logs (reused)", "out/orbital_noharm");
  args.AddOption("scenes", "preset:terrain:seed list", kDefaultScenes);
  args.AddOption("bin", "the tools' folder", "build/bin");
  HELIMAP_RETURN_IF_ERROR(args.Parse(argc, argv));
  if (args.help_requested()) {
    std::cout << args.Help();
    return Status::Ok();
  }
  const std::string work = args.Get("work"), bin = args.Get("bin");
  std::vector<std::string> scenes;
  {
    std::stringstream ss(args.Get("scenes"));
    for (std::string s; std::getline(ss, s, ',');) scenes.push_back(s);
  }
  std::printf(
      "| scene | regions scored / passed before / passed after / refined / propagated | verdict "
      "(exit) | cameras RMS before -> after (m) | scale before -> after | yaw before -> after "
      "(deg) | harm |\n|---|---|---|---|---|---|---|\n");
  int harmed = 0;
  for (const std::string& scene : scenes) {
    std::string preset, terrain, seed;
    std::stringstream ss(scene);
    std::getline(ss, preset, ':');
    std::getline(ss, terrain, ':');
    std::getline(ss, seed, ':');
    const std::string d = work + "/" + preset + "-" + terrain + "-" + seed;
    const std::string log = d + ".log";
    HELIMAP_RETURN_IF_ERROR(CreateDirectories(d));
    if (!PathExists(d + "/scene/scene.json") &&
        RunTool(bin + "/simulate scene --preset " + preset + " --terrain " + terrain + " --seed " +
                    seed + " --no-video --out " + d + "/scene",
                log) != 0) {
      return Status::Internal("simulate failed, see " + log);
    }
    if (!PathExists(d + "/tiled.hmap")) {
      if (RunTool(bin + "/mapbuilder build --images " + d + "/scene/aerial/images --out " + d +
                      "/map.hmap --work " + d + "/map.work",
                  log) != 0) {
        std::printf("| %s | mapbuilder failed (see %s) | | | | | |\n", scene.c_str(), log.c_str());
        continue;
      }
      if (RunTool(bin + "/tiler build " + d + "/map.hmap --out " + d + "/tiled.hmap --images " + d +
                      "/scene/aerial/images",
                  log) != 0) {
        return Status::Internal("tiler failed, see " + log);
      }
    }
    const int rc = RunTool(bin + "/mapbuilder check-orbital " + d + "/tiled.hmap --orbital " + d +
                               "/scene/orbital/orbital.png --out " + d + "/checked.hmap --report " +
                               d + "/check.json",
                           log);
    if (rc != 0 && rc != 3) return Status::Internal("check-orbital failed, see " + log);
    HELIMAP_ASSIGN_OR_RETURN(std::string text, ReadFileToString(d + "/check.json"));
    const nlohmann::json j = nlohmann::json::parse(text, nullptr, false);
    if (!j.is_object()) return Status::Corruption(d + "/check.json: not JSON");
    HELIMAP_ASSIGN_OR_RETURN(sim::GroundTruth truth, sim::ReadGroundTruth(d + "/scene"));
    HELIMAP_ASSIGN_OR_RETURN(Frame before, FrameOf(d + "/tiled.hmap", truth));
    HELIMAP_ASSIGN_OR_RETURN(Frame after, FrameOf(d + "/checked.hmap", truth));
    // 0.1 mm: the same rigid map, moved as a whole, differs by rounding only.
    const bool harm = after.rms_m > before.rms_m + 1e-4;
    harmed += harm ? 1 : 0;
    std::printf(
        "| %s | %d / %d / %d / %d / %d | %s (%d) | %.4f -> %.4f | %.4f -> %.4f | %.2f -> %.2f | "
        "%s |\n",
        scene.c_str(), j["num_scored"].get<int>(), j["num_passed_before"].get<int>(),
        j["num_passed"].get<int>(), j["num_refined"].get<int>(), j["num_propagated"].get<int>(),
        j["verdict"].get<std::string>().c_str(), rc, before.rms_m, after.rms_m, before.scale,
        after.scale, before.yaw_deg, after.yaw_deg, harm ? "WORSE" : "no");
    std::fflush(stdout);
  }
  std::printf("%d of %zu scenes harmed\n", harmed, scenes.size());
  return Status::Ok();
}

}  // namespace
}  // namespace helimap

int main(int argc, char** argv) {
  return helimap::RunCli(helimap::kProgram, [&]() {
    const helimap::Status s = helimap::Run(argc, argv);
    return s.ok() ? 0 : helimap::ExitWithError(helimap::kProgram, s);
  });
}
