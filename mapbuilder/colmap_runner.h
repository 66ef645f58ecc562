// Running the COLMAP 3.8 command-line program as a subprocess.
//
// Debian's COLMAP is a single executable (no library), so the map builder writes a database.db
// itself and runs `colmap mapper` on it. RunSubprocess() spawns a program with posix_spawn, sends
// its stdout and stderr into one log file, calls back for each output line (progress parsing), and
// kills the whole process group when a time limit passes. RunColmapMapper() wraps that with the
// options that suit nadir aerial surveys and reads the model folders it produced.
#pragma once

#include <functional>
#include <string>
#include <vector>

#include "base/status.h"

namespace helimap {
namespace mapbuilder {

// Outcome of one subprocess run.
struct SubprocessResult {
  int exit_code = -1;  // Exit status; -1 when killed by a signal or not started.
  int signal = 0;      // Terminating signal, 0 if none.
  bool timed_out = false;
  double wall_time_s = 0.0;
  std::string tail;  // The last ~40 lines of output, for error messages.
};

// Options of RunSubprocess().
struct SubprocessOptions {
  std::string log_path;    // Output (stdout + stderr) is appended here; "" to not keep it.
  double timeout_s = 0.0;  // Kill after this many seconds; 0 = no limit.
  std::vector<std::string> extra_env;  // "NAME=value" entries added to the environment.
  std::function<void(const std::string&)> on_line;  // Called for each output line, may be null.
  Status Check() const;
};

// Runs argv[0] (searched in PATH) with arguments argv[1..]. Returns an error only when the program
// cannot be started (NotFound when it does not exist); a non-zero exit, a crash or a timeout is
// reported in the result for the caller to judge.
Expected<SubprocessResult> RunSubprocess(const std::vector<std::string>& argv,
                                         const SubprocessOptions& options);

// Options of `colmap mapper` chosen for nadir aerial imagery; each maps to a --Mapper.* option.
struct MapperOptions {
  std::string colmap_executable = "colmap";  // Program name or path.
  double timeout_s = 3600.0;                 // Time limit of the mapper run, seconds; 0 = none.
  int num_threads = 2;                       // --Mapper.num_threads.
  double init_min_tri_angle_deg = 4.0;       // Short baselines over flat ground (default 16).
  int init_min_num_inliers = 100;            // Inliers of the initial pair.
  int min_num_matches = 15;                  // Verified matches for a pair to enter the graph.
  int abs_pose_min_num_inliers = 30;         // Inliers to register a new image.
  double tri_min_angle_deg = 1.5;            // Minimum triangulation angle of new points.
  bool refine_focal_length = true;           // Refine focal length in bundle adjustment.
  bool refine_principal_point = false;       // Refine the principal point.
  bool refine_extra_params = true;           // Refine distortion parameters.
  double ba_global_images_ratio = 1.4;       // Global BA after the model grew by this factor (1.1).
  double ba_global_points_ratio = 1.4;       // Same, for points (1.1).
  int ba_global_max_num_iterations = 30;     // Iterations of each global BA (50).
  int ba_local_max_num_iterations = 20;      // Iterations of each local BA (25).
  bool multiple_models = true;               // Let COLMAP start new models when registration stops.
  std::vector<std::string> extra_args;       // Further "--Name value" pairs passed verbatim.
  Status Check() const;
};

// The --Mapper.* flags of `options` (shared by mapper, mapper --input_path and
// point_triangulator), extra_args last.
std::vector<std::string> MapperFlags(const MapperOptions& options);

// Runs `colmap TOOL ARGS...` headless (QT_QPA_PLATFORM=offscreen) with options.colmap_executable
// and options.timeout_s, output appended to `log_path`. NotFound when COLMAP is missing;
// ExternalError naming the tool and the log, with its last lines, on a non-zero exit, a crash or a
// timeout.
Status RunColmapTool(const std::string& tool, const std::vector<std::string>& args,
                     const std::string& log_path, const MapperOptions& options);

// One sub-model folder written by the mapper.
struct MapperModel {
  std::string path;          // OUTPUT/N
  int index = 0;             // N
  long long num_images = 0;  // Images in images.bin (from its header count).
};

// Outcome of the mapper: every model found, largest first.
struct MapperResult {
  std::vector<MapperModel> models;
  double wall_time_s = 0.0;
  std::string log_path;
};

// Runs `colmap mapper --database_path DB --image_path IMAGES --output_path OUT` with `options`,
// logging to `log_path` and showing progress ("Registering image #N") against `num_images`.
// Errors: NotFound when COLMAP is missing, ExternalError on a crash, non-zero exit, timeout or no
// model (the message quotes the log's last lines and names the log file).
Expected<MapperResult> RunColmapMapper(const std::string& database_path,
                                       const std::string& image_path,
                                       const std::string& output_path, const std::string& log_path,
                                       int num_images, const MapperOptions& options);

// Lists the model sub-folders (N/ with cameras.bin, images.bin, points3D.bin) of a mapper output
// folder, largest (by registered images) first.
std::vector<MapperModel> ListMapperModels(const std::string& output_path);

}  // namespace mapbuilder
}  // namespace helimap
