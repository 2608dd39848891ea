#pragma once
// Scans of a recorded or simulated run, one at a time, whatever the format: a run folder as
// `tether simulate` writes it (meta.json, scans/, odometry.tum) or a CARMEN log (.clf,
// .clf.bz2) whose laser readings are planar scans with the robot's odometry.

#include <cstdint>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "absl/status/statusor.h"
#include "common/geometry.h"
#include "common/io/trajectory_io.h"

namespace tether::cli {

struct LaserReading {
  double angle_min_rad = 0.0;
  double angle_increment_rad = 0.0;
  double range_min_m = 0.0;
  double range_max_m = 0.0;  // readings at or beyond are no return
  std::vector<float> ranges_m;
};

struct SourceScan {
  int64_t stamp_ns = 0;
  std::optional<LaserReading> laser;       // CARMEN logs
  std::vector<Eigen::Vector3f> points;     // sensor frame; for laser readings, the returns
  // When the points are in the sensor frame at their own capture time: seconds after stamp.
  std::vector<float> time_offsets_s;
  std::optional<Pose3> T_odom_base;
};

struct ScanSourceOptions {
  bool use_wheel_odometry = true;
  double max_range_m = 40.0;  // CARMEN logs: readings at or beyond this are no return
  double min_range_m = 0.05;
};

class ScanSource {
 public:
  static absl::StatusOr<std::unique_ptr<ScanSource>> Open(const std::string& path,
                                                          const ScanSourceOptions& options);
  size_t size() const;
  bool planar() const { return planar_; }
  const Pose3& T_base_sensor() const { return T_base_sensor_; }
  // A trajectory name: the robot folder's or the log file's name.
  const std::string& name() const { return name_; }
  absl::StatusOr<SourceScan> Read(size_t k) const;

 private:
  ScanSource() = default;
  std::string name_;
  bool planar_ = false;
  bool capture_time_points_ = false;  // meta.json: "points": "capture_time"
  Pose3 T_base_sensor_;
  ScanSourceOptions options_;
  std::optional<io::CarmenLog> log_;
  std::vector<std::string> scan_files_;
  io::Trajectory wheel_;
};

}  // namespace tether::cli
