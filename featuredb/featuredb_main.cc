// featuredb: inspect, verify and export `.hmap` map packages.
//
//   featuredb info PKG [--json]
//   featuredb verify PKG
//   featuredb export PKG --format json|ply|colmap-text --out DIR
#include <iostream>
#include <string>

#include "base/cli.h"
#include "featuredb/package_export.h"
#include "featuredb/package_reader.h"

namespace helimap {
namespace featuredb {
namespace {

constexpr char kUsage[] =
    "usage: featuredb <command> PKG [options]\n"
    "  info PKG [--json]                                   counts, extent, geo frame, features,\n"
    "                                                      tiles, size by section\n"
    "  verify PKG                                          full checksum + structure check\n"
    "  export PKG --format json|ply|colmap-text --out DIR  landmarks as PLY, COLMAP text model,\n"
    "                                                      or a JSON summary\n"
    "Run 'featuredb <command> --help' for details.\n";

int Info(int argc, const char* const* argv) {
  ArgParser args("featuredb info", "Prints what a map package holds, without reading landmarks.");
  args.AddPositional("PKG", "the .hmap package");
  args.AddFlag("json", "print JSON instead of text");
  if (Status s = args.Parse(argc, argv, 2); !s.ok()) return ExitWithError("featuredb info", s);
  if (args.help_requested()) {
    std::cout << args.Help();
    return 0;
  }
  auto reader = PackageReader::Open(args.Get("PKG"));
  if (!reader.ok()) return ExitWithError("featuredb info", reader.status());
  if (args.Flag("json")) {
    auto j = PackageSummaryJson(*reader);
    if (!j.ok()) return ExitWithError("featuredb info", j.status());
    std::cout << j->dump(2) << "\n";
  } else {
    auto text = PackageSummaryText(*reader);
    if (!text.ok()) return ExitWithError("featuredb info", text.status());
    std::cout << *text;
  }
  return 0;
}

int Verify(int argc, const char* const* argv) {
  ArgParser args("featuredb verify",
                 "Verifies every checksum and structural rule; exit 0 when the package is sound, "
                 "1 with the failing section otherwise.");
  args.AddPositional("PKG", "the .hmap package");
  if (Status s = args.Parse(argc, argv, 2); !s.ok()) return ExitWithError("featuredb verify", s);
  if (args.help_requested()) {
    std::cout << args.Help();
    return 0;
  }
  auto reader = PackageReader::Open(args.Get("PKG"));
  if (!reader.ok()) return ExitWithError("featuredb verify", reader.status());
  if (Status s = reader->VerifyAll(); !s.ok()) return ExitWithError("featuredb verify", s);
  std::cout << args.Get("PKG") << ": OK (" << reader->sections().size() << " sections, "
            << reader->file_size() << " bytes verified)\n";
  return 0;
}

int Export(int argc, const char* const* argv) {
  ArgParser args("featuredb export",
                 "Exports a package: json (summary.json), ply (landmarks.ply) or colmap-text "
                 "(cameras.txt, images.txt, points3D.txt).");
  args.AddPositional("PKG", "the .hmap package");
  args.AddOption("format", "json|ply|colmap-text", "", true);
  args.AddOption("out", "output directory (created if missing)", "", true);
  if (Status s = args.Parse(argc, argv, 2); !s.ok()) return ExitWithError("featuredb export", s);
  if (args.help_requested()) {
    std::cout << args.Help();
    return 0;
  }
  const std::string format = args.Get("format");
  if (format != "json" && format != "ply" && format != "colmap-text") {
    return ExitWithError(
        "featuredb export",
        Status::InvalidArgument("--format must be json, ply or colmap-text, got '" + format + "'"));
  }
  auto reader = PackageReader::Open(args.Get("PKG"));
  if (!reader.ok()) return ExitWithError("featuredb export", reader.status());
  const std::string& out = args.Get("out");
  Status s = format == "json"  ? ExportJson(*reader, out)
             : format == "ply" ? ExportPly(*reader, out)
                               : ExportColmapText(*reader, out);
  if (!s.ok()) return ExitWithError("featuredb export", s);
  std::cerr << "featuredb export: wrote " << format << " to " << out << "\n";
  return 0;
}

int Main(int argc, const char* const* argv) {
  const std::string command = argc >= 2 ? argv[1] : "";
  if (command == "info") return Info(argc, argv);
  if (command == "verify") return Verify(argc, argv);
  if (command == "export") return Export(argc, argv);
  if (command == "--help" || command == "-h" || command == "help") {
    std::cout << kUsage;
    return 0;
  }
  std::cerr << (command.empty() ? "featuredb: missing command\n"
                                : "featuredb: unknown command '" + command + "'\n")
            << kUsage;
  return 2;
}

}  // namespace
}  // namespace featuredb
}  // namespace helimap

int main(int argc, char** argv) {
  return helimap::RunCli("featuredb", [&] { return helimap::featuredb::Main(argc, argv); });
}
