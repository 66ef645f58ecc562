#include "sim/scene.h"

#include <fcntl.h>
#include <pthread.h>
#include <signal.h>
#include <spawn.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cerrno>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <opencv2/videoio.hpp>
#include <sstream>

#include "base/file_util.h"
#include "base/logging.h"
#include "sim/noise.h"

namespace helimap {
namespace sim {
namespace {

double NowS() {
  return std::chrono::duration<double>(std::chrono::steady_clock::now().time_since_epoch()).count();
}

// Formats with a fixed number of significant digits so that files are byte-stable.
std::string Num(double v, int digits = 10) {
  char buf[64];
  std::snprintf(buf, sizeof(buf), "%.*g", digits, v);
  return buf;
}

std::string Fixed(double v, int decimals) {
  char buf[64];
  std::snprintf(buf, sizeof(buf), "%.*f", decimals, v);
  return buf;
}

class Writer {
 public:
  explicit Writer(std::string dir) : dir_(std::move(dir)) {}
  Status Text(const std::string& rel, const std::string& text) {
    bytes_ += text.size();
    return WriteFileAtomically(dir_ + "/" + rel, text);
  }
  Status Image(const std::string& rel, const cv::Mat& image) {
    std::vector<uchar> buf;
    const std::string ext = rel.substr(rel.rfind('.'));
    try {
      if (!cv::imencode(ext, image, buf)) {
        return Status::IoError(dir_ + "/" + rel + ": image encoding failed");
      }
    } catch (const cv::Exception& e) {
      return Status::IoError(dir_ + "/" + rel + ": image encoding failed: " + e.what());
    }
    bytes_ += buf.size();
    return WriteFileAtomically(dir_ + "/" + rel, buf.data(), buf.size());
  }
  const std::string& dir() const { return dir_; }
  uint64_t bytes() const { return bytes_; }
  void AddBytes(uint64_t b) { bytes_ += b; }

 private:
  std::string dir_;
  uint64_t bytes_ = 0;
};

std::string PoseRow(const std::string& key, double time_s, const Pose& p) {
  std::ostringstream os;
  os << key << "," << Fixed(time_s, 4) << "," << Num(p.q.w()) << "," << Num(p.q.x()) << ","
     << Num(p.q.y()) << "," << Num(p.q.z()) << "," << Num(p.t.x()) << "," << Num(p.t.y()) << ","
     << Num(p.t.z()) << "\n";
  return os.str();
}

std::string GeoRow(const std::string& key, double time_s, const SceneOptions& o,
                   const Eigen::Vector3d& centre, Rng* rng) {
  const Eigen::Vector3d noisy = centre + Eigen::Vector3d(o.gps_sigma_horizontal_m * rng->Normal(),
                                                         o.gps_sigma_horizontal_m * rng->Normal(),
                                                         o.gps_sigma_vertical_m * rng->Normal());
  double lat = 0, lon = 0, alt = 0;
  WorldToGeodetic(o.geo_origin, noisy, &lat, &lon, &alt);
  return key + "," + Fixed(time_s, 4) + "," + Fixed(lat, 10) + "," + Fixed(lon, 10) + "," +
         Fixed(alt, 3) + "\n";
}

// Words of `text` separated by single spaces.
std::vector<std::string> Split(const std::string& text) {
  std::vector<std::string> words;
  std::stringstream ss(text);
  std::string w;
  while (ss >> w) words.push_back(w);
  return words;
}

// Encodes 8-bit BGR frames to an MP4 by piping them to the ffmpeg command-line tool (raw video on
// its stdin). OpenCV 4.6's writer hard-codes x264's CRF 23 and has no property to change it (its
// OPENCV_FFMPEG_WRITER_OPTIONS only selects hardware acceleration), so the simulator drives
// ffmpeg itself to record at a camera-like quality. stderr goes to `path`.log, quoted on failure.
class FfmpegPipe {
 public:
  FfmpegPipe() = default;
  FfmpegPipe(const FfmpegPipe&) = delete;
  FfmpegPipe& operator=(const FfmpegPipe&) = delete;
  ~FfmpegPipe() {
    if (pid_ > 0) (void)Close();
  }

  Status Open(const std::string& executable, const std::vector<std::string>& args,
              const std::string& path, int width, int height) {
    width_ = width;
    height_ = height;
    path_ = path;
    log_path_ = path + ".log";
    int fds[2];
    if (pipe2(fds, O_CLOEXEC) != 0)
      return Status::IoError(path + ": cannot create a pipe to ffmpeg");
    std::vector<char*> argv;
    argv.push_back(const_cast<char*>(executable.c_str()));
    for (const std::string& a : args) argv.push_back(const_cast<char*>(a.c_str()));
    argv.push_back(nullptr);
    // posix_spawn rather than fork: the renderer's threads and the terrain's memory stay put.
    posix_spawn_file_actions_t actions;
    posix_spawn_file_actions_init(&actions);
    posix_spawn_file_actions_adddup2(&actions, fds[0], 0);
    posix_spawn_file_actions_addclose(&actions, fds[0]);
    posix_spawn_file_actions_addclose(&actions, fds[1]);
    posix_spawn_file_actions_addopen(&actions, 1, log_path_.c_str(), O_WRONLY | O_CREAT | O_TRUNC,
                                     0644);
    posix_spawn_file_actions_adddup2(&actions, 1, 2);
    pid_t pid = -1;
    const int err = posix_spawn(&pid, executable.c_str(), &actions, nullptr, argv.data(), environ);
    posix_spawn_file_actions_destroy(&actions);
    close(fds[0]);
    if (err != 0) {
      close(fds[1]);
      return Status::IoError(path + ": cannot start " + executable + ": " + std::strerror(err));
    }
    fd_ = fds[1];
    pid_ = pid;
    return Status::Ok();
  }

