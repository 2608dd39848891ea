#pragma once
// Scans of a recording, one at a time, whatever its layout. The layout is recognised from what
// the path is (or forced with ScanSourceOptions::format):
//  - run folder: as `tether simulate` writes it (meta.json, scans/, odometry.tum);
//  - CARMEN log (.clf, .clf.bz2): planar laser readings with the robot's odometry;
//  - KITTI odometry sequence: velodyne/NNNNNN.bin + times.txt (seconds), calib.txt's Tr as the
//    extrinsic (velodyne -> camera 0, the frame of KITTI's poses.txt), poses.txt as ground truth;
//  - scan folder: .pcd / .ply / .bin files (directly or in scans/), sorted naturally (numeric
//    runs compared as numbers), stamped by a times.txt beside them (one line per scan, seconds)
//    or by their names (1630577758.569490.pcd: seconds; 1630577758569490000.ply: nanoseconds,
//    or micro- / milliseconds by the digit count);
//  - bag: a ROS 1 .bag, a ROS 2 bag (rosbag2 folder, .db3 or .mcap; bag_reader.h) with
//    sensor_msgs/LaserScan or PointCloud2 scans, nav_msgs/Odometry (or odom -> base on /tf) as
//    wheel odometry, and the sensor's extrinsic from /tf_static (or /tf).

#include <cstdint>
#include <memory>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include "absl/status/statusor.h"
#include "common/geometry.h"
#include "common/io/trajectory_io.h"

namespace tether::io {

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

enum class SourceFormat { kAuto, kRunFolder, kCarmen, kKitti, kScanFolder, kBag };
// "auto", "run", "carmen", "kitti", "scans", "bag".
absl::StatusOr<SourceFormat> ParseSourceFormat(std::string_view name);
const char* SourceFormatName(SourceFormat format);

struct ScanSourceOptions {
  SourceFormat format = SourceFormat::kAuto;
  bool use_wheel_odometry = true;
  double max_range_m = 40.0;  // CARMEN logs: readings at or beyond this are no return
  double min_range_m = 0.05;
  // Bags: the topics and the robot's frame; empty picks them from the bag (bag_source.h).
  std::string points_topic, scan_topic, odom_topic, base_frame;
  // The sensor's pose on the robot when the recording's own is missing or wrong (any format).
  std::optional<Pose3> T_base_sensor;
  // Bags: the odometry of a scan read between the samples bracketing its stamp, or the last
  // sample before it (as CARMEN's logger attached it).
  bool odometry_latest_before_scan = false;
};

class ScanSource {
 public:
  // InvalidArgument naming the layouts that exist and what the path lacked for each.
  static absl::StatusOr<std::unique_ptr<ScanSource>> Open(const std::string& path,
                                                          const ScanSourceOptions& options);
  virtual ~ScanSource() = default;

  virtual size_t size() const = 0;
  virtual absl::StatusOr<SourceScan> Read(size_t k) const = 0;
  // The stamp of scan k without reading its points.
  virtual int64_t StampNs(size_t k) const = 0;

  SourceFormat format() const { return format_; }
  bool planar() const { return planar_; }
  const Pose3& T_base_sensor() const { return T_base_sensor_; }
  bool has_wheel_odometry() const { return has_wheel_odometry_; }
  // A trajectory name: the robot folder's, the sequence's or the log file's name.
  const std::string& name() const { return name_; }
  // The recording's own ground truth, when it has one (KITTI's poses.txt); else empty.
  const std::string& ground_truth_path() const { return ground_truth_path_; }
  // What the source found and chose, a line each (a bag's topics, frames and their origin).
  const std::vector<std::string>& notes() const { return notes_; }

 protected:
  ScanSource() = default;
  SourceFormat format_ = SourceFormat::kAuto;
  std::string name_;
  bool planar_ = false;
  bool has_wheel_odometry_ = false;
  Pose3 T_base_sensor_;
  std::string ground_truth_path_;
  std::vector<std::string> notes_;
};

// A stamp from a file name's stem: "1630577758.569490" (seconds) or a run of 10 (seconds), 13
// (ms), 16 (us) or 19 (ns) digits; nothing for any other name.
std::optional<int64_t> StampFromFileName(std::string_view stem);

}  // namespace tether::io
