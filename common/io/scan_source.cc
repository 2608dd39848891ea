#include "common/io/scan_source.h"

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <sstream>

#include <nlohmann/json.hpp>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_join.h"
#include "common/io/bag_reader.h"
#include "common/io/bag_source.h"
#include "common/io/point_cloud_io.h"

namespace tether::io {
namespace {

namespace fs = std::filesystem;

// The scan files directly in `folder`, sorted naturally; none when it is no folder.
std::vector<std::string> ScanFilesIn(const fs::path& folder) {
  if (!fs::is_directory(folder)) return {};
  auto files = ListScans(folder.string());
  return files.ok() ? std::move(*files) : std::vector<std::string>();
}

// One stamp in seconds per non-empty line (KITTI's times.txt and the scan folders' own).
absl::StatusOr<std::vector<int64_t>> ReadTimes(const fs::path& path) {
  std::ifstream in(path);
  if (!in) return absl::NotFoundError(absl::StrCat(path.string(), ": cannot open"));
  std::vector<int64_t> stamps;
  std::string line;
  size_t number = 0;
  while (std::getline(in, line)) {
    ++number;
    if (line.find_first_not_of(" \t\r") == std::string::npos || line[0] == '#') continue;
    std::istringstream fields(line);
    double seconds = 0.0;
    if (!(fields >> seconds) || !std::isfinite(seconds)) {
      return absl::InvalidArgumentError(
          absl::StrCat(path.string(), ":", number, ": not a stamp in seconds"));
    }
    stamps.push_back(static_cast<int64_t>(std::llround(seconds * 1e9)));
  }
  return stamps;
}

absl::StatusOr<Pose3> ReadKittiTr(const fs::path& calib) {
  std::ifstream in(calib);
  if (!in) return absl::NotFoundError(absl::StrCat(calib.string(), ": cannot open"));
  std::string line;
  while (std::getline(in, line)) {
    if (line.rfind("Tr:", 0) != 0) continue;
    std::istringstream fields(line.substr(3));
    Eigen::Matrix<double, 3, 4> m;
    for (int r = 0; r < 3; ++r) {
      for (int c = 0; c < 4; ++c) {
        if (!(fields >> m(r, c))) {
          return absl::InvalidArgumentError(absl::StrCat(calib.string(), ": Tr needs 12 numbers"));
        }
      }
    }
    // The rotation as KITTI stores it is orthonormal to ~1e-7: through a quaternion.
    return Pose3{Eigen::Quaterniond(Eigen::Matrix3d(m.leftCols<3>())).normalized(),
                 m.col(3)};
  }
  return absl::InvalidArgumentError(absl::StrCat(calib.string(), ": no Tr line"));
}

// Where a CARMEN log's laser sits on the robot. Each reading carries the laser's pose and the
// robot's odometry in one frame, so their difference is the mount (FR079's laser: 4 cm behind
// the centre), when it is the same in nearly every reading (95 %, within 1 cm and 0.5 deg):
// some logs store a corrected laser pose there instead. Else the forward offset the log's
// PARAM robot_frontlaser_offset states, else none. The benchmark relations are between robot
// poses, so the scans are registered in the robot's frame.
Pose3 LaserMount(const CarmenLog& log) {
  std::vector<Eigen::Vector3d> mounts;
  mounts.reserve(log.scans.size());
  for (const LaserScan& scan : log.scans) {
    mounts.push_back(PlanarFromPose(scan.T_odom_robot.Inverse() * scan.T_world_laser));
  }
  const auto median_of = [&](int axis) {
    std::vector<double> values;
    for (const Eigen::Vector3d& m : mounts) values.push_back(m[axis]);
    std::nth_element(values.begin(), values.begin() + values.size() / 2, values.end());
    return values[values.size() / 2];
  };
  const Eigen::Vector3d median(median_of(0), median_of(1), median_of(2));
  size_t agreeing = 0;
  for (const Eigen::Vector3d& m : mounts) {
    const bool same = (m.head<2>() - median.head<2>()).norm() <= 0.01 &&
                      std::abs(std::remainder(m.z() - median.z(), 2 * M_PI)) <= 0.5 * M_PI / 180;
    agreeing += same ? 1 : 0;
  }
  if (agreeing >= 0.95 * static_cast<double>(mounts.size())) {
    return PoseFromPlanar(median.x(), median.y(), median.z());
  }
  if (auto it = log.params.find("robot_frontlaser_offset"); it != log.params.end()) {
    char* end = nullptr;
    const double forward = std::strtod(it->second.c_str(), &end);
    if (end != it->second.c_str() && std::isfinite(forward)) return PoseFromPlanar(forward, 0.0, 0.0);
  }
  return Pose3::Identity();
}

class CarmenSource final : public ScanSource {
 public:
  static absl::StatusOr<std::unique_ptr<ScanSource>> Open(const std::string& path,
                                                          const ScanSourceOptions& options) {
    auto text = ReadFileMaybeCompressed(path);
    if (!text.ok()) return text.status();
    auto log = ReadCarmen(*text, path);
    if (!log.ok()) return log.status();
    if (log->scans.empty()) return absl::InvalidArgumentError(path + ": no laser readings");
    std::unique_ptr<CarmenSource> source(new CarmenSource(options));
    source->log_ = std::move(*log);
    source->format_ = SourceFormat::kCarmen;
    source->planar_ = true;
    source->has_wheel_odometry_ = options.use_wheel_odometry;
    source->T_base_sensor_ = LaserMount(source->log_);
    std::string name = fs::path(path).filename().string();
    name = name.substr(0, name.find('.'));
    source->name_ = name.empty() ? "log" : name;
    return source;
  }
  size_t size() const override { return log_.scans.size(); }
  int64_t StampNs(size_t k) const override {
    return static_cast<int64_t>(std::llround(log_.scans.at(k).stamp_s * 1e9));
  }
  absl::StatusOr<SourceScan> Read(size_t k) const override {
    const LaserScan& scan = log_.scans.at(k);
    SourceScan out;
    out.stamp_ns = StampNs(k);
    LaserReading laser;
    laser.angle_min_rad = scan.start_angle_rad;
    laser.angle_increment_rad = scan.angular_step_rad;
    laser.range_min_m = options_.min_range_m;
    laser.range_max_m = scan.max_range_m > 0 ? std::min(scan.max_range_m, options_.max_range_m)
                                             : options_.max_range_m;
    laser.ranges_m = scan.ranges_m;
    for (size_t i = 0; i < laser.ranges_m.size(); ++i) {
      const double r = laser.ranges_m[i];
      if (!(r >= laser.range_min_m) || r >= laser.range_max_m) continue;
      const double a = laser.angle_min_rad + static_cast<double>(i) * laser.angle_increment_rad;
      out.points.emplace_back(static_cast<float>(r * std::cos(a)),
                              static_cast<float>(r * std::sin(a)), 0.0f);
    }
    out.laser = std::move(laser);
    if (options_.use_wheel_odometry) out.T_odom_base = scan.T_odom_robot;
    return out;
  }