  // Writes one frame; an error when ffmpeg has gone away (its log is quoted by Close()).
  Status Write(const cv::Mat& bgr) {
    if (fd_ < 0) return Status::IoError(path_ + ": ffmpeg pipe is closed");
    if (bgr.type() != CV_8UC3 || bgr.cols != width_ || bgr.rows != height_) {
      return Status::InvalidArgument(path_ + ": frame size or type differs from the video's");
    }
    // A dead ffmpeg must give EPIPE, not kill the process with SIGPIPE: block the signal in this
    // thread while writing and discard one that became pending.
    sigset_t pipe_set, old_set;
    sigemptyset(&pipe_set);
    sigaddset(&pipe_set, SIGPIPE);
    pthread_sigmask(SIG_BLOCK, &pipe_set, &old_set);
    bool ok = true;
    for (int r = 0; r < bgr.rows && ok; ++r) {
      const char* p = reinterpret_cast<const char*>(bgr.ptr(r));
      size_t left = static_cast<size_t>(bgr.cols) * 3;
      while (left > 0) {
        const ssize_t n = write(fd_, p, left);
        if (n < 0 && errno == EINTR) continue;
        if (n <= 0) {
          ok = false;
          break;
        }
        p += n;
        left -= static_cast<size_t>(n);
      }
    }
    sigset_t pending;
    sigpending(&pending);
    if (sigismember(&pending, SIGPIPE)) {
      const timespec zero{0, 0};
      sigtimedwait(&pipe_set, nullptr, &zero);
    }
    pthread_sigmask(SIG_SETMASK, &old_set, nullptr);
    if (!ok) {
      close(fd_);
      fd_ = -1;
      return Status::IoError(path_ + ": ffmpeg stopped reading frames" + LogTail());
    }
    return Status::Ok();
  }

  // Closes the pipe and waits for ffmpeg; an error naming its exit status and its log's tail.
  Status Close() {
    if (fd_ >= 0) close(fd_);
    fd_ = -1;
    if (pid_ <= 0) return Status::Ok();
    int status = 0;
    while (waitpid(pid_, &status, 0) < 0 && errno == EINTR) {
    }
    pid_ = -1;
    Status result = Status::Ok();
    if (!WIFEXITED(status) || WEXITSTATUS(status) != 0) {
      result = Status::IoError(path_ + ": ffmpeg failed (" +
                               (WIFEXITED(status) ? "exit " + std::to_string(WEXITSTATUS(status))
                                                  : std::string("killed by a signal")) +
                               ")" + LogTail());
    }
    std::remove(log_path_.c_str());
    return result;
  }

 private:
  std::string LogTail() const {
    auto text = ReadFileToString(log_path_);
    if (!text.ok() || text->empty()) return "";
    std::string t = *text;
    while (!t.empty() && (t.back() == '\n' || t.back() == '\r')) t.pop_back();
    if (t.size() > 300) t = "..." + t.substr(t.size() - 300);
    return ": " + t;
  }

