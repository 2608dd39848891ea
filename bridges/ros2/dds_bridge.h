#pragma once
// tether-dds: Tether on a ROS 2 graph without ROS. Over Cyclone DDS, with ROS 2's wire
// conventions (topics "rt/<name>", types pkg::msg::dds_::Type_), it
//  - subscribes sensor_msgs/PointCloud2 and sensor_msgs/LaserScan and sends each scan to the
//    tether-frontend, with the nav_msgs/Odometry pose nearest in time when one is published;
//  - watches the backend map's poses (WatchPoses) and publishes the trajectory's keyframes as
//    nav_msgs/Path and the map-to-odom correction as geometry_msgs/TransformStamped, each
//    time they change.
// Readers are best effort (they match ROS 2's sensor-data and default publishers alike);
// writers are reliable. Scans wait in a bounded queue: when the frontend falls behind the
// oldest are dropped and counted, never the robot's publisher held up.

#include <cstdint>
#include <memory>
#include <string>

#include "absl/status/statusor.h"
#include "common/geometry.h"

namespace tether::dds {

struct DdsBridgeOptions {
  int domain = 0;
  std::string frontend;  // HOST:PORT
  std::string backend;   // HOST:PORT
  std::string map = "ros";
  std::string trajectory = "robot";
  std::string points_topic = "rt/points";
  std::string scan_topic = "rt/scan";
  std::string odom_topic = "rt/odom";
  std::string path_topic = "rt/tether/path";
  std::string map_to_odom_topic = "rt/tether/map_to_odom";
  std::string map_frame = "map";
  std::string odom_frame = "odom";
  Pose3 T_base_sensor;
  size_t queue_scans = 64;
  double odometry_match_s = 0.05;  // the odometry pose must be this close to the scan
};

struct DdsBridgeCounters {
  uint64_t scans_received = 0, scans_sent = 0, scans_dropped = 0, scans_refused = 0;
  uint64_t odometry_received = 0, paths_published = 0, transforms_published = 0;
};

class DdsBridge {
 public:
  static absl::StatusOr<std::unique_ptr<DdsBridge>> Start(const DdsBridgeOptions& options);
  ~DdsBridge();  // stops
  // Stops reading, sends the scans already received (for at most `drain_timeout_s`), then
  // stops everything. Idempotent.
  void Stop(double drain_timeout_s = 10.0);
  DdsBridge(const DdsBridge&) = delete;
  DdsBridge& operator=(const DdsBridge&) = delete;
  DdsBridgeCounters counters() const;

 private:
  struct Impl;
  explicit DdsBridge(std::unique_ptr<Impl> impl);
  std::unique_ptr<Impl> impl_;
};

// The frontend's scan id for a stamp: milliseconds since 2020-01-01 (or since the epoch for
// earlier stamps, e.g. simulated time): below 2^40 until 2054, and the same for a republished
// scan, so that a retried or replayed scan is answered, not mapped twice.
uint64_t ScanIdForStamp(int64_t stamp_ns);

}  // namespace tether::dds
