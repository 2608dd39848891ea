#pragma once
// Between the ROS 2 messages of ros2_messages.idl (as idlc generates them for C) and Tether's
// types. Messages built here for writing borrow their buffers from the caller's storage
// (sequence _release = false): they live as long as that storage.

#include <cstdint>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "absl/status/statusor.h"
#include "bridges/ros2/ros2_messages.h"
#include "common/geometry.h"

namespace tether::dds {

int64_t StampNs(const builtin_interfaces_msg_dds__Time_& stamp);
builtin_interfaces_msg_dds__Time_ ToStamp(int64_t stamp_ns);

Pose3 FromRos(const geometry_msgs_msg_dds__Pose_& pose);
geometry_msgs_msg_dds__Pose_ ToRos(const Pose3& pose);

// The cloud's points through the conversion the bags share (io::ros::PointsFromCloudData).
absl::StatusOr<std::vector<Eigen::Vector3f>> PointsFromCloud(const sensor_msgs_msg_dds__PointCloud2_& cloud);

// A PointCloud2 of x, y, z FLOAT32 fields; `frame_id` and `data` must outlive `out`.
struct CloudStorage {
  std::string frame_id;
  std::vector<sensor_msgs_msg_dds__PointField_> fields;
  std::vector<uint8_t> data;
};
void FillCloud(const std::vector<Eigen::Vector3f>& points, int64_t stamp_ns, CloudStorage* storage,
               sensor_msgs_msg_dds__PointCloud2_* out);

}  // namespace tether::dds
