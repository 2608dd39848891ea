#include "bridges/ros2/ros2_convert.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <cmath>
#include <cstring>

#include "bridges/ros2/dds_bridge.h"
#include "tests/test_util.h"

namespace tether::dds {
namespace {

TEST(Ros2Convert, StampsAndPosesRoundTrip) {
  for (int64_t ns : {int64_t{0}, int64_t{1'700'000'000'123'456'789}, int64_t{-1'500'000'000}}) {
    const builtin_interfaces_msg_dds__Time_ t = ToStamp(ns);
    EXPECT_LT(t.nanosec, 1'000'000'000u);
    EXPECT_EQ(StampNs(t), ns);
  }
  const Pose3 pose = PoseFromPlanar(1.5, -2.0, 0.7);
  EXPECT_POSE_NEAR(FromRos(ToRos(pose)), pose, 1e-12, 1e-9);
}

TEST(Ros2Convert, ACloudWeWriteReadsBackWithoutItsNonFinitePoints) {
  std::vector<Eigen::Vector3f> points = {{1, 2, 3}, {4, 5, 6}, {NAN, 0, 0}, {-1, -2, -3}};
  CloudStorage storage;
  storage.frame_id = "lidar";
  sensor_msgs_msg_dds__PointCloud2_ cloud;
  FillCloud(points, 42, &storage, &cloud);
  auto read = PointsFromCloud(cloud);
  ASSERT_TRUE(read.ok()) << read.status();
  ASSERT_EQ(read->size(), 3u);
  EXPECT_EQ((*read)[2], Eigen::Vector3f(-1, -2, -3));
  EXPECT_EQ(StampNs(cloud.header.stamp), 42);
}

// An organised cloud as drivers publish it: FLOAT64 x/y/z after an intensity field, padded
// points, rows padded beyond width * point_step.
TEST(Ros2Convert, OrganisedFloat64CloudsWithPaddingAreRead) {
  char x[] = "x", y[] = "y", z[] = "z", intensity[] = "intensity";
  sensor_msgs_msg_dds__PointField_ fields[4] = {{intensity, 0, 7, 1}, {x, 8, 8, 1}, {y, 16, 8, 1}, {z, 24, 8, 1}};
  const uint32_t point_step = 40, width = 3, height = 2, row_step = width * point_step + 16;
  std::vector<uint8_t> data(row_step * height, 0);
  for (uint32_t r = 0; r < height; ++r) {
    for (uint32_t c = 0; c < width; ++c) {
      const double xyz[3] = {double(r), double(c), 0.5};
      std::memcpy(data.data() + r * row_step + c * point_step + 8, xyz, sizeof xyz);
    }
  }
  sensor_msgs_msg_dds__PointCloud2_ cloud{};
  cloud.fields = {4, 4, fields, false};
  cloud.height = height;
  cloud.width = width;
  cloud.point_step = point_step;
  cloud.row_step = row_step;
  cloud.data = {static_cast<uint32_t>(data.size()), static_cast<uint32_t>(data.size()), data.data(), false};
  auto read = PointsFromCloud(cloud);
  ASSERT_TRUE(read.ok()) << read.status();
  ASSERT_EQ(read->size(), 6u);
  EXPECT_EQ((*read)[5], Eigen::Vector3f(1, 2, 0.5));

  // What cannot be read is refused with the reason.
  cloud.data._length = 100;
  EXPECT_EQ(PointsFromCloud(cloud).status().code(), absl::StatusCode::kInvalidArgument);
  cloud.data._length = static_cast<uint32_t>(data.size());
  fields[3].datatype = 2;  // UINT8 z
  EXPECT_THAT(std::string(PointsFromCloud(cloud).status().message()), ::testing::HasSubstr("datatype 2"));
  fields[3].datatype = 8;
  cloud.fields._length = 3;  // no z
  EXPECT_THAT(std::string(PointsFromCloud(cloud).status().message()), ::testing::HasSubstr("needs x, y and z"));
  cloud.fields._length = 4;
  cloud.is_bigendian = true;
  EXPECT_EQ(PointsFromCloud(cloud).status().code(), absl::StatusCode::kInvalidArgument);
}

TEST(Ros2Convert, ScanIdsFollowStampsAndFitTheFrontendsRange) {
  const int64_t now = int64_t{1'765'000'000} * 1'000'000'000;  // late 2025
  EXPECT_LT(ScanIdForStamp(now), uint64_t{1} << 40);
  EXPECT_LT(ScanIdForStamp(now + int64_t{25} * 365 * 86400 * 1'000'000'000), uint64_t{1} << 40);
  EXPECT_EQ(ScanIdForStamp(now + 100'000'000), ScanIdForStamp(now) + 100);
  EXPECT_EQ(ScanIdForStamp(0), 1u);
  EXPECT_EQ(ScanIdForStamp(2'500'000'000), 2501u) << "simulated time counts from zero";
}

}  // namespace
}  // namespace tether::dds
