#pragma once
// How the commands that read recordings (replay, odometry) open one: the layout by name
// ("auto" recognises it from the path), wheel odometry on or off, the laser's no-return range,
// and for bags the topics and the robot's frame. One set of flags for both commands.

#include <cmath>
#include <memory>
#include <vector>
#include <string>

#include <CLI/CLI.hpp>

#include "absl/status/statusor.h"
#include "absl/strings/str_cat.h"
#include "common/io/scan_source.h"

namespace tether::cli {

struct RecordingArgs {
  std::string path;
  std::string format = "auto";
  bool use_wheel_odometry = true;
  double max_range_m = 40.0;  // laser readings at or beyond this are no return
  std::string points_topic, scan_topic, odom_topic, base_frame;
  std::vector<double> sensor_mount;  // x y z (m) roll pitch yaw (deg); empty: the recording's
  std::string odometry_at = "interpolated";
};

// The recording positional and the flags that choose how it is read. `odometry_help` says what
// --no-wheel-odometry does in the command.
inline void AddRecordingOptions(CLI::App* cmd, RecordingArgs* args, const std::string& odometry_help) {
  cmd->add_option("source", args->path,
                  "robot folder (RUN/robot_0), CARMEN log, KITTI sequence, folder of scans, ROS 1 bag, "
                  "ROS 2 bag (folder, .db3) or MCAP file")
      ->required()
      ->check(CLI::ExistingPath);
  cmd->add_option("--format", args->format, "the source's layout (default: recognised from the path)")
      ->check(CLI::IsMember({"auto", "run", "carmen", "kitti", "scans", "bag"}));
  cmd->add_flag("!--no-wheel-odometry", args->use_wheel_odometry, odometry_help);
  cmd->add_option("--max-range", args->max_range_m, "laser scans: readings at or beyond this are no return, m")
      ->check(CLI::PositiveNumber);
  cmd->add_option("--points-topic", args->points_topic, "bags: the sensor_msgs/PointCloud2 topic to take scans from");
  cmd->add_option("--scan-topic", args->scan_topic, "bags: the sensor_msgs/LaserScan topic to take scans from");
  cmd->add_option("--odom-topic", args->odom_topic, "bags: the nav_msgs/Odometry topic of the wheel odometry");
  cmd->add_option("--base-frame", args->base_frame,
                  "bags: the robot's frame, whose poses are estimated (default: the odometry's child frame)");
  cmd->add_option("--sensor-mount", args->sensor_mount,
                  "the sensor's pose on the robot, X Y Z (m) ROLL PITCH YAW (deg), replacing the recording's own")
      ->expected(6);
  cmd->add_option("--odometry-at", args->odometry_at,
                  "bags: a scan's odometry interpolated at its stamp, or the latest sample before it")
      ->check(CLI::IsMember({"interpolated", "latest"}));
}

inline absl::StatusOr<std::unique_ptr<io::ScanSource>> OpenRecording(const RecordingArgs& args) {
  io::ScanSourceOptions options;
  options.use_wheel_odometry = args.use_wheel_odometry;
  options.max_range_m = args.max_range_m;
  options.points_topic = args.points_topic;
  options.scan_topic = args.scan_topic;
  options.odom_topic = args.odom_topic;
  options.base_frame = args.base_frame;
  options.odometry_latest_before_scan = args.odometry_at == "latest";
  if (!args.sensor_mount.empty()) {
    const std::vector<double>& m = args.sensor_mount;
    const double deg = M_PI / 180;
    options.T_base_sensor = Pose3{Eigen::Quaterniond(Eigen::AngleAxisd(m[5] * deg, Eigen::Vector3d::UnitZ()) *
                                                     Eigen::AngleAxisd(m[4] * deg, Eigen::Vector3d::UnitY()) *
                                                     Eigen::AngleAxisd(m[3] * deg, Eigen::Vector3d::UnitX())),
                                  Eigen::Vector3d(m[0], m[1], m[2])};
  }
  auto parsed = io::ParseSourceFormat(args.format);
  if (!parsed.ok()) return absl::InvalidArgumentError(absl::StrCat("--format: ", parsed.status().message()));
  options.format = *parsed;
  return io::ScanSource::Open(args.path, options);
}

}  // namespace tether::cli
