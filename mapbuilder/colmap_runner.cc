#include "mapbuilder/colmap_runner.h"

#include <fcntl.h>
#include <poll.h>
#include <signal.h>
#include <spawn.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <chrono>
#include <cstdio>
#include <cstring>
#include <deque>
#include <filesystem>
#include <fstream>
#include <regex>
#include <sstream>

#include "base/file_util.h"
#include "base/logging.h"

extern char** environ;

namespace helimap {
namespace mapbuilder {
namespace {

std::string FormatDouble(double v) {
  char buf[64];
  std::snprintf(buf, sizeof(buf), "%.6g", v);
  return buf;
}

}  // namespace

Status SubprocessOptions::Check() const {
  if (timeout_s < 0.0) return Status::InvalidArgument("SubprocessOptions.timeout_s must be >= 0");
  return Status::Ok();
}

Expected<SubprocessResult> RunSubprocess(const std::vector<std::string>& argv,
                                         const SubprocessOptions& options) {
  HELIMAP_RETURN_IF_ERROR(options.Check());
  if (argv.empty()) return Status::InvalidArgument("RunSubprocess: empty command");
  const std::string exe = FindExecutable(argv[0]);
  if (exe.empty()) {
    return Status::NotFound(argv[0] +
                            ": program not found in PATH (install it, e.g. "
                            "`apt-get install colmap`, or pass its path)");
  }
  std::FILE* log = nullptr;
  if (!options.log_path.empty()) {
    log = std::fopen(options.log_path.c_str(), "a");
    if (log == nullptr) {
      return Status::IoError(options.log_path + ": cannot open log (" + std::strerror(errno) + ")");
    }
    std::fprintf(log, "$");
    for (const auto& a : argv) std::fprintf(log, " %s", a.c_str());
    std::fprintf(log, "\n");
    std::fflush(log);
  }
  int fds[2];
  if (pipe(fds) != 0) {
    if (log) std::fclose(log);
    return Status::IoError(std::string("pipe: ") + std::strerror(errno));
  }
  posix_spawn_file_actions_t actions;
  posix_spawn_file_actions_init(&actions);
  posix_spawn_file_actions_addclose(&actions, fds[0]);
  posix_spawn_file_actions_adddup2(&actions, fds[1], STDOUT_FILENO);
  posix_spawn_file_actions_adddup2(&actions, fds[1], STDERR_FILENO);
  posix_spawn_file_actions_addclose(&actions, fds[1]);
  posix_spawnattr_t attr;
  posix_spawnattr_init(&attr);
  posix_spawnattr_setflags(&attr, POSIX_SPAWN_SETPGROUP);
  posix_spawnattr_setpgroup(&attr, 0);  // Own process group, so a timeout kills its children too.

  std::vector<std::string> env_strings;
  for (char** e = environ; e && *e; ++e) env_strings.emplace_back(*e);
  for (const auto& e : options.extra_env) env_strings.push_back(e);
  std::vector<char*> envp;
  for (auto& e : env_strings) envp.push_back(e.data());
  envp.push_back(nullptr);
  std::vector<std::string> args = argv;
  std::vector<char*> argp;
  for (auto& a : args) argp.push_back(a.data());
  argp.push_back(nullptr);

  const auto start = std::chrono::steady_clock::now();
  pid_t pid = 0;
  const int rc = posix_spawn(&pid, exe.c_str(), &actions, &attr, argp.data(), envp.data());
  posix_spawn_file_actions_destroy(&actions);
  posix_spawnattr_destroy(&attr);
  close(fds[1]);
  if (rc != 0) {
    close(fds[0]);
    if (log) std::fclose(log);
    return Status::ExternalError(exe + ": cannot start (" + std::strerror(rc) + ")");
  }

  SubprocessResult result;
  std::deque<std::string> tail;
  std::string pending;
  auto handle_line = [&](const std::string& line) {
    if (log) {
      std::fputs(line.c_str(), log);
      std::fputc('\n', log);
    }
    tail.push_back(line);
    if (tail.size() > 40) tail.pop_front();
    if (options.on_line) options.on_line(line);
  };
  char buf[8192];
  bool eof = false;
  while (!eof) {
    const double elapsed =
        std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
    if (options.timeout_s > 0.0 && elapsed > options.timeout_s) {
      result.timed_out = true;
      kill(-pid, SIGTERM);
      usleep(200000);
      kill(-pid, SIGKILL);
      break;
    }
    pollfd p{fds[0], POLLIN, 0};
    const int pr = poll(&p, 1, 200);
    if (pr < 0 && errno == EINTR) continue;
    if (pr <= 0) continue;
    const ssize_t n = read(fds[0], buf, sizeof(buf));
    if (n < 0 && errno == EINTR) continue;
    if (n <= 0) {
      eof = true;
      break;
    }
    pending.append(buf, static_cast<size_t>(n));
    size_t pos;
    while ((pos = pending.find_first_of("\n\r")) != std::string::npos) {
      std::string line = pending.substr(0, pos);
      pending.erase(0, pos + 1);
      if (!line.empty()) handle_line(line);
    }
  }
  if (!pending.empty()) handle_line(pending);
  close(fds[0]);
  int wstatus = 0;
  while (waitpid(pid, &wstatus, 0) < 0 && errno == EINTR) {
  }
  result.wall_time_s =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  if (WIFEXITED(wstatus)) {
    result.exit_code = WEXITSTATUS(wstatus);
  } else if (WIFSIGNALED(wstatus)) {
    result.signal = WTERMSIG(wstatus);
  }
  for (const auto& l : tail) result.tail += l + "\n";
  if (log) {
    std::fprintf(log, "# exit %d signal %d timed_out %d wall %.1f s\n", result.exit_code,
                 result.signal, result.timed_out ? 1 : 0, result.wall_time_s);
    std::fclose(log);
  }
  return result;
}

Status MapperOptions::Check() const {
  if (colmap_executable.empty()) {
    return Status::InvalidArgument("MapperOptions.colmap_executable is empty");
  }
  if (timeout_s < 0.0) return Status::InvalidArgument("MapperOptions.timeout_s must be >= 0");
  if (num_threads == 0 || num_threads < -1) {
    return Status::InvalidArgument("MapperOptions.num_threads must be >= 1 or -1 (all cores)");
  }
  if (!(init_min_tri_angle_deg > 0.0 && init_min_tri_angle_deg < 90.0)) {
    return Status::InvalidArgument("MapperOptions.init_min_tri_angle_deg must be in (0, 90)");
  }
  if (init_min_num_inliers < 8 || min_num_matches < 8 || abs_pose_min_num_inliers < 4) {
    return Status::InvalidArgument(
        "MapperOptions: init_min_num_inliers and min_num_matches must be >= 8, "
        "abs_pose_min_num_inliers >= 4");
  }
  if (!(tri_min_angle_deg > 0.0)) {
    return Status::InvalidArgument("MapperOptions.tri_min_angle_deg must be positive");
  }
  if (!(ba_global_images_ratio > 1.0) || !(ba_global_points_ratio > 1.0)) {
    return Status::InvalidArgument("MapperOptions.ba_global_*_ratio must be > 1");
  }
  if (ba_global_max_num_iterations < 1 || ba_local_max_num_iterations < 1) {
    return Status::InvalidArgument("MapperOptions.ba_*_max_num_iterations must be >= 1");
  }
  if (extra_args.size() % 2 != 0) {
    return Status::InvalidArgument("MapperOptions.extra_args must be --name value pairs");
  }
  return Status::Ok();
}

std::vector<MapperModel> ListMapperModels(const std::string& output_path) {
  namespace fs = std::filesystem;
  std::vector<MapperModel> models;
  std::error_code ec;
  for (const auto& e : fs::directory_iterator(output_path, ec)) {
    if (!e.is_directory()) continue;
    const std::string name = e.path().filename().string();
    if (name.empty() || name.find_first_not_of("0123456789") != std::string::npos) continue;
    const fs::path images = e.path() / "images.bin";
    if (!fs::exists(e.path() / "cameras.bin") || !fs::exists(images) ||
        !fs::exists(e.path() / "points3D.bin")) {
      continue;
    }
    MapperModel m;
    m.path = e.path().string();
    m.index = std::stoi(name);
    std::ifstream in(images, std::ios::binary);
    uint64_t count = 0;
    if (in.read(reinterpret_cast<char*>(&count), sizeof(count))) {
      m.num_images = static_cast<long long>(count);
    }
    models.push_back(m);
  }
  std::sort(models.begin(), models.end(), [](const MapperModel& a, const MapperModel& b) {
    return a.num_images != b.num_images ? a.num_images > b.num_images : a.index < b.index;
  });
  return models;
}

std::vector<std::string> MapperFlags(const MapperOptions& o) {
  std::vector<std::string> f = {
      "--Mapper.num_threads",
      std::to_string(o.num_threads),
      "--Mapper.init_min_tri_angle",
      FormatDouble(o.init_min_tri_angle_deg),
      "--Mapper.init_min_num_inliers",
      std::to_string(o.init_min_num_inliers),
      "--Mapper.min_num_matches",
      std::to_string(o.min_num_matches),
      "--Mapper.abs_pose_min_num_inliers",
      std::to_string(o.abs_pose_min_num_inliers),
      "--Mapper.tri_min_angle",
      FormatDouble(o.tri_min_angle_deg),
      "--Mapper.ba_refine_focal_length",
      o.refine_focal_length ? "1" : "0",
      "--Mapper.ba_refine_principal_point",
      o.refine_principal_point ? "1" : "0",
      "--Mapper.ba_refine_extra_params",
      o.refine_extra_params ? "1" : "0",
      "--Mapper.ba_global_images_ratio",
      FormatDouble(o.ba_global_images_ratio),
      "--Mapper.ba_global_points_ratio",
      FormatDouble(o.ba_global_points_ratio),
      "--Mapper.ba_global_max_num_iterations",
      std::to_string(o.ba_global_max_num_iterations),
      "--Mapper.ba_local_max_num_iterations",
      std::to_string(o.ba_local_max_num_iterations),
      "--Mapper.multiple_models",
      o.multiple_models ? "1" : "0",
  };
  for (const auto& a : o.extra_args) f.push_back(a);
  return f;
}

Status RunColmapTool(const std::string& tool, const std::vector<std::string>& args,
                     const std::string& log_path, const MapperOptions& o) {
  HELIMAP_RETURN_IF_ERROR(o.Check());
  std::vector<std::string> argv = {o.colmap_executable, tool};
  argv.insert(argv.end(), args.begin(), args.end());
  SubprocessOptions so;
  so.log_path = log_path;
  so.timeout_s = o.timeout_s;
  so.extra_env = {"QT_QPA_PLATFORM=offscreen"};
  HLOG(INFO) << "running colmap " << tool << " (log: " << log_path << ")";
  HELIMAP_ASSIGN_OR_RETURN(const SubprocessResult r, RunSubprocess(argv, so));
  std::string what;
  if (r.timed_out) {
    what = "exceeded the time limit of " + FormatDouble(o.timeout_s) + " s";
  } else if (r.signal != 0) {
    what = "crashed with signal " + std::to_string(r.signal);
  } else if (r.exit_code != 0) {
    what = "exited with status " + std::to_string(r.exit_code);
  }
  if (what.empty()) return Status::Ok();
  return Status::ExternalError("colmap " + tool + " " + what + " (see " + log_path +
                               "); last output:\n" + r.tail);
}

Expected<MapperResult> RunColmapMapper(const std::string& database_path,
                                       const std::string& image_path,
                                       const std::string& output_path, const std::string& log_path,
                                       int num_images, const MapperOptions& o) {
  HELIMAP_RETURN_IF_ERROR(o.Check());
  if (!PathExists(database_path)) return Status::NotFound(database_path + ": no database");
  HELIMAP_RETURN_IF_ERROR(CreateDirectories(output_path));
  std::vector<std::string> argv = {o.colmap_executable, "mapper",       "--database_path",
                                   database_path,       "--image_path", image_path,
                                   "--output_path",     output_path};
  for (const auto& a : MapperFlags(o)) argv.push_back(a);

  Progress progress("mapper: registered images", std::max(1, num_images));
  static const std::regex kRegistering(R"(Registering image #(\d+) \((\d+)\))");
  SubprocessOptions so;
  so.log_path = log_path;
  so.timeout_s = o.timeout_s;
  so.extra_env = {"QT_QPA_PLATFORM=offscreen"};
  int registered = 0;
  so.on_line = [&](const std::string& line) {
    std::smatch m;
    if (std::regex_search(line, m, kRegistering)) {
      registered = std::max(registered, std::stoi(m[2]));
      progress.Update(std::min(registered, num_images));
    } else if (line.find("Initializing with image pair") != std::string::npos) {
      HLOG(DEBUG) << "mapper: " << line;
    }
  };
  HLOG(INFO) << "running colmap mapper (log: " << log_path << ")";
  auto run = RunSubprocess(argv, so);
  if (!run.ok()) return run.status();
  const SubprocessResult& r = *run;
  auto fail = [&](const std::string& what) {
    return Status::ExternalError("colmap mapper " + what + " (see " + log_path +
                                 "); last output:\n" + r.tail);
  };
  if (r.timed_out) {
    return fail("exceeded the time limit of " + FormatDouble(o.timeout_s) +
                " s (raise --mapper-timeout)");
  }
  if (r.signal != 0) return fail("crashed with signal " + std::to_string(r.signal));
  if (r.exit_code != 0) return fail("exited with status " + std::to_string(r.exit_code));
  MapperResult result;
  result.models = ListMapperModels(output_path);
  result.wall_time_s = r.wall_time_s;
  result.log_path = log_path;
  if (result.models.empty()) {
    return fail(
        "returned no model: no image pair could initialize a reconstruction (too little "
        "overlap or parallax; try a smaller --init-min-tri-angle or more images)");
  }
  return result;
}

}  // namespace mapbuilder
}  // namespace helimap
