// Bags as scan sources: ROS 1 bags (through rosbag_storage), rosbag2 sqlite3 folders and MCAP
// files, written here in every compression, and the real bags in ../shared/data written by ROS
// tools: their counts against the bags' own indexes, every message decoded, the Freiburg logs'
// bags against the same logs in CARMEN form.

#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <map>
#include <sstream>

#include "absl/strings/str_format.h"

#include <nav_msgs/Odometry.h>
#include <rosbag/bag.h>
#include <sensor_msgs/LaserScan.h>
#include <sensor_msgs/PointCloud2.h>
#include <tf2_msgs/TFMessage.h>

#include "common/io/bag_reader.h"
#include "common/io/cdr.h"
#include "common/io/point_cloud_io.h"
#include "common/io/scan_source.h"
#include "frontend/odometry/keyframe_odometry.h"
#include "tests/test_util.h"
#include "tests/unit/bag_writers.h"

namespace tether::io {
namespace {

namespace fs = std::filesystem;
using tether::testing::TempDir;

// The recording every written bag holds: a planar laser 20 cm ahead of and 10 cm above the
// base, ten scans at 10 Hz, wheel odometry at 10 Hz half a period off the scans (so each scan's
// odometry is interpolated), the robot driving at 0.5 m/s while turning at 0.1 rad/s.
constexpr int kScans = 10;
constexpr int64_t kFirstScanNs = 1'000'000'000'000;  // 1000 s
constexpr int64_t kPeriodNs = 100'000'000;
const Pose3 kBaseLaser{Eigen::Quaterniond(Eigen::AngleAxisd(0.3, Eigen::Vector3d::UnitZ())), Eigen::Vector3d(0.2, 0.0, 0.1)};

int64_t ScanStamp(int k) { return kFirstScanNs + k * kPeriodNs; }
int64_t OdometryStamp(int k) { return kFirstScanNs - kPeriodNs / 2 + k * kPeriodNs; }  // k = 0 .. kScans
Pose3 TruthOdomBase(int64_t stamp_ns) {
  const double t = (stamp_ns - kFirstScanNs) * 1e-9;
  return PoseFromPlanar(0.5 * t, 0.0, 0.1 * t);
}
ros::LaserScan Scan(int k) {
  ros::LaserScan s;
  s.header = {ScanStamp(k), "laser"};
  s.angle_min = static_cast<float>(-M_PI / 2);
  s.angle_increment = static_cast<float>(M_PI / 180);
  s.angle_max = s.angle_min + 180 * s.angle_increment;
  s.range_min = 0.1f;
  s.range_max = 30.0f;
  for (int i = 0; i <= 180; ++i) s.ranges.push_back(i % 37 == 0 ? 0.0f : 2.0f + 0.01f * i + 0.001f * k);
  return s;
}
ros::Odometry Odometry(int k) {
  ros::Odometry o;
  o.header = {OdometryStamp(k), "odom"};
  o.child_frame_id = "base_link";
  o.pose = TruthOdomBase(OdometryStamp(k));
  return o;
}
ros::Transform StaticMount() { return {{0, "base_link"}, "laser", kBaseLaser}; }

// The recording as ROS 2 messages, in log order.
std::vector<tether::testing::WrittenMessage> Ros2Messages() {
  std::vector<tether::testing::WrittenMessage> m;
  m.push_back({"/tf_static", "tf2_msgs/msg/TFMessage", kFirstScanNs - kPeriodNs, tether::testing::CdrTf({StaticMount()})});
  for (int k = 0; k <= kScans; ++k) {
    if (k < kScans) m.push_back({"/scan", "sensor_msgs/msg/LaserScan", ScanStamp(k), tether::testing::CdrLaserScan(Scan(k))});
    ros::Odometry o = Odometry(k);
    m.push_back({"/odom", "nav_msgs/msg/Odometry", OdometryStamp(k) + 1000, tether::testing::CdrOdometry(o)});
    m.push_back({"/tf", "tf2_msgs/msg/TFMessage", OdometryStamp(k) + 1000,
                 tether::testing::CdrTf({{o.header, "base_link", o.pose}})});
  }
  return m;
}

::ros::Time RosTime(int64_t ns) { return ::ros::Time(static_cast<uint32_t>(ns / 1'000'000'000), static_cast<uint32_t>(ns % 1'000'000'000)); }

void WriteRos1Bag(const std::string& path, rosbag::compression::CompressionType compression) {
  rosbag::Bag bag(path, rosbag::bagmode::Write);
  bag.setCompression(compression);
  const auto transform = [](const ros::Transform& t) {
    geometry_msgs::TransformStamped x;
    x.header.stamp = RosTime(t.header.stamp_ns);
    x.header.frame_id = t.header.frame_id;
    x.child_frame_id = t.child_frame_id;
    x.transform.translation.x = t.transform.translation.x();
    x.transform.translation.y = t.transform.translation.y();
    x.transform.translation.z = t.transform.translation.z();
    x.transform.rotation.x = t.transform.rotation.x();
    x.transform.rotation.y = t.transform.rotation.y();
    x.transform.rotation.z = t.transform.rotation.z();
    x.transform.rotation.w = t.transform.rotation.w();
    return x;
  };
  tf2_msgs::TFMessage mount;
  mount.transforms.push_back(transform(StaticMount()));
  bag.write("/tf_static", RosTime(kFirstScanNs - kPeriodNs), mount);
  for (int k = 0; k <= kScans; ++k) {
    if (k < kScans) {
      const ros::LaserScan s = Scan(k);
      sensor_msgs::LaserScan m;
      m.header.stamp = RosTime(s.header.stamp_ns);
      m.header.frame_id = s.header.frame_id;
      m.angle_min = s.angle_min;
      m.angle_max = s.angle_max;
      m.angle_increment = s.angle_increment;
      m.range_min = s.range_min;
      m.range_max = s.range_max;
      m.ranges = s.ranges;
      bag.write("/scan", RosTime(s.header.stamp_ns), m);
    }
    const ros::Odometry o = Odometry(k);
    nav_msgs::Odometry m;
    m.header.stamp = RosTime(o.header.stamp_ns);
    m.header.frame_id = o.header.frame_id;
    m.child_frame_id = o.child_frame_id;
    m.pose.pose.position.x = o.pose.translation.x();
    m.pose.pose.position.y = o.pose.translation.y();
    m.pose.pose.orientation.z = o.pose.rotation.z();
    m.pose.pose.orientation.w = o.pose.rotation.w();
    bag.write("/odom", RosTime(o.header.stamp_ns + 1000), m);
    tf2_msgs::TFMessage tf;
    tf.transforms.push_back(transform({o.header, "base_link", o.pose}));
    bag.write("/tf", RosTime(o.header.stamp_ns + 1000), tf);
  }
  bag.close();
}

// Each way of writing the recording, by name; returns the path to open.
std::string WriteRecording(const std::string& kind, const fs::path& dir) {
  if (kind == "ros1-none" || kind == "ros1-bz2" || kind == "ros1-lz4") {
    const std::string path = (dir / "run.bag").string();
    WriteRos1Bag(path, kind == "ros1-bz2"   ? rosbag::compression::BZ2
                       : kind == "ros1-lz4" ? rosbag::compression::LZ4
                                            : rosbag::compression::Uncompressed);
    return path;
  }
  if (kind == "sqlite3") {
    tether::testing::WriteRosbag2Sqlite((dir / "run").string(), Ros2Messages());
    return (dir / "run").string();
  }
  const std::string compression = kind == "mcap-zstd" ? "zstd" : kind == "mcap-lz4" ? "lz4" : "";
  const std::string path = (dir / "run.mcap").string();
  tether::testing::McapWriter::Write(path, Ros2Messages(), compression, 7);
  return path;
}

class WrittenBag : public ::testing::TestWithParam<std::string> {};

TEST_P(WrittenBag, ReadsScansOdometryAndExtrinsicAsWritten) {
  TempDir dir;
  const std::string path = WriteRecording(GetParam(), dir.path());
  auto source = ScanSource::Open(path, {});
  ASSERT_TRUE(source.ok()) << source.status();
  EXPECT_EQ((*source)->format(), SourceFormat::kBag);
  ASSERT_EQ((*source)->size(), static_cast<size_t>(kScans));
  EXPECT_TRUE((*source)->planar());
  EXPECT_TRUE((*source)->has_wheel_odometry());
  EXPECT_POSE_NEAR((*source)->T_base_sensor(), kBaseLaser, 1e-9, 1e-7);
  for (int k = 0; k < kScans; ++k) {
    EXPECT_EQ((*source)->StampNs(k), ScanStamp(k));
    auto scan = (*source)->Read(k);
    ASSERT_TRUE(scan.ok()) << scan.status();
    EXPECT_EQ(scan->stamp_ns, ScanStamp(k));
    ASSERT_TRUE(scan->laser.has_value());
    EXPECT_EQ(scan->laser->ranges_m, Scan(k).ranges);
    EXPECT_FLOAT_EQ(static_cast<float>(scan->laser->range_min_m), 0.1f);
    EXPECT_EQ(scan->points.size(), 181u - 5u);  // every 37th reading is no return
    // Odometry between the samples half a period either side: linear motion, read exactly.
    ASSERT_TRUE(scan->T_odom_base.has_value());
    EXPECT_POSE_NEAR(*scan->T_odom_base, TruthOdomBase(ScanStamp(k)), 1e-9, 1e-5);
  }
}

INSTANTIATE_TEST_SUITE_P(EveryContainer, WrittenBag,
                         ::testing::Values("ros1-none", "ros1-bz2", "ros1-lz4", "sqlite3", "mcap-none", "mcap-zstd",
                                           "mcap-lz4"),
                         [](const ::testing::TestParamInfo<std::string>& param) {
                           std::string name = param.param;
                           std::replace(name.begin(), name.end(), '-', '_');
                           return name;
                         });

TEST(BagSource, OdometryCanBeTheLatestSampleBeforeEachScan) {
  TempDir dir;
  const std::string path = WriteRecording("mcap-zstd", dir.path());
  ScanSourceOptions options;
  options.odometry_latest_before_scan = true;
  auto source = ScanSource::Open(path, options);
  ASSERT_TRUE(source.ok()) << source.status();
  for (int k = 0; k < kScans; ++k) {
    auto scan = (*source)->Read(k);
    ASSERT_TRUE(scan.ok() && scan->T_odom_base.has_value());
    EXPECT_POSE_NEAR(*scan->T_odom_base, TruthOdomBase(OdometryStamp(k)), 1e-9, 1e-5) << "scan " << k;
  }
}

TEST(RosMessages, OdometryAtAScanWithinTheSamplesSpanHoweverSparse) {
  // Samples 0.3 s apart, beyond the 0.1 s hold: inside their span a scan always has odometry.
  const std::map<int64_t, Pose3> samples = {{0, PoseFromPlanar(0, 0, 0)}, {300'000'000, PoseFromPlanar(3, 0, 0)}};
  const int64_t hold = 100'000'000;
  auto latest = ros::LatestPose(samples, 250'000'000, hold);
  ASSERT_TRUE(latest.has_value());
  EXPECT_DOUBLE_EQ(latest->translation.x(), 0.0);
  auto interpolated = ros::InterpolatePose(samples, 250'000'000, hold);
  ASSERT_TRUE(interpolated.has_value());
  EXPECT_NEAR(interpolated->translation.x(), 2.5, 1e-12);
  // Outside the span only within the hold, for both.
  EXPECT_TRUE(ros::LatestPose(samples, 350'000'000, hold).has_value());
  EXPECT_FALSE(ros::LatestPose(samples, 450'000'000, hold).has_value());
  EXPECT_TRUE(ros::LatestPose(samples, -50'000'000, hold).has_value());
  EXPECT_FALSE(ros::InterpolatePose(samples, -150'000'000, hold).has_value());
}

TEST(BagSource, WithoutAnOdometryTopicTheMovingTfLinkIsTheOdometry) {
  TempDir dir;
  std::vector<tether::testing::WrittenMessage> messages;
  for (const auto& m : Ros2Messages()) {
    if (m.topic != "/odom") messages.push_back(m);
  }
  tether::testing::McapWriter::Write((fs::path(dir.path()) / "tf_only.mcap").string(), messages, "zstd", 100);
  auto source = ScanSource::Open((fs::path(dir.path()) / "tf_only.mcap").string(), {});
  ASSERT_TRUE(source.ok()) << source.status();
  ASSERT_TRUE((*source)->has_wheel_odometry());
  auto scan = (*source)->Read(3);
  ASSERT_TRUE(scan.ok() && scan->T_odom_base.has_value());
  EXPECT_POSE_NEAR(*scan->T_odom_base, TruthOdomBase(ScanStamp(3)), 1e-9, 1e-5);
}

TEST(BagSource, PointCloudsAreTakenWithTheirExtraFieldsSkipped) {
  TempDir dir;
  std::vector<tether::testing::WrittenMessage> messages;
  for (int k = 0; k < 3; ++k) {
    std::vector<Eigen::Vector3f> points;
    for (int i = 0; i < 50; ++i) points.emplace_back(0.1f * i, 1.0f + k, 0.02f * i);
    messages.push_back({"/velodyne_points", "sensor_msgs/msg/PointCloud2", ScanStamp(k),
                        tether::testing::CdrPointCloud({ScanStamp(k), "velodyne"}, points)});
  }
  const std::string path = (fs::path(dir.path()) / "cloud.mcap").string();
  tether::testing::McapWriter::Write(path, messages, "lz4", 2);
  auto source = ScanSource::Open(path, {});
  ASSERT_TRUE(source.ok()) << source.status();
  EXPECT_FALSE((*source)->planar());
  EXPECT_FALSE((*source)->has_wheel_odometry());
  auto scan = (*source)->Read(2);
  ASSERT_TRUE(scan.ok()) << scan.status();
  ASSERT_EQ(scan->points.size(), 50u);
  EXPECT_FLOAT_EQ(scan->points[49].x(), 4.9f);
  EXPECT_FLOAT_EQ(scan->points[49].y(), 3.0f);
  EXPECT_FLOAT_EQ(scan->points[49].z(), 0.98f);
}

// Per-point capture times in the drivers' conventions become seconds after the stamp, the
// frontend's deskew input; times before the stamp leave the points as measured.
TEST(BagSource, PointCloudTimeFieldsBecomeTimeOffsets) {
  struct Case {
    const char* field;
    uint8_t datatype;
    double scale;     // the field's unit per second
    bool absolute;
    double first_s;   // the first point's time after the stamp
    bool kept;
  };
  const Case cases[] = {{"t", 6, 1e9, false, 0.0, true},            // Ouster
                        {"offset_time", 6, 1e9, false, 0.0, true},  // Livox
                        {"time", 7, 1.0, false, 0.0, true},         // Velodyne
                        {"timestamp", 8, 1.0, true, 0.0, true},     // Hesai, RoboSense
                        {"time", 7, 1.0, false, -0.1, true},        // stamped at the scan's end
                        {"time", 7, 1.0, false, 2.0, false}};       // not this scan's times
  for (const Case& c : cases) {
    TempDir dir;
    std::vector<Eigen::Vector3f> points;
    std::vector<double> times;
    for (int i = 0; i < 50; ++i) {
      points.emplace_back(1.0f + 0.1f * i, 2.0f, 0.5f);
      const double t = c.first_s + 0.002 * i;  // a 0.1 s sweep
      times.push_back(c.absolute ? ScanStamp(0) * 1e-9 + t : t * c.scale);
    }
    const std::string path = (fs::path(dir.path()) / "timed.mcap").string();
    tether::testing::McapWriter::Write(
        path, {{"/points", "sensor_msgs/msg/PointCloud2", ScanStamp(0),
                tether::testing::CdrTimedPointCloud({ScanStamp(0), "lidar"}, points, c.field, c.datatype, times)}},
        "", 10);
    auto source = ScanSource::Open(path, {});
    ASSERT_TRUE(source.ok()) << source.status();
    auto scan = (*source)->Read(0);
    ASSERT_TRUE(scan.ok()) << scan.status();
    ASSERT_EQ(scan->points.size(), 50u);
    if (!c.kept) {
      EXPECT_TRUE(scan->time_offsets_s.empty()) << c.field;
      continue;
    }
    ASSERT_EQ(scan->time_offsets_s.size(), 50u) << c.field;
    for (int i = 0; i < 50; ++i) {
      EXPECT_NEAR(scan->time_offsets_s[i], c.first_s + 0.002 * i, 1e-6) << c.field << " point " << i;
    }
  }
}

TEST(BagSource, ErrorsNameWhatTheBagHas) {
  TempDir dir;
  const std::string path = WriteRecording("mcap-zstd", dir.path());
  ScanSourceOptions options;
  options.points_topic = "/velodyne_points";
  auto missing = ScanSource::Open(path, options);
  ASSERT_FALSE(missing.ok());
  EXPECT_EQ(missing.status().code(), absl::StatusCode::kNotFound);
  EXPECT_NE(missing.status().message().find("/scan (sensor_msgs/msg/LaserScan, 10)"), std::string::npos)
      << missing.status();
  options = {};
  options.points_topic = "/scan";
  auto wrong_type = ScanSource::Open(path, options);
  ASSERT_FALSE(wrong_type.ok());
  EXPECT_NE(wrong_type.status().message().find("not sensor_msgs/PointCloud2"), std::string::npos) << wrong_type.status();
  options = {};
  options.base_frame = "chassis";
  auto frame = ScanSource::Open(path, options);
  ASSERT_FALSE(frame.ok());
  EXPECT_NE(frame.status().message().find("base_link"), std::string::npos) << frame.status();
}

TEST(BagSource, TwoScanTopicsOfEqualCountsAreAChoiceForTheUser) {
  TempDir dir;
  std::vector<tether::testing::WrittenMessage> messages;
  for (int k = 0; k < 3; ++k) {
    for (const char* topic : {"/front/scan", "/rear/scan"}) {
      messages.push_back({topic, "sensor_msgs/msg/LaserScan", ScanStamp(k), tether::testing::CdrLaserScan(Scan(k))});
    }
  }
  const std::string path = (fs::path(dir.path()) / "two.mcap").string();
  tether::testing::McapWriter::Write(path, messages, "", 100);
  auto ambiguous = ScanSource::Open(path, {});
  ASSERT_FALSE(ambiguous.ok());
  EXPECT_NE(ambiguous.status().message().find("--scan-topic"), std::string::npos) << ambiguous.status();
  ScanSourceOptions options;
  options.scan_topic = "/rear/scan";
  auto chosen = ScanSource::Open(path, options);
  ASSERT_TRUE(chosen.ok()) << chosen.status();
  EXPECT_EQ((*chosen)->size(), 3u);
}

TEST(BagReader, DamagedFilesAreRefusedNotMisread) {
  TempDir dir;
  const std::string path = WriteRecording("mcap-zstd", dir.path());
  std::ifstream in(path, std::ios::binary);
  std::string bytes((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  // Cut anywhere in the data section: an error, never a crash or a partial bag taken as whole.
  for (size_t cut : {size_t{20}, bytes.size() / 3, bytes.size() / 2}) {
    const std::string cut_path = (fs::path(dir.path()) / ("cut" + std::to_string(cut) + ".mcap")).string();
    std::ofstream(cut_path, std::ios::binary) << bytes.substr(0, cut);
    auto opened = BagReader::Open(cut_path);
    EXPECT_FALSE(opened.ok()) << "cut at " << cut;
  }
  // A CDR message cut at every length decodes to DataLoss, never past its end.
  const std::vector<uint8_t> odometry = tether::testing::CdrOdometry(Odometry(0));
  for (size_t n = 0; n < odometry.size(); ++n) {
    auto decoded = ros::DecodeCdr("nav_msgs/msg/Odometry", odometry.data(), n);
    ASSERT_FALSE(decoded.ok()) << n;
    EXPECT_EQ(decoded.status().code(), absl::StatusCode::kDataLoss);
  }
  EXPECT_TRUE(ros::DecodeCdr("nav_msgs/msg/Odometry", odometry.data(), odometry.size()).ok());
}

// --- Real bags written by ROS tools ------------------------------------------------------

// Every message of `topic` read and decoded; how many.
size_t DecodeAll(const BagReader& bag, const std::string& topic) {
  const BagTopic* t = bag.FindTopic(topic);
  if (t == nullptr) return 0;
  auto refs = bag.List(topic);
  if (!refs.ok()) return 0;
  size_t decoded = 0;
  for (const BagMessageRef& ref : *refs) {
    auto m = bag.Read(*t, ref);
    EXPECT_TRUE(m.ok()) << topic << ": " << m.status();
    decoded += m.ok() ? 1 : 0;
  }
  return decoded;
}

TEST(SharedBags, SickRos1BagLaserScanAndPointCloudMatchItsIndex) {
  REQUIRE_SHARED_DATA(data);
  auto bag = BagReader::Open(data + "/bags/ros1/sick_lms1xx_rms1xxx.bag");
  ASSERT_TRUE(bag.ok()) << bag.status();
  for (const char* topic : {"/sick_lms_1xx/scan", "/cloud"}) {
    const BagTopic* t = (*bag)->FindTopic(topic);
    ASSERT_NE(t, nullptr) << topic;
    EXPECT_EQ(t->count, 89u) << topic;  // the bag's index
    EXPECT_EQ(DecodeAll(**bag, topic), t->count) << topic;
  }
  // The scans and the clouds both give points.
  ScanSourceOptions options;
  options.points_topic = "/cloud";
  auto clouds = ScanSource::Open(data + "/bags/ros1/sick_lms1xx_rms1xxx.bag", options);
  ASSERT_TRUE(clouds.ok()) << clouds.status();
  auto cloud = (*clouds)->Read(0);
  ASSERT_TRUE(cloud.ok()) << cloud.status();
  EXPECT_GT(cloud->points.size(), 100u);
  auto lasers = ScanSource::Open(data + "/bags/ros1/sick_lms1xx_rms1xxx.bag", {});
  ASSERT_TRUE(lasers.ok()) << lasers.status();
  EXPECT_TRUE((*lasers)->planar());
  auto laser = (*lasers)->Read(0);
  ASSERT_TRUE(laser.ok()) << laser.status();
  EXPECT_GT(laser->points.size(), 100u);
}

TEST(SharedBags, EvoRos1TfBagWithLz4ChunksDecodes) {
  REQUIRE_SHARED_DATA(data);
  auto bag = BagReader::Open(data + "/bags/ros1/evo_tf_example.bag");
  ASSERT_TRUE(bag.ok()) << bag.status();
  EXPECT_EQ((*bag)->FindTopic("/tf")->count, 517u);
  EXPECT_EQ(DecodeAll(**bag, "/tf"), 517u);
  EXPECT_EQ(DecodeAll(**bag, "/tf_static"), 1u);
}

TEST(SharedBags, EvoMcapOdometryAndTfMatchItsStatistics) {
  REQUIRE_SHARED_DATA(data);
  auto bag = BagReader::Open(data + "/bags/ros2/evo_nav2_turtlebot/nav2_turtlebot.mcap");
  ASSERT_TRUE(bag.ok()) << bag.status();
  const std::map<std::string, uint64_t> expected = {{"/odom", 2639}, {"/tf", 5422}, {"/tf_static", 1}};
  for (const auto& [topic, count] : expected) {
    const BagTopic* t = (*bag)->FindTopic(topic);
    ASSERT_NE(t, nullptr) << topic;
    EXPECT_EQ(t->count, count) << topic;  // the file's Statistics record
    auto refs = (*bag)->List(topic);
    ASSERT_TRUE(refs.ok());
    EXPECT_EQ(refs->size(), count) << topic;  // the messages found walking the chunks
    EXPECT_EQ(DecodeAll(**bag, topic), count) << topic;
  }
  // The odometry is a robot's: frames named, poses finite and moving.
  const BagTopic* odom = (*bag)->FindTopic("/odom");
  auto refs = (*bag)->List("/odom");
  auto first = (*bag)->Read(*odom, refs->front());
  auto last = (*bag)->Read(*odom, refs->back());
  ASSERT_TRUE(first.ok() && last.ok());
  const auto& a = std::get<ros::Odometry>(*first);
  const auto& b = std::get<ros::Odometry>(*last);
  EXPECT_EQ(a.header.frame_id, "odom");
  EXPECT_FALSE(a.child_frame_id.empty());
  EXPECT_GT(b.header.stamp_ns, a.header.stamp_ns);
  EXPECT_GT((b.pose.translation - a.pose.translation).norm(), 0.1);
}

TEST(SharedBags, EvoSqliteTfMatchesItsMetadata) {
  REQUIRE_SHARED_DATA(data);
  const std::string folder = data + "/bags/ros2/evo_tf_example";
  // metadata.yaml's topics_with_message_count, as rosbag2 wrote it.
  std::map<std::string, uint64_t> expected;
  std::ifstream metadata(folder + "/metadata.yaml");
  std::string line;
  uint64_t count = 0;
  bool in_topics = false;
  while (std::getline(metadata, line)) {
    if (line.find("topics_with_message_count:") != std::string::npos) in_topics = true;
    if (!in_topics) continue;
    if (auto at = line.find("message_count: "); at != std::string::npos) count = std::stoull(line.substr(at + 15));
    if (auto at = line.find("name: "); at != std::string::npos) expected[line.substr(at + 6)] = count;
  }
  ASSERT_EQ(expected.size(), 2u);
  auto bag = BagReader::Open(folder);
  ASSERT_TRUE(bag.ok()) << bag.status();
  EXPECT_STREQ((*bag)->format_name(), "ROS 2 bag (sqlite3)");
  for (const auto& [topic, n] : expected) {
    ASSERT_NE((*bag)->FindTopic(topic), nullptr) << topic;
    EXPECT_EQ((*bag)->FindTopic(topic)->count, n) << topic;
    EXPECT_EQ(DecodeAll(**bag, topic), n) << topic;
  }
}

// The first scans of a shared real 3D sequence (a scan folder with times.txt) written as a
// KITTI sequence, a folder of PCDs named by their stamps, a run folder, an MCAP file and a ROS 1
// bag: every form gives the same stamps and the same odometry.
TEST(SharedBags, ARealSequenceInEveryLayoutGivesTheSameTrajectory) {
  REQUIRE_SHARED_DATA(data);
  constexpr size_t kKept = 12;
  ScanSourceOptions no_wheels;
  no_wheels.use_wheel_odometry = false;
  auto folder = ScanSource::Open(data + "/lidar3d/hku_mb", no_wheels);
  ASSERT_TRUE(folder.ok()) << folder.status();
  ASSERT_EQ((*folder)->format(), SourceFormat::kScanFolder);
  ASSERT_GE((*folder)->size(), kKept);

  TempDir dir;
  const fs::path root(dir.path());
  fs::create_directories(root / "kitti" / "velodyne");
  fs::create_directories(root / "stamped");
  fs::create_directories(root / "run" / "scans");
  std::ofstream times(root / "kitti" / "times.txt");
  std::ofstream(root / "run" / "meta.json")
      << R"({"sensor": {"type": "lidar_3d"}, "T_base_sensor": {"x": 0, "y": 0, "z": 0, "qw": 1, "qx": 0, "qy": 0, "qz": 0}})";
  std::vector<tether::testing::WrittenMessage> clouds;
  rosbag::Bag ros1((root / "clouds.bag").string(), rosbag::bagmode::Write);
  ros1.setCompression(rosbag::compression::LZ4);
  for (size_t k = 0; k < kKept; ++k) {
    auto scan = (*folder)->Read(k);
    ASSERT_TRUE(scan.ok()) << scan.status();
    const int64_t ns = scan->stamp_ns;
    times << absl::StrFormat("%d.%09d\n", ns / 1'000'000'000, ns % 1'000'000'000);
    std::ofstream bin(root / "kitti" / "velodyne" / absl::StrFormat("%06d.bin", k), std::ios::binary);
    std::ofstream pcd(root / "stamped" / absl::StrFormat("%d.%09d.pcd", ns / 1'000'000'000, ns % 1'000'000'000));
    pcd << "VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH " << scan->points.size()
        << "\nHEIGHT 1\nPOINTS " << scan->points.size() << "\nDATA ascii\n";
    pcd.precision(9);
    for (const Eigen::Vector3f& p : scan->points) {
      const float xyzr[4] = {p.x(), p.y(), p.z(), 0.0f};
      bin.write(reinterpret_cast<const char*>(xyzr), sizeof xyzr);
      pcd << p.x() << " " << p.y() << " " << p.z() << "\n";
    }
    PointCloud ply;
    ply.stamp_ns = ns;
    ply.points = scan->points;
    ASSERT_TRUE(WritePly((root / "run" / "scans" / absl::StrFormat("%06d.ply", k)).string(), ply).ok());
    clouds.push_back({"/points", "sensor_msgs/msg/PointCloud2", ns, tether::testing::CdrPointCloud({ns, "lidar"}, scan->points)});
    sensor_msgs::PointCloud2 cloud;
    cloud.header.stamp = RosTime(ns);
    cloud.header.frame_id = "lidar";
    cloud.height = 1;
    cloud.width = static_cast<uint32_t>(scan->points.size());
    for (uint32_t i = 0; i < 3; ++i) {
      sensor_msgs::PointField f;
      f.name = std::string(1, static_cast<char>('x' + i));
      f.offset = 4 * i;
      f.datatype = 7;
      f.count = 1;
      cloud.fields.push_back(f);
    }
    cloud.point_step = 12;
    cloud.row_step = 12 * cloud.width;
    cloud.data.resize(cloud.row_step);
    std::memcpy(cloud.data.data(), scan->points.data(), cloud.data.size());
    ros1.write("/points", RosTime(ns), cloud);
  }
  times.close();
  ros1.close();
  tether::testing::McapWriter::Write((root / "clouds.mcap").string(), clouds, "zstd", 4);

  const auto trajectory = [&](const std::string& path) {
    std::vector<std::pair<int64_t, Pose3>> poses;
    auto source = ScanSource::Open(path, no_wheels);
    EXPECT_TRUE(source.ok()) << path << ": " << source.status();
    if (!source.ok()) return poses;
    EXPECT_POSE_NEAR((*source)->T_base_sensor(), Pose3::Identity(), 0.0, 0.0);
    odometry::KeyframeOdometry pipeline(odometry::DefaultConfig3d(), (*source)->T_base_sensor());
    for (size_t k = 0; k < std::min(kKept, (*source)->size()); ++k) {
      auto scan = (*source)->Read(k);
      EXPECT_TRUE(scan.ok()) << scan.status();
      if (!scan.ok()) break;
      odometry::ScanInput input;
      input.stamp_ns = scan->stamp_ns;
      for (const auto& p : scan->points) input.points_sensor.push_back(p.cast<double>());
      poses.emplace_back(scan->stamp_ns, pipeline.Process(input).T_map_base);
    }
    return poses;
  };
  const auto reference = trajectory(data + "/lidar3d/hku_mb");
  ASSERT_EQ(reference.size(), kKept);
  ASSERT_GT((reference.back().second.translation - reference.front().second.translation).norm(), 0.5)
      << "the kept scans must move the sensor";
  for (const char* form : {"kitti", "stamped", "run", "clouds.mcap", "clouds.bag"}) {
    const auto poses = trajectory((root / form).string());
    ASSERT_EQ(poses.size(), reference.size()) << form;
    for (size_t k = 0; k < poses.size(); ++k) {
      EXPECT_EQ(poses[k].first, reference[k].first) << form << " scan " << k;
      EXPECT_POSE_NEAR(poses[k].second, reference[k].second, 1e-9, 1e-7) << form << " scan " << k;
    }
  }
}

// The Freiburg logs' bags hold the CARMEN logs' laser readings with the logs' stamps (the
// converter wrote them in the logs' order): the same scans, the same ranges.
TEST(SharedBags, FreiburgBagsHoldTheirCarmenLogsScans) {
  REQUIRE_SHARED_DATA(data);
  for (const char* log : {"aces", "fr079"}) {
    auto carmen = ScanSource::Open(data + "/laser2d/" + log + ".clf.bz2", {});
    auto bag = ScanSource::Open(data + "/laser2d/bags/" + log + ".orig.bag", {});
    ASSERT_TRUE(carmen.ok()) << carmen.status();
    ASSERT_TRUE(bag.ok()) << bag.status();
    ASSERT_EQ((*bag)->size(), (*carmen)->size()) << log;
    EXPECT_TRUE((*bag)->planar());
    EXPECT_TRUE((*bag)->has_wheel_odometry());
    size_t within_motion = 0, compared = 0;
    for (size_t k = 1; k + 1 < (*bag)->size(); k += 7) {
      ASSERT_NEAR((*bag)->StampNs(k), (*carmen)->StampNs(k), 1000) << log << " scan " << k;
      auto a = (*bag)->Read(k);
      auto b = (*carmen)->Read(k);
      ASSERT_TRUE(a.ok() && b.ok());
      ASSERT_EQ(a->laser->ranges_m.size(), b->laser->ranges_m.size());
      for (size_t i = 0; i < a->laser->ranges_m.size(); ++i) {
        ASSERT_NEAR(a->laser->ranges_m[i], b->laser->ranges_m[i], 1e-4) << log << " scan " << k << " reading " << i;
      }
      // The bag's odometry comes from the log's ODOM lines, read at the scan's stamp; a CARMEN
      // reading carries the last odometry before it. They differ by at most the robot's
      // motion between neighbouring readings.
      ASSERT_TRUE(a->T_odom_base.has_value()) << log << " scan " << k;
      auto before = (*carmen)->Read(k - 1);
      auto after = (*carmen)->Read(k + 1);
      ASSERT_TRUE(before.ok() && after.ok());
      const Pose3& p = *b->T_odom_base;
      const double motion_m = (p.translation - before->T_odom_base->translation).norm() +
                              (after->T_odom_base->translation - p.translation).norm();
      const double turn = p.rotation.angularDistance(before->T_odom_base->rotation) +
                          after->T_odom_base->rotation.angularDistance(p.rotation);
      ++compared;
      if ((a->T_odom_base->translation - p.translation).norm() <= motion_m + 0.01 &&
          a->T_odom_base->rotation.angularDistance(p.rotation) <= turn + 0.2 * M_PI / 180) {
        ++within_motion;
      }
    }
    EXPECT_GE(within_motion, 0.99 * compared) << log;
  }
}

}  // namespace
}  // namespace tether::io