 private:
  explicit CarmenSource(const ScanSourceOptions& options) : options_(options) {}
  ScanSourceOptions options_;
  CarmenLog log_;
};

class RunFolderSource final : public ScanSource {
 public:
  static absl::StatusOr<std::unique_ptr<ScanSource>> Open(const fs::path& run,
                                                          const ScanSourceOptions& options) {
    std::ifstream meta_file(run / "meta.json");
    if (!meta_file) return absl::NotFoundError((run / "meta.json").string() + ": cannot open");
    std::unique_ptr<RunFolderSource> source(new RunFolderSource());
    source->format_ = SourceFormat::kRunFolder;
    try {
      const nlohmann::json meta = nlohmann::json::parse(meta_file);
      const nlohmann::json sensor = meta.value("sensor", nlohmann::json::object());
      source->planar_ = sensor.value("type", "") == "lidar_2d";
      source->capture_time_points_ = sensor.value("points", "") == "capture_time";
      const auto& e = meta.at("T_base_sensor");
      source->T_base_sensor_ =
          Pose3{Eigen::Quaterniond(e.at("qw").get<double>(), e.at("qx").get<double>(),
                                   e.at("qy").get<double>(), e.at("qz").get<double>())
                    .normalized(),
                Eigen::Vector3d(e.at("x").get<double>(), e.at("y").get<double>(),
                                e.at("z").get<double>())};
    } catch (const std::exception& ex) {
      return absl::InvalidArgumentError(absl::StrCat((run / "meta.json").string(), ": ", ex.what()));
    }
    if (options.use_wheel_odometry) {
      auto wheel = LoadTrajectory((run / "odometry.tum").string());
      if (!wheel.ok()) return wheel.status();
      source->wheel_ = std::move(*wheel);
      source->has_wheel_odometry_ = !source->wheel_.empty();
    }
    source->files_ = ScanFilesIn(run / "scans");
    if (source->files_.empty()) return absl::InvalidArgumentError((run / "scans").string() + ": no scans");
    source->name_ = fs::absolute(run).lexically_normal().filename().string();
    if (source->name_.empty()) source->name_ = fs::absolute(run).parent_path().filename().string();
    return source;
  }
  size_t size() const override { return files_.size(); }
  // The simulator writes each scan's stamp in its file.
  int64_t StampNs(size_t k) const override {
    auto cloud = ReadPointCloud(files_.at(k));
    return cloud.ok() ? cloud->stamp_ns : 0;
  }
  absl::StatusOr<SourceScan> Read(size_t k) const override {
    auto cloud = ReadPointCloud(files_.at(k));
    if (!cloud.ok()) return cloud.status();
    SourceScan out;
    out.stamp_ns = cloud->stamp_ns;
    out.points = std::move(cloud->points);
    if (capture_time_points_ && cloud->time_offsets_s.size() == out.points.size()) {
      out.time_offsets_s = std::move(cloud->time_offsets_s);
    }
    if (k < wheel_.size()) out.T_odom_base = wheel_[k].T_world_body;
    return out;
  }

