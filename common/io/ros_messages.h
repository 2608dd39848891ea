#pragma once
// The ROS messages a recording's scans, odometry and extrinsics come in, as plain structs that
// every way in shares: ROS 1 bags (decoded by ROS 1's message libraries), ROS 2 bags and MCAP
// files (CDR, decoded in cdr.cc) and the live DDS bridge. The conversions to Tether's scans live
// here once.

#include <cstdint>
#include <map>
#include <optional>
#include <string>
#include <variant>
#include <vector>

#include <Eigen/Core>

#include "absl/status/statusor.h"
#include "common/geometry.h"
#include "common/io/scan_source.h"

namespace tether::io::ros {

struct Header {
  int64_t stamp_ns = 0;
  std::string frame_id;
};

// sensor_msgs/LaserScan (the fields a scan needs).
struct LaserScan {
  Header header;
  float angle_min = 0, angle_max = 0, angle_increment = 0, time_increment = 0, scan_time = 0;
  float range_min = 0, range_max = 0;
  std::vector<float> ranges;
};

// sensor_msgs/PointField and PointCloud2, the data as the message holds it.
struct PointField {
  std::string name;
  uint32_t offset = 0;
  uint8_t datatype = 0;  // 1 INT8 .. 6 UINT32, 7 FLOAT32, 8 FLOAT64
  uint32_t count = 1;
};
struct PointCloud2 {
  Header header;
  uint32_t height = 0, width = 0;
  std::vector<PointField> fields;
  bool is_bigendian = false;
  uint32_t point_step = 0, row_step = 0;
  std::vector<uint8_t> data;
};

// nav_msgs/Odometry: the pose of child_frame_id in header.frame_id.
struct Odometry {
  Header header;
  std::string child_frame_id;
  Pose3 pose;
};

// geometry_msgs/TransformStamped: child_frame_id in header.frame_id.
struct Transform {
  Header header;
  std::string child_frame_id;
  Pose3 transform;
};
// tf2_msgs/TFMessage.
struct TfMessage {
  std::vector<Transform> transforms;
};

using Message = std::variant<LaserScan, PointCloud2, Odometry, TfMessage>;

// The message types a recording may hold that Tether reads, by their ROS 1 names.
inline constexpr const char* kLaserScanType = "sensor_msgs/LaserScan";
inline constexpr const char* kPointCloud2Type = "sensor_msgs/PointCloud2";
inline constexpr const char* kOdometryType = "nav_msgs/Odometry";
inline constexpr const char* kTfMessageType = "tf2_msgs/TFMessage";
// "sensor_msgs/msg/LaserScan" (ROS 2) -> "sensor_msgs/LaserScan"; others unchanged.
std::string Ros1TypeName(const std::string& type);
bool IsReadableType(const std::string& type);  // one of the four above

// The finite x, y, z of every point of an organised or unorganised cloud with FLOAT32 or
// FLOAT64 x/y/z fields (any other fields are skipped). InvalidArgument for layouts it cannot
// read: big-endian data, missing fields, data shorter than the header claims.
absl::StatusOr<std::vector<Eigen::Vector3f>> PointsFromCloud(const PointCloud2& cloud);
// Points with their capture times where the cloud has a per-point time field: "t" (Ouster,
// uint32 ns after the stamp), "offset_time" (Livox, uint32 ns), "time" (Velodyne, float32 s
// relative to the stamp), "timestamp" (Hesai, RoboSense: float64 absolute s); as seconds
// after the header stamp, one per point, or none.
struct TimedPoints {
  std::vector<Eigen::Vector3f> points;
  std::vector<float> time_offsets_s;
};
absl::StatusOr<TimedPoints> TimedPointsFromCloud(const PointCloud2& cloud);
// The same for a cloud whose data lives elsewhere (the DDS bridge's messages).
absl::StatusOr<std::vector<Eigen::Vector3f>> PointsFromCloudData(const PointCloud2& layout,
                                                                 const uint8_t* data, size_t size);

// The reading and its returns in the sensor frame: ranges within [max(range_min,
// min_range_m), min(range_max, max_range_m)) count, the rest are no return.
LaserReading ReadingFromLaserScan(const LaserScan& scan, double min_range_m, double max_range_m);
std::vector<Eigen::Vector3f> ReturnsOf(const LaserReading& reading);

// The frames of /tf_static and /tf: fixed transforms, and moving ones as time series.
class TransformTree {
 public:
  void Add(const Transform& t, bool is_static);
  bool HasFrame(const std::string& frame) const;
  // The pose of `child` in `parent` at `stamp_ns`, chaining transforms either way through the
  // tree; moving links are taken at their sample nearest the stamp. Nothing when no chain
  // joins them; `through_moving` (optional) tells whether the chain used a moving link.
  std::optional<Pose3> Lookup(const std::string& parent, const std::string& child, int64_t stamp_ns,
                              bool* through_moving = nullptr) const;
  // The samples of the moving link parent -> child, by stamp (for odometry from /tf).
  const std::map<int64_t, Pose3>* MovingLink(const std::string& parent, const std::string& child) const;
  std::vector<std::string> Frames() const;

 private:
  struct Link {
    std::string parent, child;
    bool is_static = true;
    std::map<int64_t, Pose3> samples;  // static links: one
  };
  std::vector<Link> links_;
  std::map<std::string, std::vector<size_t>> links_of_frame_;
};

// Poses by stamp, read between the bracketing samples (linear in translation, slerp in
// rotation); a stamp outside the samples takes the nearest one when it lies within
// `max_extrapolation_ns`, else nothing.
std::optional<Pose3> InterpolatePose(const std::map<int64_t, Pose3>& samples, int64_t stamp_ns,
                                     int64_t max_extrapolation_ns);
// The last sample at or before `stamp_ns` (what a driver that attaches the latest odometry to
// each reading records); before the first sample or after the last, the nearest one when it
// lies within `max_age_ns`, else nothing.
std::optional<Pose3> LatestPose(const std::map<int64_t, Pose3>& samples, int64_t stamp_ns, int64_t max_age_ns);

}  // namespace tether::io::ros