  int fd_ = -1;
  pid_t pid_ = -1;
  int width_ = 0, height_ = 0;
  std::string path_, log_path_;
};

nlohmann::json Georef(double a, double b, double c, double d, double e, double f) {
  return nlohmann::json::array({a, b, c, d, e, f});
}

// The scene's geodetic origin as scene.json and orbital/orbital.json store it.
nlohmann::json GeoOriginJson(const GeoOrigin& g) {
  return {{"ellipsoid", {{"name", g.ellipsoid.name}, {"a", g.ellipsoid.a_m}, {"f", g.ellipsoid.f}}},
          {"lat", g.lat_deg},
          {"lon", g.lon_deg},
          {"alt", g.alt_m}};
}

}  // namespace

Status SceneOptions::Check() const {
  HELIMAP_RETURN_IF_ERROR(terrain.Check());
  HELIMAP_RETURN_IF_ERROR(aerial_camera.Check().WithContext("aerial_camera"));
  HELIMAP_RETURN_IF_ERROR(rover_camera.Check().WithContext("rover_camera"));
  HELIMAP_RETURN_IF_ERROR(survey.Check());
  HELIMAP_RETURN_IF_ERROR(rover.Check());
  HELIMAP_RETURN_IF_ERROR(aerial_sun.Check().WithContext("aerial_sun"));
  HELIMAP_RETURN_IF_ERROR(rover_sun.Check().WithContext("rover_sun"));
  HELIMAP_RETURN_IF_ERROR(orbital_sun.Check().WithContext("orbital_sun"));
  HELIMAP_RETURN_IF_ERROR(render.Check());
  if (!(video_scale > 0.05) || video_scale > 1.0) {
    return Status::InvalidArgument("scene: video_scale must be in (0.05, 1]");
  }
  if (!(aerial_exposure_jitter >= 0.0) || aerial_exposure_jitter > 0.9) {
    return Status::InvalidArgument("scene: aerial_exposure_jitter must be in [0, 0.9]");
  }
  if (video_crf < 0 || video_crf > 51) {
    return Status::InvalidArgument("scene: video_crf must be in [0, 51]");
  }
  if (!(ortho_gsd_m > 0.0) || !(orbital_gsd_m >= ortho_gsd_m)) {
    return Status::InvalidArgument("scene: need 0 < ortho_gsd_m <= orbital_gsd_m");
  }
  const double w = terrain.width_m, h = terrain.height_m;
  if ((w / ortho_gsd_m) * (h / ortho_gsd_m) > 1.2e8) {
    return Status::InvalidArgument("scene: orthophoto over 1.2e8 pixels; raise ortho_gsd_m");
  }
  if (orbital_blur_px < 0.0) return Status::InvalidArgument("scene: orbital_blur_px must be >= 0");
  if (gps_sigma_horizontal_m < 0.0 || gps_sigma_vertical_m < 0.0) {
    return Status::InvalidArgument("scene: GPS sigmas must be >= 0");
  }
  if (rover.x0_m < 0.0 || rover.y0_m < 0.0 || rover.x1_m > w || rover.y1_m > h) {
    return Status::InvalidArgument("scene: rover rectangle must lie inside the terrain");
  }
  if (geo_tag && (std::abs(geo_origin.lat_deg) > 89.0 || std::abs(geo_origin.lon_deg) > 180.0)) {
    return Status::InvalidArgument("scene: geo origin latitude must be in [-89, 89]");
  }
  return Status::Ok();
}

Expected<SceneOptions> SceneOptions::FromPreset(const std::string& preset, TerrainType type,
                                                uint64_t seed) {
  SceneOptions o;
  o.preset = preset;
  o.seed = seed;
  o.terrain.type = type;
  o.terrain.seed = Hash3(seed, 1, 0);
  o.survey.seed = Hash3(seed, 2, 0);
  o.rover.seed = Hash3(seed, 3, 0);
  o.aerial_sun = {135.0, 40.0};
  o.rover_sun = {135.0, 40.0};
  o.orbital_sun = {110.0, 30.0};
  if (preset == "small") {
    o.terrain.width_m = o.terrain.height_m = 8.0;
    o.terrain.cell_m = 0.01;
    o.aerial_camera = {512, 384, 400.0, 400.0, 256.0, 192.0, 0, 0, 0, 0};
    o.rover_camera = {512, 384, 400.0, 400.0, 256.0, 192.0, 0, 0, 0, 0};
    o.survey.x0_m = o.survey.y0_m = 2.0;
    o.survey.x1_m = o.survey.y1_m = 6.0;
    o.survey.altitude_m = 3.5;
    o.survey.forward_overlap = 0.8;
    o.survey.side_overlap = 0.7;
    // 4 frames/s (14 px of motion per 256x192 frame) leaves the keyframe selector frames to
    // choose from at 90 % overlap; at 1 frame/s every frame had to be a keyframe (~70 % overlap).
    o.survey.video_fps = 4.0;
    o.rover.steps = 30;
    o.rover.step_m = 0.15;
    o.rover.x0_m = o.rover.y0_m = 2.5;
    o.rover.x1_m = o.rover.y1_m = 5.5;
    o.ortho_gsd_m = 0.01;
    o.orbital_gsd_m = 0.08;
  } else if (preset == "yard") {
    o.terrain.width_m = o.terrain.height_m = 22.0;
    o.terrain.cell_m = 0.01;
    o.aerial_camera = {640, 480, 500.0, 500.0, 320.0, 240.0, 0, 0, 0, 0};
    o.rover_camera = {640, 480, 500.0, 500.0, 320.0, 240.0, 0, 0, 0, 0};
    o.survey.x0_m = o.survey.y0_m = 2.0;
    o.survey.x1_m = o.survey.y1_m = 20.0;
    o.survey.altitude_m = 5.0;
    o.survey.altitude_jitter_m = 0.25;
    o.survey.video_fps = 1.0;
    o.rover.steps = 200;
    o.rover.step_m = 0.2;
    o.rover.x0_m = o.rover.y0_m = 3.0;
    o.rover.x1_m = o.rover.y1_m = 19.0;
    o.ortho_gsd_m = 0.01;
    o.orbital_gsd_m = 0.1;
  } else if (preset == "large") {
    o.terrain.width_m = o.terrain.height_m = 200.0;
    o.terrain.cell_m = 0.05;
    o.terrain.relief_m = 2.0;
    o.terrain.max_rock_radius_m = 1.0;
    o.terrain.rock_density_scale = 0.1;
    o.aerial_camera = {640, 480, 500.0, 500.0, 320.0, 240.0, 0, 0, 0, 0};
    o.rover_camera = {640, 480, 500.0, 500.0, 320.0, 240.0, 0, 0, 0, 0};
    o.survey.x0_m = o.survey.y0_m = 70.0;
    o.survey.x1_m = o.survey.y1_m = 130.0;
    o.survey.altitude_m = 10.0;
    o.survey.altitude_jitter_m = 0.5;
    o.survey.speed_m_s = 2.0;
    o.survey.video_fps = 0.5;
    o.rover.steps = 300;
    o.rover.step_m = 0.25;
    o.rover.x0_m = o.rover.y0_m = 75.0;
    o.rover.x1_m = o.rover.y1_m = 125.0;
    o.ortho_gsd_m = 0.05;
    o.orbital_gsd_m = 0.25;
  } else {
    return Status::InvalidArgument("preset must be small|yard|large, got '" + preset + "'");
  }
  HELIMAP_RETURN_IF_ERROR(o.Check());
  return o;
}

Expected<Scene> BuildScene(const SceneOptions& options) {
  HELIMAP_RETURN_IF_ERROR(options.Check());
  Scene scene;
  scene.options = options;
  HELIMAP_ASSIGN_OR_RETURN(Terrain terrain, Terrain::Generate(options.terrain));
  scene.terrain = std::make_unique<Terrain>(std::move(terrain));
  scene.aerial_shadow =
      std::make_unique<ShadowMap>(ShadowMap::Compute(*scene.terrain, options.aerial_sun));
  const bool same_sun = options.rover_sun.azimuth_deg == options.aerial_sun.azimuth_deg &&
                        options.rover_sun.elevation_deg == options.aerial_sun.elevation_deg;
  scene.rover_shadow = std::make_unique<ShadowMap>(
      same_sun ? *scene.aerial_shadow : ShadowMap::Compute(*scene.terrain, options.rover_sun));
  HELIMAP_ASSIGN_OR_RETURN(scene.survey, PlanSurvey(options.survey, options.aerial_camera));
  HELIMAP_ASSIGN_OR_RETURN(scene.traverse, PlanTraverse(options.rover, *scene.terrain));
  return scene;
}

namespace {

// The survey video's encoder: ffmpeg's libx264 through a pipe when ffmpeg is there, else OpenCV's
// writer. Frames go to a temporary file that Finish() renames into place, so that a crash never
// leaves half a video.
class VideoSink {
 public:
  // Opens an encoder for `vcam`-sized frames; *opened is false (and a warning logged) when no
  // encoder at all could be opened, in which case the scene has no video.
  Status Open(const SceneOptions& o, const CameraModel& vcam, const std::string& dir,
              bool* opened) {
    const double fps = o.survey.video_fps;
    final_path_ = dir + "/aerial/video.mp4";
    tmp_path_ = dir + "/aerial/.video.tmp-" + std::to_string(getpid()) + ".mp4";
    // H.264 keeps the fine ground texture that MPEG-4 part 2 at OpenCV's default bit rate smears
    // (docs/mapbuilder.md). First choice: ffmpeg's libx264 at video_crf (one encoder thread, so
    // that the bytes do not depend on the machine's core count); without ffmpeg, OpenCV's writer:
    // H.264 at its fixed CRF 23, then MPEG-4 part 2, then Motion JPEG in an AVI.
    // libx264 needs even frame sizes (4:2:0 chroma); OpenCV's writer takes odd ones too.
    const bool even = vcam.width % 2 == 0 && vcam.height % 2 == 0;
    ffmpeg_ = even ? FindExecutable(o.video_ffmpeg) : "";
    *opened = true;
    if (!ffmpeg_.empty()) {
      const std::string x264 =
          "-preset medium -crf " + std::to_string(o.video_crf) + " -threads 1 -pix_fmt yuv420p";
      const std::string size = std::to_string(vcam.width) + "x" + std::to_string(vcam.height);
      std::vector<std::string> args =
          Split("-hide_banner -loglevel error -nostdin -y -f rawvideo -pix_fmt bgr24 -s " + size +
                " -framerate " + Num(fps) + " -i - -an -c:v libx264 " + x264 +
                " -fflags +bitexact -f mp4");
      args.push_back(tmp_path_);  // Last and on its own: a path may contain spaces.
      HELIMAP_RETURN_IF_ERROR(pipe_.Open(ffmpeg_, args, tmp_path_, vcam.width, vcam.height));
      codec_ = "h264";
      encoder_options_ = "ffmpeg libx264 " + x264;
      return Status::Ok();
    }
    if (!o.video_ffmpeg.empty()) {
      HLOG(WARNING) << (even ? o.video_ffmpeg + " not found" : std::string("odd video frame size"))
                    << ": the video is encoded by OpenCV (H.264 at x264's CRF 23)";
    }
    const cv::Size size(vcam.width, vcam.height);
    codec_ = "h264";
    encoder_options_ = "opencv avc1 (x264 crf 23)";
    writer_.open(tmp_path_, cv::VideoWriter::fourcc('a', 'v', 'c', '1'), fps, size);
    if (!writer_.isOpened()) {
      codec_ = "mpeg4";
      encoder_options_ = "opencv mp4v";
      writer_.open(tmp_path_, cv::VideoWriter::fourcc('m', 'p', '4', 'v'), fps, size);
    }
    if (!writer_.isOpened()) {
      codec_ = "mjpeg";
      encoder_options_ = "opencv MJPG";
      final_path_ = dir + "/aerial/video.avi";
      tmp_path_ = dir + "/aerial/.video.tmp-" + std::to_string(getpid()) + ".avi";
      writer_.open(tmp_path_, cv::VideoWriter::fourcc('M', 'J', 'P', 'G'), fps, size);
    }
    if (!writer_.isOpened()) {
      HLOG(WARNING) << dir
                    << "/aerial: cannot open a video writer (ffmpeg, avc1, mp4v or MJPG); no "
                       "video written";
      *opened = false;
    }
    return Status::Ok();
  }