 private:
  RunFolderSource() = default;
  bool capture_time_points_ = false;  // meta.json: "points": "capture_time"
  std::vector<std::string> files_;
  Trajectory wheel_;
};

// KITTI sequences and scan folders: a list of files, one stamp each, a fixed extrinsic.
class FileListSource final : public ScanSource {
 public:
  FileListSource(SourceFormat format, std::string name, std::vector<std::string> files,
                 std::vector<int64_t> stamps, const Pose3& T_base_sensor,
                 std::string ground_truth_path)
      : files_(std::move(files)), stamps_(std::move(stamps)) {
    format_ = format;
    name_ = std::move(name);
    T_base_sensor_ = T_base_sensor;
    ground_truth_path_ = std::move(ground_truth_path);
  }
  size_t size() const override { return files_.size(); }
  int64_t StampNs(size_t k) const override { return stamps_.at(k); }
  absl::StatusOr<SourceScan> Read(size_t k) const override {
    auto cloud = ReadPointCloud(files_.at(k));
    if (!cloud.ok()) return cloud.status();
    SourceScan out;
    out.stamp_ns = stamps_.at(k);
    out.points = std::move(cloud->points);
    return out;
  }

 private:
  std::vector<std::string> files_;
  std::vector<int64_t> stamps_;
};

std::string FolderName(const fs::path& folder) {
  std::string name = fs::absolute(folder).lexically_normal().filename().string();
  if (name.empty()) name = fs::absolute(folder).lexically_normal().parent_path().filename().string();
  return name.empty() ? "scans" : name;
}

absl::StatusOr<std::unique_ptr<ScanSource>> OpenKitti(const fs::path& sequence) {
  std::vector<std::string> files = ScanFilesIn(sequence / "velodyne");
  if (files.empty()) {
    return absl::InvalidArgumentError((sequence / "velodyne").string() + ": no .bin scans");
  }
  auto stamps = ReadTimes(sequence / "times.txt");
  if (!stamps.ok()) return stamps.status();
  if (stamps->size() != files.size()) {
    return absl::InvalidArgumentError(absl::StrCat((sequence / "times.txt").string(), " has ",
                                                   stamps->size(), " stamps for ", files.size(),
                                                   " scans in velodyne/"));
  }
  Pose3 T_base_sensor = Pose3::Identity();
  if (fs::exists(sequence / "calib.txt")) {
    auto tr = ReadKittiTr(sequence / "calib.txt");
    if (!tr.ok()) return tr.status();
    T_base_sensor = *tr;
  }
  const std::string truth = fs::exists(sequence / "poses.txt") ? (sequence / "poses.txt").string() : "";
  return std::make_unique<FileListSource>(SourceFormat::kKitti, FolderName(sequence), std::move(files),
                                          std::move(*stamps), T_base_sensor, truth);
}

absl::StatusOr<std::unique_ptr<ScanSource>> OpenScanFolder(const fs::path& folder) {
  // The scans directly in the folder, or in its scans/ (times.txt beside them or in the folder).
  fs::path scans_dir = folder;
  std::vector<std::string> files = ScanFilesIn(folder);
  if (files.empty()) {
    scans_dir = folder / "scans";
    files = ScanFilesIn(scans_dir);
  }
  if (files.empty()) {
    return absl::InvalidArgumentError(folder.string() + ": no .pcd, .ply or .bin scans in it or in scans/");
  }
  std::vector<int64_t> stamps;
  fs::path times;
  for (const fs::path& candidate : {scans_dir / "times.txt", folder / "times.txt"}) {
    if (fs::exists(candidate)) {
      times = candidate;
      break;
    }
  }
  if (!times.empty()) {
    auto read = ReadTimes(times);
    if (!read.ok()) return read.status();
    if (read->size() != files.size()) {
      return absl::InvalidArgumentError(absl::StrCat(times.string(), " has ", read->size(),
                                                     " stamps for ", files.size(), " scans"));
    }
    stamps = std::move(*read);
  } else {
    for (const std::string& f : files) {
      const std::optional<int64_t> stamp = StampFromFileName(fs::path(f).stem().string());
      if (!stamp) {
        return absl::InvalidArgumentError(absl::StrCat(
            folder.string(), ": no times.txt, and the scan file ", fs::path(f).filename().string(),
            " is not named by its stamp (e.g. 1630577758.569490.pcd or 1630577758569490000.pcd)"));
      }
      stamps.push_back(*stamp);
    }
  }
  return std::make_unique<FileListSource>(SourceFormat::kScanFolder, FolderName(folder), std::move(files),
                                          std::move(stamps), Pose3::Identity(), "");
}

// What `path` lacks for each layout, for the error that lists them.
std::string LayoutsMissing(const fs::path& path) {
  return absl::StrCat(
      path.string(), " matches no layout: a run folder needs meta.json and scans/; a KITTI "
      "sequence velodyne/ and times.txt; a scan folder .pcd, .ply or .bin files (in it or in "
      "scans/) with a times.txt or stamped names; a CARMEN log ends in .clf or .clf.bz2; a bag "
      "is a .bag, .db3 or .mcap file or a rosbag2 folder with metadata.yaml "
      "(--format run|kitti|scans|carmen|bag forces one)");
}

}  // namespace

absl::StatusOr<SourceFormat> ParseSourceFormat(std::string_view name) {
  if (name == "auto") return SourceFormat::kAuto;
  if (name == "run") return SourceFormat::kRunFolder;
  if (name == "carmen") return SourceFormat::kCarmen;
  if (name == "kitti") return SourceFormat::kKitti;
  if (name == "scans") return SourceFormat::kScanFolder;
  if (name == "bag") return SourceFormat::kBag;
  return absl::InvalidArgumentError("format must be auto, run, carmen, kitti, scans or bag");
}

const char* SourceFormatName(SourceFormat format) {
  switch (format) {
    case SourceFormat::kAuto: return "auto";
    case SourceFormat::kRunFolder: return "run folder";
    case SourceFormat::kCarmen: return "CARMEN log";
    case SourceFormat::kKitti: return "KITTI sequence";
    case SourceFormat::kScanFolder: return "scan folder";
    case SourceFormat::kBag: return "bag";
  }
  return "?";
}

std::optional<int64_t> StampFromFileName(std::string_view stem) {
  const size_t dot = stem.find('.');
  const std::string_view whole = stem.substr(0, dot);
  const std::string_view fraction = dot == std::string_view::npos ? std::string_view() : stem.substr(dot + 1);
  const auto digits = [](std::string_view s) {
    return !s.empty() && std::all_of(s.begin(), s.end(), [](char c) { return c >= '0' && c <= '9'; });
  };
  if (!digits(whole) || whole.size() > 19) return std::nullopt;
  if (dot != std::string_view::npos) {
    // Seconds with a fraction: at most nanoseconds after the point.
    if (!digits(fraction) || fraction.size() > 9 || whole.size() > 10) return std::nullopt;
    int64_t ns = std::stoll(std::string(whole)) * 1'000'000'000;
    std::string padded(fraction);
    padded.resize(9, '0');
    return ns + std::stoll(padded);
  }
  const int64_t value = std::stoll(std::string(whole));
  switch (whole.size()) {
    case 10: return value * 1'000'000'000;
    case 13: return value * 1'000'000;
    case 16: return value * 1'000;
    case 19: return value;
    default: return std::nullopt;
  }
}

absl::StatusOr<std::unique_ptr<ScanSource>> ScanSource::Open(const std::string& path,
                                                             const ScanSourceOptions& options) {
  const fs::path p(path);
  SourceFormat format = options.format;
  if (format == SourceFormat::kAuto) {
    if (IsCarmenLogPath(path)) {
      format = SourceFormat::kCarmen;
    } else if (BagReader::LooksLikeBag(path)) {
      format = SourceFormat::kBag;
    } else if (!fs::is_directory(p)) {
      return absl::InvalidArgumentError(
          fs::exists(p) ? LayoutsMissing(p) : absl::StrCat(path, ": no such file or folder"));
    } else if (fs::exists(p / "meta.json")) {
      format = SourceFormat::kRunFolder;
    } else if (fs::exists(p / "robot_0" / "meta.json")) {
      return absl::InvalidArgumentError(
          absl::StrCat(path, " holds several robots: pass one of them, e.g. ", path, "/robot_0"));
    } else if (fs::is_directory(p / "velodyne")) {
      format = SourceFormat::kKitti;
    } else if (!ScanFilesIn(p).empty() || !ScanFilesIn(p / "scans").empty()) {
      format = SourceFormat::kScanFolder;
    } else {
      return absl::InvalidArgumentError(LayoutsMissing(p));
    }
  }
  absl::StatusOr<std::unique_ptr<ScanSource>> source = absl::InternalError("unreachable");
  switch (format) {
    case SourceFormat::kCarmen: source = CarmenSource::Open(path, options); break;
    case SourceFormat::kRunFolder: source = RunFolderSource::Open(p, options); break;
    case SourceFormat::kKitti: source = OpenKitti(p); break;
    case SourceFormat::kScanFolder: source = OpenScanFolder(p); break;
    case SourceFormat::kBag: source = OpenBagSource(path, options); break;
    case SourceFormat::kAuto: break;
  }
  if (source.ok() && options.T_base_sensor) {
    const Pose3& given = *options.T_base_sensor;
    (*source)->notes_.push_back(absl::StrCat("sensor mount given: x ", given.translation.x(), " y ", given.translation.y(),
                                             " z ", given.translation.z(), " m (the recording's own ignored)"));
    (*source)->T_base_sensor_ = given;
  }
  return source;
}

}  // namespace tether::io
