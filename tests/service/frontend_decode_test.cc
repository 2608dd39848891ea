// The frontend's wire decoding: points, laser readings, times and their errors.
#include "frontend/service/frontend_service.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>
#include <zstd.h>

#include <cmath>
#include <cstring>

namespace tether::frontend {
namespace {

using ::testing::HasSubstr;

v1::Scan Base() {
  v1::Scan scan;
  scan.set_map("m");
  scan.set_trajectory("t");
  scan.set_scan_id(4);
  scan.set_stamp_ns(123);
  return scan;
}

TEST(DecodeScan, LaserRangesBecomePlanarPointsWithinTheirLimits) {
  v1::Scan scan = Base();
  v1::LaserScan* laser = scan.mutable_laser();
  laser->set_angle_min(-static_cast<float>(M_PI / 2));
  laser->set_angle_increment(static_cast<float>(M_PI / 2));
  laser->set_range_min(0.1f);
  laser->set_range_max(10.0f);
  for (float r : {2.0f, 0.05f, 3.0f, 10.0f, NAN}) laser->add_ranges(r);
  auto decoded = DecodeScan(scan, 1000, loops::LoopClosureConfig());
  ASSERT_TRUE(decoded.ok()) << decoded.status();
  EXPECT_TRUE(decoded->planar);
  // Only 2 m at -90 deg and 3 m at +90 deg are returns (0.05 m is too close, 10 m is the
  // no-return maximum, NaN is nothing).
  ASSERT_EQ(decoded->points_sensor.size(), 2u);
  EXPECT_NEAR(decoded->points_sensor[0].y(), -2.0, 1e-6);
  EXPECT_NEAR(decoded->points_sensor[0].x(), 0.0, 1e-6);
  EXPECT_NEAR(decoded->points_sensor[1].y(), 3.0, 1e-6);
}

TEST(DecodeScan, PointsWithIntensityAndTimeAndZstd) {
  v1::Scan scan = Base();
  const float records[2][5] = {{1, 2, 3, 0.5f, 0.01f}, {NAN, 0, 0, 1, 0.02f}};
  std::string raw(reinterpret_cast<const char*>(records), sizeof records);
  std::string packed(ZSTD_compressBound(raw.size()), '\0');
  packed.resize(ZSTD_compress(packed.data(), packed.size(), raw.data(), raw.size(), 1));
  v1::PointCloud* cloud = scan.mutable_points();
  cloud->set_data(packed);
  cloud->set_point_count(2);
  cloud->set_has_intensity(true);
  cloud->set_has_time(true);
  cloud->set_compression(v1::COMPRESSION_ZSTD);
  auto decoded = DecodeScan(scan, 1000, loops::LoopClosureConfig());
  ASSERT_TRUE(decoded.ok()) << decoded.status();
  ASSERT_EQ(decoded->points_sensor.size(), 1u);  // the NaN record is dropped
  EXPECT_EQ(decoded->points_sensor[0], Eigen::Vector3d(1, 2, 3));
  ASSERT_EQ(decoded->time_offsets_s.size(), 1u);
  EXPECT_FLOAT_EQ(decoded->time_offsets_s[0], 0.01f);
  EXPECT_FALSE(decoded->planar);
}

TEST(DecodeScan, RefusalsNameTheScanAndTheProblem) {
  v1::Scan too_many = Base();
  too_many.mutable_points()->set_point_count(2000);
  auto s = DecodeScan(too_many, 1000, loops::LoopClosureConfig()).status();
  EXPECT_EQ(s.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(std::string(s.message()), HasSubstr("scan 4 of trajectory 't'"));
  EXPECT_THAT(std::string(s.message()), HasSubstr("exceed the limit"));

  v1::Scan bad_pose = Base();
  bad_pose.mutable_laser()->add_ranges(1.0f);
  bad_pose.set_has_odometry(true);
  bad_pose.mutable_t_odom_base()->set_qw(2.0);
  s = DecodeScan(bad_pose, 1000, loops::LoopClosureConfig()).status();
  EXPECT_THAT(std::string(s.message()), HasSubstr("T_odom_base"));

  v1::Scan bad_options = Base();
  bad_options.mutable_laser()->add_ranges(1.0f);
  bad_options.mutable_loop_closure()->set_min_view_overlap(1.5);
  s = DecodeScan(bad_options, 1000, loops::LoopClosureConfig()).status();
  EXPECT_THAT(std::string(s.message()), HasSubstr("min_view_overlap at most 1"));

  // Options left at zero keep the defaults; a negative overlap turns the filter off.
  v1::Scan options = Base();
  options.mutable_laser()->add_ranges(1.0f);
  options.mutable_loop_closure()->set_sample_every(2);
  options.mutable_loop_closure()->set_min_view_overlap(-1.0);
  loops::LoopClosureConfig defaults;
  defaults.max_distance_m = 7.0;
  auto decoded = DecodeScan(options, 1000, defaults);
  ASSERT_TRUE(decoded.ok()) << decoded.status();
  ASSERT_TRUE(decoded->loop_closure.has_value());
  EXPECT_EQ(decoded->loop_closure->sample_every, 2);
  EXPECT_EQ(decoded->loop_closure->max_distance_m, 7.0);
  EXPECT_EQ(decoded->loop_closure->min_view_overlap, 0.0);
  EXPECT_TRUE(decoded->loop_closure->enabled);
}

}  // namespace
}  // namespace tether::frontend