  // Appends one frame; on an error the temporary file is removed.
  Status Write(const cv::Mat& bgr) {
    if (ffmpeg_.empty()) {
      writer_.write(bgr);
      return Status::Ok();
    }
    const Status st = pipe_.Write(bgr);
    if (!st.ok()) {
      (void)pipe_.Close();
      std::remove(tmp_path_.c_str());
    }
    return st;
  }

  // Closes the encoder and renames the video into place.
  Status Finish() {
    if (!ffmpeg_.empty()) {
      const Status st = pipe_.Close();
      if (!st.ok()) {
        std::remove(tmp_path_.c_str());
        return st;
      }
    } else {
      writer_.release();
    }
    if (std::rename(tmp_path_.c_str(), final_path_.c_str()) != 0) {
      std::remove(tmp_path_.c_str());
      return Status::IoError(final_path_ + ": cannot rename the encoded video into place");
    }
    return Status::Ok();
  }

  const std::string& final_path() const { return final_path_; }
  const std::string& codec() const { return codec_; }
  const std::string& encoder_options() const { return encoder_options_; }

 private:
  std::string ffmpeg_, final_path_, tmp_path_, codec_, encoder_options_;
  FfmpegPipe pipe_;
  cv::VideoWriter writer_;
};

// The exposure changes of a sequence's frames: `name,gain,gamma_power` (stills) or
// `frame,gain,gamma_power` (video).
std::string ExposureCsv(const SceneOptions& o, const std::vector<TimedPose>& frames,
                        AerialSequence sequence) {
  const bool video = sequence == AerialSequence::kVideo;
  std::string csv = video ? "frame,gain,gamma_power\n" : "name,gain,gamma_power\n";
  for (const TimedPose& tp : frames) {
    const ExposureChange e = FrameExposure(o, sequence, tp.index);
    csv += (video ? std::to_string(tp.index) : tp.name) + "," + Num(e.gain) + "," +
           Num(e.gamma_power) + "\n";
  }
  return csv;
}

// aerial/cameras.json, poses.csv, gps.csv and (with exposure jitter) exposure.csv.
Status WriteAerialTrajectory(const Scene& scene, Writer* out) {
  const SceneOptions& o = scene.options;
  HELIMAP_RETURN_IF_ERROR(out->Text("aerial/cameras.json", o.aerial_camera.ToJson()));
  std::string poses = "name,time_s,qw,qx,qy,qz,tx,ty,tz\n";
  std::string gps = "name,time_s,lat_deg,lon_deg,alt_m\n";
  Rng gps_rng(o.seed, 0x6E5);
  for (const TimedPose& tp : scene.survey.stills) {
    poses += PoseRow(tp.name, tp.time_s, tp.cam_from_world);
    if (o.geo_tag) gps += GeoRow(tp.name, tp.time_s, o, tp.cam_from_world.Centre(), &gps_rng);
  }
  HELIMAP_RETURN_IF_ERROR(out->Text("aerial/poses.csv", poses));
  if (o.geo_tag) HELIMAP_RETURN_IF_ERROR(out->Text("aerial/gps.csv", gps));
  if (o.aerial_exposure_jitter > 0.0) {
    HELIMAP_RETURN_IF_ERROR(out->Text(
        "aerial/exposure.csv", ExposureCsv(o, scene.survey.stills, AerialSequence::kStills)));
  }
  return Status::Ok();
}

// aerial/images/*.png.
Status WriteAerialStills(const Scene& scene, Writer* out, SceneSummary* summary) {
  Progress progress("rendering aerial stills", static_cast<long long>(scene.survey.stills.size()));
  const double t0 = NowS();
  for (const TimedPose& tp : scene.survey.stills) {
    const RenderResult r = RenderSurveyFrame(scene, tp, AerialSequence::kStills);
    HELIMAP_RETURN_IF_ERROR(out->Image("aerial/images/" + tp.name, r.image));
    progress.Increment();
  }
  summary->aerial_images = static_cast<int>(scene.survey.stills.size());
  if (summary->aerial_images > 0)
    summary->seconds_per_aerial_image = (NowS() - t0) / summary->aerial_images;
  return Status::Ok();
}

// aerial/video_poses.csv, video_telemetry.csv, video_cameras.json and the encoded video.
Status WriteSurveyVideo(const Scene& scene, const std::string& dir, Writer* out,
                        SceneSummary* summary) {
  const SceneOptions& o = scene.options;
  const CameraModel vcam = o.aerial_camera.Scaled(o.video_scale);
  std::string vposes = "frame,time_s,qw,qx,qy,qz,tx,ty,tz\n";
  std::string telemetry = "frame,time_s,lat_deg,lon_deg,alt_m\n";
  Rng tel_rng(o.seed, 0x7E1);
  for (const TimedPose& tp : scene.survey.video) {
    vposes += PoseRow(std::to_string(tp.index), tp.time_s, tp.cam_from_world);
    if (o.geo_tag) {
      telemetry +=
          GeoRow(std::to_string(tp.index), tp.time_s, o, tp.cam_from_world.Centre(), &tel_rng);
    }
  }
  HELIMAP_RETURN_IF_ERROR(out->Text("aerial/video_poses.csv", vposes));
  if (o.geo_tag) HELIMAP_RETURN_IF_ERROR(out->Text("aerial/video_telemetry.csv", telemetry));
  HELIMAP_RETURN_IF_ERROR(out->Text("aerial/video_cameras.json", vcam.ToJson()));
  if (o.aerial_exposure_jitter > 0.0) {
    HELIMAP_RETURN_IF_ERROR(out->Text("aerial/video_exposure.csv",
                                      ExposureCsv(o, scene.survey.video, AerialSequence::kVideo)));
  }
  VideoSink sink;
  bool opened = false;
  HELIMAP_RETURN_IF_ERROR(sink.Open(o, vcam, dir, &opened));
  if (!opened) return Status::Ok();
  Progress progress("rendering video frames", static_cast<long long>(scene.survey.video.size()));
  for (const TimedPose& tp : scene.survey.video) {
    HELIMAP_RETURN_IF_ERROR(sink.Write(RenderSurveyFrame(scene, tp, AerialSequence::kVideo).image));
    progress.Increment();
  }
  HELIMAP_RETURN_IF_ERROR(sink.Finish());
  const std::string& final_path = sink.final_path();
  if (FILE* f = std::fopen(final_path.c_str(), "rb")) {
    std::fseek(f, 0, SEEK_END);
    summary->video_bytes = static_cast<uint64_t>(std::max(0L, std::ftell(f)));
    out->AddBytes(summary->video_bytes);
    std::fclose(f);
  }
  const double pixels = static_cast<double>(vcam.width) * vcam.height *
                        static_cast<double>(scene.survey.video.size());
  summary->video_bits_per_pixel = pixels > 0 ? 8.0 * summary->video_bytes / pixels : 0.0;
  summary->video_frames = static_cast<int>(scene.survey.video.size());
  summary->video_path = final_path;
  summary->video_codec = sink.codec();
  summary->video_encoder_options = sink.encoder_options();
  return Status::Ok();
}

// rover/: intrinsics, mount, true poses and path, odometry, and (if asked) the frames.
Status WriteRover(const Scene& scene, Writer* out, SceneSummary* summary) {
  const SceneOptions& o = scene.options;
  HELIMAP_RETURN_IF_ERROR(out->Text("rover/cameras.json", o.rover_camera.ToJson()));
  nlohmann::json mount;
  mount["height_m"] = o.rover.camera_height_m;
  mount["pitch_down_deg"] = o.rover.pitch_down_deg;
  HELIMAP_RETURN_IF_ERROR(out->Text("rover/mount.json", mount.dump(2) + "\n"));
  std::string poses = "name,time_s,qw,qx,qy,qz,tx,ty,tz\n";
  std::string path = "step,time_s,x_m,y_m,z_m,heading_rad,slip\n";
  std::string odo = "step,time_s,dx_m,dy_m,dheading_rad\n";
  for (const RoverStep& s : scene.traverse) {
    poses += PoseRow(s.name, s.time_s, s.cam_from_world);
    path += std::to_string(s.step) + "," + Fixed(s.time_s, 4) + "," + Num(s.x_m) + "," +
            Num(s.y_m) + "," + Num(s.z_m) + "," + Num(s.heading_rad) + "," + Num(s.slip, 6) + "\n";
    odo += std::to_string(s.step) + "," + Fixed(s.time_s, 4) + "," + Num(s.odo_dx_m) + "," +
           Num(s.odo_dy_m) + "," + Num(s.odo_dheading_rad) + "\n";
  }
  HELIMAP_RETURN_IF_ERROR(out->Text("rover/poses.csv", poses));
  HELIMAP_RETURN_IF_ERROR(out->Text("rover/path.csv", path));
  HELIMAP_RETURN_IF_ERROR(out->Text("rover/odometry.csv", odo));
  if (!o.write_rover_images) return Status::Ok();
  Progress progress("rendering rover frames", static_cast<long long>(scene.traverse.size()));
  const double t0 = NowS();
  for (const RoverStep& s : scene.traverse) {
    const RenderResult r =
        RenderPerspective(*scene.terrain, *scene.rover_shadow, o.rover_camera, s.cam_from_world,
                          o.render, Hash3(o.seed, 0x20E, s.step));
    HELIMAP_RETURN_IF_ERROR(out->Image("rover/images/" + s.name, r.image));
    progress.Increment();
  }
  summary->rover_frames = static_cast<int>(scene.traverse.size());
  if (summary->rover_frames > 0)
    summary->seconds_per_rover_image = (NowS() - t0) / summary->rover_frames;
  return Status::Ok();
}

// truth/points.csv: rock tops, crater centres, markers.
Status WriteTruthPoints(const Terrain& terrain, Writer* out) {
  std::string pts = "id,kind,x_m,y_m,z_m\n";
  int id = 0;
  for (const Rock& r : terrain.rocks()) {
    pts += std::to_string(id++) + ",rock_top," + Num(r.x_m) + "," + Num(r.y_m) + "," +
           Num(r.top_z_m) + "\n";
  }
  for (const Crater& c : terrain.craters()) {
    pts += std::to_string(id++) + ",crater_centre," + Num(c.x_m) + "," + Num(c.y_m) + "," +
           Num(c.floor_z_m) + "\n";
  }
  for (const Marker& m : terrain.markers()) {
    pts += std::to_string(id++) + ",marker," + Num(m.x_m) + "," + Num(m.y_m) + "," +
           Num(terrain.HeightAt(m.x_m, m.y_m)) + "\n";
  }
  return out->Text("truth/points.csv", pts);
}

// truth/orthophoto.png + .json and truth/dem.tiff + .json.
Status WriteOrthophotoAndDem(const Scene& scene, Writer* out) {
  const SceneOptions& o = scene.options;
  const Terrain& terrain = *scene.terrain;
  const double w = terrain.width_m(), h = terrain.height_m();
  const int cols = static_cast<int>(std::lround(w / o.ortho_gsd_m));
  const int rows = static_cast<int>(std::lround(h / o.ortho_gsd_m));
  RenderOptions ro = o.render;
  const cv::Mat ortho = RenderOrthophoto(terrain, *scene.aerial_shadow, 0.0, h, o.ortho_gsd_m, cols,
                                         rows, ro, Hash3(o.seed, 0x0E7, 0));
  HELIMAP_RETURN_IF_ERROR(out->Image("truth/orthophoto.png", ortho));
  nlohmann::json oj;
  oj["gsd_m"] = o.ortho_gsd_m;
  oj["width"] = cols;
  oj["height"] = rows;
  oj["world_from_pixel"] = Georef(o.ortho_gsd_m, 0, 0, 0, -o.ortho_gsd_m, h);
  HELIMAP_RETURN_IF_ERROR(out->Text("truth/orthophoto.json", oj.dump(2) + "\n"));

  cv::Mat dem(terrain.ny(), terrain.nx(), CV_32F);
  for (int r = 0; r < terrain.ny(); ++r) {
    float* row = dem.ptr<float>(r);
    for (int i = 0; i < terrain.nx(); ++i) row[i] = terrain.VertexHeight(i, terrain.ny() - 1 - r);
  }
  HELIMAP_RETURN_IF_ERROR(out->Image("truth/dem.tiff", dem));
  nlohmann::json dj;
  const double cell = terrain.cell_m();
  dj["cell_m"] = cell;
  dj["width"] = terrain.nx();
  dj["height"] = terrain.ny();
  dj["units"] = "metres above world z = 0";
  dj["world_from_pixel"] = Georef(cell, 0, -0.5 * cell, 0, -cell, (terrain.ny() - 0.5) * cell);
  return out->Text("truth/dem.json", dj.dump(2) + "\n");
}

// orbital/orbital.png + .json: a fine nadir render under the orbital sun, area-averaged to the
// coarse GSD, blurred by the PSF, with its own noise.
Status WriteOrbital(const Scene& scene, Writer* out) {
  const SceneOptions& o = scene.options;
  const Terrain& terrain = *scene.terrain;
  const double w = terrain.width_m(), h = terrain.height_m();
  const ShadowMap orbital_shadow = ShadowMap::Compute(terrain, o.orbital_sun);
  const double fine_gsd = std::max(o.ortho_gsd_m, o.orbital_gsd_m / 4.0);
  const int ocols = std::max(1, static_cast<int>(std::lround(w / o.orbital_gsd_m)));
  const int orows = std::max(1, static_cast<int>(std::lround(h / o.orbital_gsd_m)));
  const int fcols = static_cast<int>(std::lround(ocols * o.orbital_gsd_m / fine_gsd));
  const int frows = static_cast<int>(std::lround(orows * o.orbital_gsd_m / fine_gsd));
  RenderOptions fine = o.render;
  fine.noise_sigma_dn = 0.0;
  cv::Mat fine_img = RenderOrthophoto(terrain, orbital_shadow, 0.0, h,
                                      o.orbital_gsd_m * ocols / fcols, fcols, frows, fine, 0);
  cv::Mat orbital;
  cv::resize(fine_img, orbital, cv::Size(ocols, orows), 0, 0, cv::INTER_AREA);
  if (o.orbital_blur_px > 0.0)
    cv::GaussianBlur(orbital, orbital, cv::Size(0, 0), o.orbital_blur_px);
  for (int r = 0; r < orbital.rows; ++r) {
    cv::Vec3b* row = orbital.ptr<cv::Vec3b>(r);
    for (int c = 0; c < orbital.cols; ++c) {
      for (int k = 0; k < 3; ++k) {
        Rng px(Hash3(o.seed, 0x0B1, static_cast<uint64_t>(r) * 100000 + c), k);
        const double v = row[c][k] + 2.0 * px.Normal();
        row[c][k] = static_cast<uint8_t>(std::clamp(std::lround(v), 0L, 255L));
      }
    }
  }
  HELIMAP_RETURN_IF_ERROR(out->Image("orbital/orbital.png", orbital));
  nlohmann::json bj;
  bj["gsd_m"] = o.orbital_gsd_m;
  bj["width"] = ocols;
  bj["height"] = orows;
  bj["sun"] = {{"azimuth_deg", o.orbital_sun.azimuth_deg},
               {"elevation_deg", o.orbital_sun.elevation_deg}};
  bj["world_from_pixel"] = Georef(o.orbital_gsd_m, 0, 0, 0, -o.orbital_gsd_m, h);
  // Like a GeoTIFF, the orbital image says where on the planet it is (geomatch/georef.h reads
  // it), so that a geo-registered map can be put into its frame through lat/lon.
  if (o.geo_tag) bj["geo_origin"] = GeoOriginJson(o.geo_origin);
  return out->Text("orbital/orbital.json", bj.dump(2) + "\n");
}

// The survey section of scene.json.
nlohmann::json SurveyJson(const Scene& scene) {
  const SceneOptions& o = scene.options;
  nlohmann::json j = {{"altitude_m", o.survey.altitude_m},
                      {"forward_overlap", o.survey.forward_overlap},
                      {"side_overlap", o.survey.side_overlap},
                      {"lines", scene.survey.lines},
                      {"speed_m_s", o.survey.speed_m_s},
                      {"video_fps", o.survey.video_fps},
                      {"video_scale", o.video_scale},
                      {"area_m", {o.survey.x0_m, o.survey.y0_m, o.survey.x1_m, o.survey.y1_m}}};
  // The hard-survey options only when on, so that a default scene's scene.json is unchanged.
  if (o.survey.gap_lines > 0) {
    j["gap_lines"] = {{"first", o.survey.gap_first_line}, {"count", o.survey.gap_lines}};
  }
  if (o.survey.gap_stills > 0) {
    j["gap_stills"] = {{"first", o.survey.gap_first_still}, {"count", o.survey.gap_stills}};
  }
  if (scene.survey.oblique_line >= 0) {
    j["oblique_leg"] = {{"line", scene.survey.oblique_line},
                        {"roll_deg", o.survey.oblique_roll_deg}};
  }
  if (o.survey.motion_blur_px > 0.0) {
    const size_t subframes =
        scene.survey.stills.empty() ? 0 : scene.survey.stills.front().exposure.size();
    j["motion_blur"] = {{"still_px", o.survey.motion_blur_px},
                        {"video_px", o.survey.motion_blur_px * o.video_scale},
                        {"exposure_s", scene.survey.exposure_s},
                        {"subframes", subframes}};
  }
  if (o.aerial_exposure_jitter > 0.0) {
    const double f = o.aerial_exposure_jitter;
    j["exposure_jitter"] = {{"jitter", f},
                            {"gain", {1.0 - f, 1.0 + f}},
                            {"gamma_power", {1.0 - 0.1 * f, 1.0 + 0.1 * f}}};
  }
  return j;
}

// scene.json (docs/simulator.md).
nlohmann::json SceneJson(const Scene& scene, const SceneSummary& summary) {
  const SceneOptions& o = scene.options;
  const Terrain& terrain = *scene.terrain;
  nlohmann::json j;
  j["format"] = "helimap-sim-scene";
  j["version"] = 1;
  j["seed"] = o.seed;
  j["terrain"] = TerrainTypeName(o.terrain.type);
  j["preset"] = o.preset;
  j["extent_m"] = {terrain.width_m(), terrain.height_m()};
  j["cell_m"] = terrain.cell_m();
  auto sun_json = [](const SunAngles& s) {
    return nlohmann::json{{"azimuth_deg", s.azimuth_deg}, {"elevation_deg", s.elevation_deg}};
  };
  j["sun"] = {{"aerial", sun_json(o.aerial_sun)},
              {"rover", sun_json(o.rover_sun)},
              {"orbital", sun_json(o.orbital_sun)}};
  if (o.geo_tag) {
    j["geo_origin"] = GeoOriginJson(o.geo_origin);
    j["gps_sigma_m"] = {{"horizontal", o.gps_sigma_horizontal_m},
                        {"vertical", o.gps_sigma_vertical_m}};
  } else {
    j["geo_origin"] = nullptr;
  }
  j["gsd_m"] = {{"aerial_nominal", o.survey.altitude_m / o.aerial_camera.fx},
                {"orthophoto", o.ortho_gsd_m},
                {"orbital", o.orbital_gsd_m}};
  j["survey"] = SurveyJson(scene);
  j["rover"] = {{"step_m", o.rover.step_m},
                {"camera_height_m", o.rover.camera_height_m},
                {"pitch_down_deg", o.rover.pitch_down_deg},
                {"odometry_q",
                 {{"x_m2_per_m", o.rover.q_x},
                  {"y_m2_per_m", o.rover.q_y},
                  {"heading_rad2_per_m", o.rover.q_heading}}},
                {"slip_probability", o.rover.slip_probability}};
  j["counts"] = {{"aerial_images", static_cast<int>(scene.survey.stills.size())},
                 {"video_frames", summary.video_frames},
                 {"rover_frames", static_cast<int>(scene.traverse.size())},
                 {"rocks", summary.rocks},
                 {"craters", summary.craters}};
  if (summary.video_path.empty()) {
    j["video_encoding"] = nullptr;
  } else {
    const CameraModel vcam = o.aerial_camera.Scaled(o.video_scale);
    j["video_encoding"] = {{"codec", summary.video_codec},
                           {"encoder", summary.video_encoder_options},
                           {"fps", o.survey.video_fps},
                           {"width", vcam.width},
                           {"height", vcam.height},
                           {"bytes", summary.video_bytes},
                           {"bits_per_pixel", summary.video_bits_per_pixel}};
  }
  j["video"] = summary.video_path.empty()
                   ? nlohmann::json(nullptr)
                   : nlohmann::json(summary.video_path.substr(summary.video_path.rfind("aerial/")));
  return j;
}

}  // namespace

ExposureChange FrameExposure(const SceneOptions& options, AerialSequence sequence, int index) {
  const uint64_t stream = sequence == AerialSequence::kVideo ? 0xE6 : 0xE5;
  return DrawExposureChange(options.aerial_exposure_jitter,
                            Hash3(options.seed, stream, static_cast<uint64_t>(index)));
}

RenderResult RenderSurveyFrame(const Scene& scene, const TimedPose& frame,
                               AerialSequence sequence) {
  const SceneOptions& o = scene.options;
  const bool video = sequence == AerialSequence::kVideo;
  const CameraModel camera = video ? o.aerial_camera.Scaled(o.video_scale) : o.aerial_camera;
  const RenderOptions render = FrameExposure(o, sequence, frame.index).Apply(o.render);
  const uint64_t noise_seed = Hash3(o.seed, video ? 0x71D : 0xAE, frame.index);
  if (frame.exposure.empty()) {
    return RenderPerspective(*scene.terrain, *scene.aerial_shadow, camera, frame.cam_from_world,
                             render, noise_seed);
  }
  return RenderMotionBlurred(*scene.terrain, *scene.aerial_shadow, camera, frame.exposure, render,
                             noise_seed);
}

Expected<SceneSummary> WriteScene(const SceneOptions& options, const std::string& dir) {
  const double t_start = NowS();
  HELIMAP_ASSIGN_OR_RETURN(Scene scene, BuildScene(options));
  for (const char* sub : {"", "/aerial/images", "/rover/images", "/orbital", "/truth"}) {
    HELIMAP_RETURN_IF_ERROR(CreateDirectories(dir + sub));
  }
  Writer out(dir);
  SceneSummary summary;
  summary.dir = dir;
  summary.rocks = static_cast<int>(scene.terrain->rocks().size());
  summary.craters = static_cast<int>(scene.terrain->craters().size());
  HELIMAP_RETURN_IF_ERROR(WriteAerialTrajectory(scene, &out));
  if (options.write_aerial) HELIMAP_RETURN_IF_ERROR(WriteAerialStills(scene, &out, &summary));
  if (!scene.survey.video.empty()) {
    HELIMAP_RETURN_IF_ERROR(WriteSurveyVideo(scene, dir, &out, &summary));
  }
  HELIMAP_RETURN_IF_ERROR(WriteRover(scene, &out, &summary));
  HELIMAP_RETURN_IF_ERROR(WriteTruthPoints(*scene.terrain, &out));
  if (options.write_truth_images) {
    HELIMAP_RETURN_IF_ERROR(WriteOrthophotoAndDem(scene, &out));
    HELIMAP_RETURN_IF_ERROR(WriteOrbital(scene, &out));
  }
  // scene.json last: its presence marks a complete scene.
  HELIMAP_RETURN_IF_ERROR(out.Text("scene.json", SceneJson(scene, summary).dump(2) + "\n"));
  summary.bytes_written = out.bytes();
  summary.seconds_total = NowS() - t_start;
  return summary;
}

}  // namespace sim
}  // namespace helimap
