#include "common/io/trajectory_io.h"

#include <bzlib.h>
#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <cstring>
#include <fstream>

#include "tests/test_util.h"

namespace tether::io {
namespace {

using ::testing::HasSubstr;

TEST(ReadTum, ParsesPosesAndSkipsComments) {
  auto t = ReadTum("# stamp x y z qx qy qz qw\n1.5 1 2 3 0 0 0 1\n\n2.5 4 5 6 0 0 1 0\n", "t.tum");
  ASSERT_TRUE(t.ok()) << t.status();
  ASSERT_EQ(t->size(), 2u);
  EXPECT_EQ((*t)[1].stamp_s, 2.5);
  EXPECT_EQ((*t)[1].T_world_body.translation, Eigen::Vector3d(4, 5, 6));
  EXPECT_NEAR((*t)[1].T_world_body.rotation.z(), 1.0, 1e-12);
}

TEST(ReadTum, MalformedLinesNameFileAndLine) {
  auto short_line = ReadTum("1 2 3 4 5 6 7 8\n1 2 3\n", "bad.tum");
  ASSERT_FALSE(short_line.ok());
  EXPECT_THAT(std::string(short_line.status().message()), HasSubstr("bad.tum:2: a TUM line has 8"));
  auto not_number = ReadTum("1 2 3 x 5 6 7 8\n", "bad.tum");
  EXPECT_THAT(std::string(not_number.status().message()),
              HasSubstr("bad.tum:1: field 4 'x' is not a finite number"));
  EXPECT_FALSE(ReadTum("", "empty.tum").ok());
}

TEST(ReadKitti, UsesTimesFileAndChecksCounts) {
  const std::string poses = "1 0 0 1 0 1 0 2 0 0 1 3\n0 -1 0 4 1 0 0 5 0 0 1 6\n";
  auto t = ReadKitti(poses, "k.txt", "0.0\n0.1\n");
  ASSERT_TRUE(t.ok()) << t.status();
  EXPECT_EQ((*t)[1].stamp_s, 0.1);
  EXPECT_EQ((*t)[1].T_world_body.translation, Eigen::Vector3d(4, 5, 6));
  EXPECT_NEAR(PlanarFromPose((*t)[1].T_world_body)[2], M_PI / 2, 1e-12);
  EXPECT_FALSE(ReadKitti(poses, "k.txt", "0.0\n").ok());
  auto bad = ReadKitti("1 0 0 1 0 1 0 2 0 0 1\n", "k.txt");
  EXPECT_THAT(std::string(bad.status().message()), HasSubstr("k.txt:1: a KITTI line has 12"));
}

constexpr const char* kCarmen =
    "# comment\n"
    "PARAM robot_use_laser on nohost 0\n"
    "ODOM 0 0 0 0 0 0 10.0 nohost 0.0\n"
    "FLASER 3 1.0 2.0 3.0 0.5 0.0 0.1 0.4 0.0 0.1 10.05 nohost 0.05\n"
    "ROBOTLASER1 0 -1.5 3.0 1.0 30.0 0.01 0 4 1 2 3 4 0 1 2 0.3 1.1 2.1 0.2 0 0 0 0 0 11.0 nohost 1.0\n";

TEST(ReadCarmen, ParsesOdomFlaserAndRobotlaser) {
  auto log = ReadCarmen(kCarmen, "log.clf");
  ASSERT_TRUE(log.ok()) << log.status();
  ASSERT_EQ(log->odometry.size(), 1u);
  ASSERT_EQ(log->scans.size(), 2u);
  const LaserScan& f = log->scans[0];
  EXPECT_EQ(f.ranges_m.size(), 3u);
  EXPECT_EQ(f.stamp_s, 10.05);
  EXPECT_NEAR(f.start_angle_rad, -M_PI / 2, 1e-12);
  EXPECT_NEAR(f.angular_step_rad, M_PI / 2, 1e-12);
  EXPECT_NEAR(f.T_odom_robot.translation.x(), 0.4, 1e-12);
  const LaserScan& r = log->scans[1];
  EXPECT_EQ(r.ranges_m.size(), 4u);
  EXPECT_EQ(r.max_range_m, 30.0);
  EXPECT_EQ(r.start_angle_rad, -1.5);
  EXPECT_NEAR(r.T_odom_robot.translation.x(), 1.1, 1e-12);
  EXPECT_EQ(r.stamp_s, 11.0);
  EXPECT_EQ(log->params.at("robot_use_laser"), "on");
}

// FLASER lines carry no beam geometry: as CARMEN's reader, 180 beams are 1 degree apart from
// -90 degrees (the last at +89), 361 are 0.5 degrees apart over the half turn; a PARAM's field of
// view is spread evenly, centred on the heading.
TEST(ReadCarmen, FlaserBeamsFollowCarmensGeometry) {
  const auto flaser = [](int n) {
    std::string line = "FLASER " + std::to_string(n);
    for (int i = 0; i < n; ++i) line += " 1.0";
    return line + " 0 0 0 0 0 0 1.0 nohost 1.0\n";
  };
  auto log = ReadCarmen(flaser(180) + flaser(361) + flaser(7), "log.clf");
  ASSERT_TRUE(log.ok()) << log.status();
  ASSERT_EQ(log->scans.size(), 3u);
  const double degree = M_PI / 180.0;
  EXPECT_NEAR(log->scans[0].start_angle_rad, -90 * degree, 1e-12);
  EXPECT_NEAR(log->scans[0].angular_step_rad, 1 * degree, 1e-12);
  EXPECT_NEAR(log->scans[1].start_angle_rad + 360 * log->scans[1].angular_step_rad, 90 * degree, 1e-12);
  EXPECT_NEAR(log->scans[2].angular_step_rad, 30 * degree, 1e-12);
  auto narrow = ReadCarmen("PARAM laser_front_laser_fov 100 nohost 0\n" + flaser(5), "log.clf");
  ASSERT_TRUE(narrow.ok()) << narrow.status();
  EXPECT_NEAR(narrow->scans[0].start_angle_rad, -50 * degree, 1e-12);
  EXPECT_NEAR(narrow->scans[0].angular_step_rad, 25 * degree, 1e-12);
}

TEST(ReadCarmen, MalformedFlaserIsAnErrorWithItsLine) {
  auto log = ReadCarmen("ODOM 0 0 0 0 0 0 1 h 0\nFLASER 5 1 2 3\n", "log.clf");
  ASSERT_FALSE(log.ok());
  EXPECT_THAT(std::string(log.status().message()), HasSubstr("log.clf:2:"));
  EXPECT_FALSE(ReadCarmen("FLASER -3 1 2\n", "log.clf").ok());
}

// A remission count beyond any laser's (here 6.7e25, found by the CARMEN fuzzer) or below zero
// is refused with its line, like a bad reading count.
TEST(ReadCarmen, ABadRobotlaserRemissionCountIsAnErrorWithItsLine) {
  const std::string head = "ODOM 0 0 0 0 0 0 1 h 0\nROBOTLASER1 0 -1.57 3.14 0.01 81.9 0.1 0 3 1.2 0.3 0.1 ";
  const std::string tail = " 0.1 0.2 0.3 0.1 0.2 0.3 0 0 0 0 0 2.0 host 2.0\n";
  EXPECT_TRUE(ReadCarmen(head + "0" + tail, "log.clf").ok());
  for (const char* count : {"066666666666666666666666666.2", "-1", "100001"}) {
    auto log = ReadCarmen(head + count + tail, "log.clf");
    ASSERT_FALSE(log.ok()) << count;
    EXPECT_THAT(std::string(log.status().message()), HasSubstr("log.clf:2: bad ROBOTLASER1 remission count"));
  }
}

TEST(ReadFileMaybeCompressed, ReadsBzip2AndRefusesTruncatedStreams) {
  testing::TempDir dir;
  std::string compressed(4096, '\0');
  unsigned size = compressed.size();
  ASSERT_EQ(BZ2_bzBuffToBuffCompress(compressed.data(), &size, const_cast<char*>(kCarmen),
                                     std::strlen(kCarmen), 9, 0, 0),
            BZ_OK);
  compressed.resize(size);
  const std::string path = dir.path() + "/log.clf.bz2";
  std::ofstream(path, std::ios::binary) << compressed;
  auto text = ReadFileMaybeCompressed(path);
  ASSERT_TRUE(text.ok()) << text.status();
  EXPECT_EQ(*text, kCarmen);
  auto trajectory = LoadTrajectory(path);
  ASSERT_TRUE(trajectory.ok()) << trajectory.status();
  EXPECT_EQ(trajectory->size(), 2u) << "the odometry at each laser scan";

  const std::string truncated = dir.path() + "/cut.clf.bz2";
  std::ofstream(truncated, std::ios::binary) << compressed.substr(0, compressed.size() / 2);
  EXPECT_FALSE(ReadFileMaybeCompressed(truncated).ok());
}

TEST(ReadRelations, ParsesRollPitchYaw) {
  auto rel = ReadRelations("1.0 2.0 0.5 0 0 0 0 0.25\n", "r.relations");
  ASSERT_TRUE(rel.ok());
  EXPECT_NEAR(RpyFromQuaternion((*rel)[0].T_1_2.rotation)[2], 0.25, 1e-12);
  EXPECT_FALSE(ReadRelations("1.0 2.0 0.5\n", "r.relations").ok());
}

TEST(ReadTransformFile, ReadsA4x4MatrixAndRefusesOthers) {
  testing::TempDir dir;
  std::ofstream(dir.path() + "/t.txt") << "0 -1 0 1\n1 0 0 2\n0 0 1 3\n0 0 0 1\n";
  auto T = ReadTransformFile(dir.path() + "/t.txt");
  ASSERT_TRUE(T.ok()) << T.status();
  EXPECT_EQ(T->translation, Eigen::Vector3d(1, 2, 3));
  EXPECT_NEAR(PlanarFromPose(*T)[2], M_PI / 2, 1e-12);
  std::ofstream(dir.path() + "/short.txt") << "1 0 0 0\n";
  EXPECT_THAT(std::string(ReadTransformFile(dir.path() + "/short.txt").status().message()),
              HasSubstr("expected 16 numbers"));
  std::ofstream(dir.path() + "/mirror.txt") << "-1 0 0 0 0 1 0 0 0 0 1 0 0 0 0 1\n";
  EXPECT_FALSE(ReadTransformFile(dir.path() + "/mirror.txt").ok());
}

TEST(Rpy, RoundTrip) {
  const Eigen::Vector3d rpy(0.1, -0.2, 2.5);
  EXPECT_TRUE(RpyFromQuaternion(QuaternionFromRpy(rpy[0], rpy[1], rpy[2])).isApprox(rpy, 1e-12));
}

TEST(SharedData, AcesLogAndKittiTruthLoad) {
  REQUIRE_SHARED_DATA(data);
  auto aces = LoadTrajectory(data + "/laser2d/aces.clf.bz2");
  ASSERT_TRUE(aces.ok()) << aces.status();
  EXPECT_EQ(aces->size(), 7374u);
  auto kitti = LoadTrajectory(data + "/trajectories/KITTI_00_gt.txt", TrajectoryFormat::kAuto,
                              data + "/trajectories/KITTI_00_gt_times.txt");
  ASSERT_TRUE(kitti.ok()) << kitti.status();
  EXPECT_EQ(kitti->size(), 4541u);
}

}  // namespace
}  // namespace tether::io
