// A recording replayed from a bag through the real tether-server and tether-frontend gives the
// map the same recording gives from its run folder: a simulated planar run written as an MCAP
// file (PointCloud2 scans, nav_msgs/Odometry, the mount on /tf_static), both replayed with
// `tether replay`, the two trajectories compared pose by pose. And the CLI's words on bags.

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <cstdio>
#include <filesystem>
#include <fstream>

#include <nlohmann/json.hpp>

#include "common/io/scan_source.h"
#include "common/io/trajectory_io.h"
#include "tests/api/process.h"
#include "tests/test_util.h"
#include "tests/unit/bag_writers.h"

namespace tether {
namespace {

using ::testing::HasSubstr;

std::string Cli(const std::string& args) { return std::string(TETHER_CLI_BINARY) + " " + args; }

// The run folder's scans, odometry and mount as the messages a ROS 2 robot would record.
void WriteRunAsMcap(const io::ScanSource& run, const std::string& path) {
  std::vector<testing::WrittenMessage> messages;
  io::ros::Transform mount;
  mount.header.frame_id = "base_link";
  mount.child_frame_id = "lidar";
  mount.transform = run.T_base_sensor();
  messages.push_back({"/tf_static", "tf2_msgs/msg/TFMessage", 0, testing::CdrTf({mount})});
  for (size_t k = 0; k < run.size(); ++k) {
    auto scan = run.Read(k);
    ASSERT_TRUE(scan.ok()) << scan.status();
    ASSERT_TRUE(scan->T_odom_base.has_value());
    io::ros::Odometry odometry;
    odometry.header = {scan->stamp_ns, "odom"};
    odometry.child_frame_id = "base_link";
    odometry.pose = *scan->T_odom_base;
    messages.push_back({"/odom", "nav_msgs/msg/Odometry", scan->stamp_ns, testing::CdrOdometry(odometry)});
    messages.push_back({"/scan_points", "sensor_msgs/msg/PointCloud2", scan->stamp_ns,
                        testing::CdrPointCloud({scan->stamp_ns, "lidar"}, scan->points)});
  }
  testing::McapWriter::Write(path, messages, "zstd", 16);
}

TEST(BagReplayApi, AnMcapOfARunGivesTheRunsTrajectory) {
  testing::TempDir dir;
  const std::string run = dir.path() + "/run";
  std::string output;
  ASSERT_EQ(testing::RunCommand(Cli("simulate --preset office --seed 2 --lidar 2d --max-scans 120 -o " + run), &output), 0)
      << output;
  auto source = io::ScanSource::Open(run + "/robot_0", {});
  ASSERT_TRUE(source.ok()) << source.status();
  ASSERT_TRUE((*source)->planar());
  const std::string bag = dir.path() + "/office.mcap";
  ASSERT_NO_FATAL_FAILURE(WriteRunAsMcap(**source, bag));

  ASSERT_EQ(testing::RunCommand(Cli("replay --list " + bag), &output), 0) << output;
  EXPECT_THAT(output, HasSubstr("120 scans, planar laser"));
  EXPECT_THAT(output, HasSubstr("/scan_points (sensor_msgs/PointCloud2, 120 messages), frame 'lidar', planar"));
  EXPECT_THAT(output, HasSubstr("wheel odometry: /odom (120 poses)"));
  EXPECT_THAT(output, HasSubstr("extrinsic base_link -> lidar"));

  std::vector<io::Trajectory> trajectories;
  for (const std::string& recording : {run + "/robot_0", bag}) {
    const std::string name = recording == bag ? "bag" : "folder";
    auto services = testing::StartServices(dir.path() + "/" + name);
    ASSERT_FALSE(services.frontend_address.empty());
    const std::string out = dir.path() + "/" + name + ".tum";
    ASSERT_EQ(testing::RunCommand(Cli("replay " + recording + " --frontend " + services.frontend_address +
                                      " --map office --trajectory robot --out " + out),
                                  &output),
              0)
        << output;
    auto trajectory = io::LoadTrajectory(out);
    ASSERT_TRUE(trajectory.ok()) << trajectory.status();
    trajectories.push_back(std::move(*trajectory));
  }
  ASSERT_EQ(trajectories[0].size(), trajectories[1].size());
  ASSERT_GT(trajectories[0].size(), 10u);
  for (size_t k = 0; k < trajectories[0].size(); ++k) {
    EXPECT_NEAR(trajectories[1][k].stamp_s, trajectories[0][k].stamp_s, 1e-6) << "pose " << k;
    // The same float32 points, odometry and mount: the same map, to float rounding of the
    // odometry's CDR doubles (none) and the TUM text.
    EXPECT_POSE_NEAR(trajectories[1][k].T_world_body, trajectories[0][k].T_world_body, 1e-5, 1e-4) << "pose " << k;
  }
}

nlohmann::json ReadJson(const std::string& path) {
  std::ifstream in(path);
  return nlohmann::json::parse(in, nullptr, /*allow_exceptions=*/false);
}

// `tether odometry --truth` weighs the keyframe edges against any reference trajectory: the run
// folder's ground truth handed over as KITTI poses with a times file gives the NEES the run
// folder's own gives; a reference that does not exist is one line and exit 1.
TEST(BagReplayApi, OdometryWeighsItsEdgesAgainstAReferenceTrajectoryGiven) {
  testing::TempDir dir;
  const std::string run = dir.path() + "/run";
  std::string output;
  ASSERT_EQ(testing::RunCommand(Cli("simulate --preset office --seed 2 --lidar 2d --max-scans 80 -o " + run), &output), 0)
      << output;
  auto truth = io::LoadTrajectory(run + "/robot_0/groundtruth.tum");
  ASSERT_TRUE(truth.ok()) << truth.status();
  {
    std::ofstream poses(dir.path() + "/poses.txt"), times(dir.path() + "/times.txt");
    for (const io::StampedPose& p : *truth) {
      const Eigen::Matrix3d R = p.T_world_body.rotation.toRotationMatrix();
      char line[512];
      std::snprintf(line, sizeof line, "%.17g %.17g %.17g %.17g %.17g %.17g %.17g %.17g %.17g %.17g %.17g %.17g\n",
                    R(0, 0), R(0, 1), R(0, 2), p.T_world_body.translation.x(), R(1, 0), R(1, 1), R(1, 2),
                    p.T_world_body.translation.y(), R(2, 0), R(2, 1), R(2, 2), p.T_world_body.translation.z());
      poses << line;
      times << std::to_string(p.stamp_s) << "\n";
    }
  }
  ASSERT_EQ(testing::RunCommand(Cli("odometry " + run + "/robot_0 --out " + dir.path() + "/own.tum --report " +
                                    dir.path() + "/own.json"),
                                &output),
            0)
      << output;
  ASSERT_EQ(testing::RunCommand(Cli("odometry " + run + "/robot_0 --out " + dir.path() + "/given.tum --report " +
                                    dir.path() + "/given.json --truth " + dir.path() + "/poses.txt --truth-times " +
                                    dir.path() + "/times.txt"),
                                &output),
            0)
      << output;
  EXPECT_THAT(output, HasSubstr("odometry edges against the reference: NEES"));
  const nlohmann::json own = ReadJson(dir.path() + "/own.json"), given = ReadJson(dir.path() + "/given.json");
  ASSERT_TRUE(own.contains("nees")) << own.dump();
  ASSERT_TRUE(given.contains("nees")) << given.dump();
  EXPECT_GT(given["nees"]["edges"].get<int>(), 5);
  EXPECT_EQ(given["nees"]["edges"], own["nees"]["edges"]);
  EXPECT_NEAR(given["nees"]["median"].get<double>(), own["nees"]["median"].get<double>(),
              1e-6 * own["nees"]["median"].get<double>());

  EXPECT_NE(testing::RunCommand(Cli("odometry " + run + "/robot_0 --out " + dir.path() + "/x.tum --truth " +
                                    dir.path() + "/absent.txt"),
                                &output),
            0);
  EXPECT_THAT(output, HasSubstr("absent.txt"));
}

TEST(BagReplayApi, ABagWithoutTheNamedTopicSaysWhichTopicsItHas) {
  testing::TempDir dir;
  const std::string bag = dir.path() + "/odometry_only.mcap";
  io::ros::Odometry odometry;
  odometry.header = {1'000'000'000, "odom"};
  odometry.child_frame_id = "base_link";
  testing::McapWriter::Write(bag, {{"/odom", "nav_msgs/msg/Odometry", 1'000'000'000, testing::CdrOdometry(odometry)}},
                             "", 10);
  std::string output;
  EXPECT_EQ(testing::RunCommand(Cli("replay --list " + bag), &output), 1);
  EXPECT_THAT(output, HasSubstr("no sensor_msgs/LaserScan or PointCloud2 topic"));
  EXPECT_THAT(output, HasSubstr("/odom (nav_msgs/msg/Odometry, 1)"));
  EXPECT_EQ(testing::RunCommand(Cli("replay --list " + bag + " --scan-topic /scan"), &output), 1);
  EXPECT_THAT(output, HasSubstr("--scan-topic /scan: the bag has no such topic"));
  EXPECT_EQ(std::count(output.begin(), output.end(), '\n'), 1) << output;  // one line
}

}  // namespace
}  // namespace tether
