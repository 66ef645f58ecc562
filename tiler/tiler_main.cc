// `tiler`: CGM package -> tiled package, orthomosaic products and mission extracts.
//
//   tiler build PKG --out TILED.hmap [--tile-size 10] [--overlap 2] [--compress pca32-u8]
//               [--shared-codebook]
//               [--images DIR] [--ortho DIR] ...
//   tiler extract TILED.hmap (--bbox x0,y0,x1,y1 | --corridor PATH.geojson [--buffer 10])
//               --out SMALL.hmap
// See docs/tiler.md.
#include <iostream>
#include <string>

#include "base/cli.h"
#include "base/file_util.h"
#include "base/logging.h"
#include "featuredb/package_reader.h"
#include "featuredb/package_writer.h"
#include "tiler/extract.h"
#include "tiler/ortho_io.h"
#include "tiler/orthomosaic.h"
#include "tiler/tiler.h"

namespace helimap::tiler {
namespace {

constexpr const char* kProgram = "tiler";

Expected<featuredb::MapPackage> ReadPackage(const std::string& path) {
  HELIMAP_ASSIGN_OR_RETURN(featuredb::PackageReader reader, featuredb::PackageReader::Open(path));
  return reader.ReadAll();
}

std::string ImageRoot(const ArgParser& args, const featuredb::MapPackage& p) {
  if (args.Has("images")) return args.Get("images");
  for (const auto& kv : p.metadata.extra) {
    if (kv.first == "image_root" || kv.first == "images_dir") return kv.second;
  }
  return "";
}

int Build(int argc, const char* const* argv) {
  ArgParser args("tiler build",
                 "Tiles a map package: per-tile landmarks (summarized, optionally compressed) with "
                 "prebuilt search indices, an elevation model and, with --ortho, an orthomosaic "
                 "(tiled TIFF, XYZ tiles, GeoTIFF) and per-tile orthophoto patches.");
  args.AddPositional("PKG", "the input map package (.hmap)");
  args.AddOption("out", "output tiled package", "", true);
  args.AddOption("tile-size", "tile edge in metres, or W,H; 0 = median image footprint", "10");
  args.AddOption("overlap", "margin around each tile whose landmarks it also holds, metres", "2");
  args.AddOption("min-track", "drop landmarks observed fewer times", "2");
  args.AddOption("max-per-tile", "cap of landmarks per tile (0 = none)", "0");
  args.AddOption("distinctiveness", "weight of distinctiveness vs observations in the cap, [0,1]",
                 "0.5");
  args.AddFlag("no-medoid", "keep the stored landmark descriptors instead of track medoids");
  args.AddFlag("shared-codebook",
               "store the descriptor codebook in the first tile only (others use it)");
  args.AddOption(
      "compress",
      "none | u8 | pca<D> | pca<D>-u8 | pq<M> | pca<D>-pq<M> (e.g. pca32-u8, pca32-pq16)", "none");
  args.AddOption("index", "brute_force | flann_kdtree | flann_hierarchical | flann_lsh | none",
                 "flann_kdtree");
  args.AddOption("trees", "trees of the kd-tree / hierarchical index", "4");
  args.AddOption("keypoints", "image keypoints kept: all | landmarks | none", "landmarks");
  args.AddOption("dem-cell", "elevation cell size, metres (0 = from landmark density)", "0");
  args.AddOption("images", "folder of the aerial images (else metadata 'image_root')");
  args.AddOption("ortho", "write the orthomosaic products into this folder");
  args.AddOption("ortho-gsd", "orthomosaic metres per pixel (0 = median aerial GSD)", "0");
  args.AddOption("ortho-patches", "per-tile orthophoto patches: png | jpg | none", "png");
  args.AddOption("xyz-format", "XYZ tile format: png | jpg", "png");
  if (Status s = args.Parse(argc, argv, 2); !s.ok()) return ExitWithError(kProgram, s);
  if (args.help_requested()) {
    std::cout << args.Help();
    return 0;
  }
  TilerOptions o;
  auto sizes = args.GetDoubles("tile-size");
  if (!sizes.ok()) return ExitWithError(kProgram, sizes.status());
  if (sizes->size() != 1 && sizes->size() != 2) {
    return ExitWithError(kProgram, Status::InvalidArgument("--tile-size: expected W or W,H"));
  }
  o.tile_size_x_m = (*sizes)[0];
  o.tile_size_y_m = sizes->size() == 2 ? (*sizes)[1] : (*sizes)[0];
  auto overlap = args.GetDouble("overlap");
  auto min_track = args.GetInt("min-track");
  auto cap = args.GetInt("max-per-tile");
  auto distinct = args.GetDouble("distinctiveness");
  auto trees = args.GetInt("trees");
  auto dem_cell = args.GetDouble("dem-cell");
  auto gsd = args.GetDouble("ortho-gsd");
  for (const Status* s : {&overlap.status(), &min_track.status(), &cap.status(), &distinct.status(),
                          &trees.status(), &dem_cell.status(), &gsd.status()}) {
    if (!s->ok()) return ExitWithError(kProgram, *s);
  }
  o.overlap_m = *overlap;
  o.summarize.min_track_length = static_cast<int>(*min_track);
  o.summarize.max_landmarks_per_tile = static_cast<int>(*cap);
  o.summarize.distinctiveness_weight = *distinct;
  o.summarize.medoid_descriptor = !args.Flag("no-medoid");
  o.shared_codebook = args.Flag("shared-codebook");
  auto codec = ParseCompression(args.Get("compress"));
  if (!codec.ok()) return ExitWithError(kProgram, codec.status());
  o.codec = *codec;
  if (args.Get("index") == "none") {
    o.build_index = false;
  } else {
    auto algo = features::MatchAlgorithmFromName(args.Get("index"));
    if (!algo.ok()) return ExitWithError(kProgram, algo.status());
    o.index.algorithm = *algo;
  }
  o.index.num_trees = static_cast<int>(*trees);
  auto policy = ParseKeypointPolicy(args.Get("keypoints"));
  if (!policy.ok()) return ExitWithError(kProgram, policy.status());
  o.keypoints = *policy;
  o.elevation.cell_size_m = *dem_cell;
  const std::string patches = args.Get("ortho-patches");
  if (patches != "png" && patches != "jpg" && patches != "none") {
    return ExitWithError(kProgram, Status::InvalidArgument("--ortho-patches: png, jpg or none"));
  }
  if (Status s = o.Check(); !s.ok()) return ExitWithError(kProgram, s);

  const std::string in_path = args.Get("PKG");
  auto input = ReadPackage(in_path);
  if (!input.ok()) return ExitWithError(kProgram, input.status());
  TilerSummary summary;
  auto tiled = BuildTiledPackage(*input, o, &summary);
  if (!tiled.ok()) return ExitWithError(kProgram, tiled.status().WithContext(in_path));

  if (args.Has("ortho")) {
    const std::string root = ImageRoot(args, *input);
    if (root.empty()) {
      return ExitWithError(
          kProgram, Status::InvalidArgument("--ortho needs the aerial images: give --images DIR"));
    }
    const std::string dir = args.Get("ortho");
    if (Status s = CreateDirectories(dir); !s.ok()) return ExitWithError(kProgram, s);
    OrthoOptions oo;
    oo.gsd_m = *gsd;
    // The mosaic covers the tile grid's landmark extent (DEM extent).
    auto mosaic = BuildOrthomosaic(*input, *tiled->elevation, root, oo);
    if (!mosaic.ok()) return ExitWithError(kProgram, mosaic.status());
    auto levels = WriteTiledTiff(*mosaic, dir + "/orthomosaic.tif");
    if (!levels.ok()) return ExitWithError(kProgram, levels.status());
    auto xyz = WriteXyzTiles(*mosaic, dir + "/xyz", args.Get("xyz-format"));
    if (!xyz.ok()) return ExitWithError(kProgram, xyz.status());
    HLOG(INFO) << "orthomosaic " << mosaic->bgr.cols << "x" << mosaic->bgr.rows << " at "
               << mosaic->gsd_m * 1000 << " mm/px from " << mosaic->images_used
               << " images: " << *levels << " MIP levels, " << xyz->tiles << " XYZ tiles (zoom 0.."
               << xyz->max_zoom << ")";
    if (tiled->geo_frame.has_geo) {
      auto geotiff = WriteGeoTiff(*mosaic, tiled->geo_frame, dir + "/orthomosaic_geo.tif");
      if (!geotiff.ok()) return ExitWithError(kProgram, geotiff.status());
      HLOG(INFO) << "GeoTIFF in " << geotiff->crs << " (affine fit residual "
                 << geotiff->fit_residual_px << " px)";
    }
    if (patches != "none") {
      if (Status s = AttachOrthoPatches(*mosaic, patches, 0.0, &*tiled); !s.ok()) {
        return ExitWithError(kProgram, s);
      }
    }
  }
  auto written = featuredb::WritePackage(*tiled, args.Get("out"));
  if (!written.ok()) return ExitWithError(kProgram, written.status());
  std::cout << "tiles " << summary.tiles << " (grid " << summary.grid.num_cols << "x"
            << summary.grid.num_rows << "), landmarks " << summary.output_landmarks << "/"
            << summary.input_landmarks << ", encoding " << summary.encoding << ", search bytes "
            << summary.search_descriptor_bytes + summary.codebook_bytes + summary.index_bytes
            << ", file " << written->file_size << " bytes -> " << args.Get("out") << "\n";
  return 0;
}

int Extract(int argc, const char* const* argv) {
  ArgParser args("tiler extract",
                 "Writes a smaller, self-contained package with only the tiles a region touches: a "
                 "map-frame bounding box, or a corridor (GeoJSON LineString, [lon,lat] when the "
                 "package is geo-registered unless the file says \"helimap_frame\":\"map\") with a "
                 "buffer.");
  args.AddPositional("PKG", "a tiled package");
  args.AddOption("out", "output package", "", true);
  args.AddOption("bbox", "x0,y0,x1,y1 in map metres");
  args.AddOption("corridor", "GeoJSON file with the planned traverse");
  args.AddOption("buffer", "corridor half-width, metres", "10");
  if (Status s = args.Parse(argc, argv, 2); !s.ok()) return ExitWithError(kProgram, s);
  if (args.help_requested()) {
    std::cout << args.Help();
    return 0;
  }
  if (args.Has("bbox") == args.Has("corridor")) {
    return ExitWithError(kProgram,
                         Status::InvalidArgument("give exactly one of --bbox and --corridor"));
  }
  auto package = ReadPackage(args.Get("PKG"));
  if (!package.ok()) return ExitWithError(kProgram, package.status());
  std::vector<size_t> tiles;
  if (args.Has("bbox")) {
    auto v = args.GetDoubles("bbox");
    if (!v.ok()) return ExitWithError(kProgram, v.status());
    if (v->size() != 4 || (*v)[0] > (*v)[2] || (*v)[1] > (*v)[3]) {
      return ExitWithError(kProgram, Status::InvalidArgument("--bbox: expected x0,y0,x1,y1 with "
                                                             "x0 <= x1, y0 <= y1"));
    }
    tiles = TilesInBox(*package, Box2{(*v)[0], (*v)[1], (*v)[2], (*v)[3]});
  } else {
    auto buffer = args.GetDouble("buffer");
    if (!buffer.ok()) return ExitWithError(kProgram, buffer.status());
    if (!(*buffer >= 0)) {
      return ExitWithError(kProgram, Status::InvalidArgument("--buffer must be >= 0"));
    }
    auto corridors = ReadCorridorGeoJson(args.Get("corridor"), package->geo_frame);
    if (!corridors.ok()) return ExitWithError(kProgram, corridors.status());
    tiles = TilesAlongCorridors(*package, *corridors, *buffer);
  }
  auto small = ExtractTiles(*package, tiles);
  if (!small.ok()) return ExitWithError(kProgram, small.status().WithContext(args.Get("PKG")));
  auto written = featuredb::WritePackage(*small, args.Get("out"));
  if (!written.ok()) return ExitWithError(kProgram, written.status());
  std::cout << "extract: " << small->tiles.size() << "/" << package->tiles.size() << " tiles, "
            << small->landmarks.size() << " landmarks, " << small->images.size() << " images, "
            << written->file_size << " bytes -> " << args.Get("out") << "\n";
  return 0;
}

int Main(int argc, const char* const* argv) {
  const std::string usage =
      "usage: tiler build PKG --out TILED.hmap [options]   (tiler build --help)\n"
      "       tiler extract PKG (--bbox x0,y0,x1,y1 | --corridor PATH.geojson [--buffer 10]) "
      "--out SMALL.hmap\n";
  if (argc < 2 || std::string(argv[1]) == "--help" || std::string(argv[1]) == "-h") {
    std::cout << usage;
    return argc < 2 ? 2 : 0;
  }
  const std::string command = argv[1];
  if (command == "build") return Build(argc, argv);
  if (command == "extract") return Extract(argc, argv);
  return ExitWithError(kProgram,
                       Status::InvalidArgument("unknown command '" + command + "'\n" + usage));
}

}  // namespace
}  // namespace helimap::tiler

int main(int argc, char** argv) {
  return helimap::RunCli("tiler", [&] { return helimap::tiler::Main(argc, argv); });
}
