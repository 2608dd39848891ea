#include "common/io/scan_source.h"

#include <cmath>
#include <filesystem>
#include <fstream>

#include <nlohmann/json.hpp>

#include "absl/strings/str_cat.h"
#include "common/io/point_cloud_io.h"

namespace tether::cli {
namespace {

namespace fs = std::filesystem;

}  // namespace

absl::StatusOr<std::unique_ptr<ScanSource>> ScanSource::Open(const std::string& path,
                                                             const ScanSourceOptions& options) {
  std::unique_ptr<ScanSource> source(new ScanSource());
  source->options_ = options;
  if (io::IsCarmenLogPath(path)) {
    auto text = io::ReadFileMaybeCompressed(path);
    if (!text.ok()) return text.status();
    auto log = io::ReadCarmen(*text, path);
    if (!log.ok()) return log.status();
    if (log->scans.empty()) return absl::InvalidArgumentError(path + ": no laser readings");
    source->log_ = std::move(*log);
    source->planar_ = true;
    std::string name = fs::path(path).filename().string();
    name = name.substr(0, name.find('.'));
    source->name_ = name.empty() ? "log" : name;
    return source;
  }
  const fs::path run(path);
  std::ifstream meta_file(run / "meta.json");
  if (!meta_file) {
    if (fs::exists(run / "robot_0")) {
      return absl::InvalidArgumentError(
          absl::StrCat(path, " holds several robots: pass one of them, e.g. ", path, "/robot_0"));
    }
    return absl::InvalidArgumentError(
        absl::StrCat(path, "/meta.json: cannot open (is this a run folder or a CARMEN log?)"));
  }
  nlohmann::json meta;
  try {
    meta = nlohmann::json::parse(meta_file);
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
    return absl::InvalidArgumentError(absl::StrCat(path, "/meta.json: ", ex.what()));
  }
  if (options.use_wheel_odometry) {
    auto wheel = io::LoadTrajectory((run / "odometry.tum").string());
    if (!wheel.ok()) return wheel.status();
    source->wheel_ = std::move(*wheel);
  }
  auto scans = io::ListScans((run / "scans").string());
  if (!scans.ok()) return scans.status();
  if (scans->empty()) return absl::InvalidArgumentError(path + "/scans: no scans");
  source->scan_files_ = std::move(*scans);
  source->name_ = fs::absolute(run).lexically_normal().filename().string();
  if (source->name_.empty()) source->name_ = fs::absolute(run).parent_path().filename().string();
  return source;
}

size_t ScanSource::size() const { return log_ ? log_->scans.size() : scan_files_.size(); }

absl::StatusOr<SourceScan> ScanSource::Read(size_t k) const {
  SourceScan out;
  if (log_) {
    const io::LaserScan& scan = log_->scans.at(k);
    out.stamp_ns = static_cast<int64_t>(std::llround(scan.stamp_s * 1e9));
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
  auto cloud = io::ReadPointCloud(scan_files_.at(k));
  if (!cloud.ok()) return cloud.status();
  out.stamp_ns = cloud->stamp_ns;
  out.points = std::move(cloud->points);
  if (capture_time_points_ && cloud->time_offsets_s.size() == out.points.size()) {
    out.time_offsets_s = std::move(cloud->time_offsets_s);
  }
  if (k < wheel_.size()) out.T_odom_base = wheel_[k].T_world_body;
  return out;
}

}  // namespace tether::cli
