// `geomatch`: the standalone CLI of the geomatch component.
//   geomatch track ...          flight-video tracking on a map image (see track_command.h)
//   geomatch check-orbital ...  orbital consistency check of a map package
//   (check_orbital_command.h)
#include <cstring>
#include <iostream>

#include "geomatch/check_orbital_command.h"
#include "geomatch/track_command.h"

int main(int argc, char** argv) {
  const char* usage =
      "usage: geomatch track --map-image MAP --video FLIGHT.mp4|--images DIR --out path.geojson "
      "...\n"
      "       geomatch check-orbital PKG --orbital ORBITAL.png [--roi W,H] ...\n"
      "       geomatch <command> --help\n";
  if (argc < 2) {
    std::cerr << usage;
    return 2;
  }
  if (std::strcmp(argv[1], "track") == 0) {
    return helimap::geomatch::RunTrackCommand(argc - 1, argv + 1);
  }
  if (std::strcmp(argv[1], "check-orbital") == 0) {
    return helimap::geomatch::RunCheckOrbitalCommand(argc - 1, argv + 1);
  }
  if (std::strcmp(argv[1], "--help") == 0 || std::strcmp(argv[1], "-h") == 0) {
    std::cout << usage;
    return 0;
  }
  std::cerr << "geomatch: unknown command '" << argv[1] << "'\n" << usage;
  return 2;
}
