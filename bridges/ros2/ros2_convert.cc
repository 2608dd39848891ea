#include "bridges/ros2/ros2_convert.h"

#include <cmath>
#include <cstring>

#include "common/io/ros_messages.h"

namespace tether::dds {

namespace {
constexpr uint8_t kFloat32 = 7;
char kX[] = "x", kY[] = "y", kZ[] = "z";
}  // namespace

int64_t StampNs(const builtin_interfaces_msg_dds__Time_& stamp) {
  return static_cast<int64_t>(stamp.sec) * 1'000'000'000 + static_cast<int64_t>(stamp.nanosec);
}

builtin_interfaces_msg_dds__Time_ ToStamp(int64_t stamp_ns) {
  builtin_interfaces_msg_dds__Time_ t;
  int64_t sec = stamp_ns / 1'000'000'000, nsec = stamp_ns % 1'000'000'000;
  if (nsec < 0) {  // ROS time: nanosec in [0, 1e9) also before the epoch
    nsec += 1'000'000'000;
    --sec;
  }
  t.sec = static_cast<int32_t>(sec);
  t.nanosec = static_cast<uint32_t>(nsec);
  return t;
}

Pose3 FromRos(const geometry_msgs_msg_dds__Pose_& pose) {
  Pose3 p;
  p.translation = Eigen::Vector3d(pose.position.x, pose.position.y, pose.position.z);
  p.rotation = Eigen::Quaterniond(pose.orientation.w, pose.orientation.x, pose.orientation.y, pose.orientation.z);
  if (p.rotation.norm() > 0) p.rotation.normalize();
  return p;
}

geometry_msgs_msg_dds__Pose_ ToRos(const Pose3& pose) {
  geometry_msgs_msg_dds__Pose_ out;
  out.position = {pose.translation.x(), pose.translation.y(), pose.translation.z()};
  out.orientation = {pose.rotation.x(), pose.rotation.y(), pose.rotation.z(), pose.rotation.w()};
  return out;
}

absl::StatusOr<std::vector<Eigen::Vector3f>> PointsFromCloud(const sensor_msgs_msg_dds__PointCloud2_& cloud) {
  // The layout as the shared conversion reads it; the data stays in the DDS sample.
  io::ros::PointCloud2 layout;
  layout.height = cloud.height;
  layout.width = cloud.width;
  layout.is_bigendian = cloud.is_bigendian;
  layout.point_step = cloud.point_step;
  layout.row_step = cloud.row_step;
  for (uint32_t i = 0; i < cloud.fields._length; ++i) {
    const sensor_msgs_msg_dds__PointField_& f = cloud.fields._buffer[i];
    layout.fields.push_back({f.name == nullptr ? "" : f.name, f.offset, f.datatype, f.count});
  }
  return io::ros::PointsFromCloudData(layout, cloud.data._buffer, cloud.data._length);
}

void FillCloud(const std::vector<Eigen::Vector3f>& points, int64_t stamp_ns, CloudStorage* storage,
               sensor_msgs_msg_dds__PointCloud2_* out) {
  std::memset(out, 0, sizeof *out);
  out->header.stamp = ToStamp(stamp_ns);
  out->header.frame_id = storage->frame_id.data();
  storage->fields.assign(3, sensor_msgs_msg_dds__PointField_{});
  char* names[3] = {kX, kY, kZ};
  for (uint32_t i = 0; i < 3; ++i) storage->fields[i] = {names[i], 4 * i, kFloat32, 1};
  out->fields._buffer = storage->fields.data();
  out->fields._length = out->fields._maximum = 3;
  out->fields._release = false;
  storage->data.resize(points.size() * 12);
  for (size_t i = 0; i < points.size(); ++i) std::memcpy(storage->data.data() + 12 * i, points[i].data(), 12);
  out->data._buffer = storage->data.data();
  out->data._length = out->data._maximum = static_cast<uint32_t>(storage->data.size());
  out->data._release = false;
  out->height = 1;
  out->width = static_cast<uint32_t>(points.size());
  out->point_step = 12;
  out->row_step = static_cast<uint32_t>(12 * points.size());
  out->is_bigendian = false;
  out->is_dense = true;
}

}  // namespace tether::dds
