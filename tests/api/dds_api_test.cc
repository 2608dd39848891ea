// API test of the ROS 2 bridge: a test process publishes a simulated robot's LiDAR scans as
// sensor_msgs/PointCloud2 (and its wheel odometry as nav_msgs/Odometry) over Cyclone DDS on
// loopback; tether-dds hands them to the real tether-frontend and tether-server, and the test
// subscribes to the nav_msgs/Path and map-to-odom transform the bridge publishes back.

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <unistd.h>

#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <thread>

#include <dds/dds.h>

#include "bridges/ros2/ros2_convert.h"
#include "common/eval/trajectory_metrics.h"
#include "common/io/scan_source.h"
#include "common/io/trajectory_io.h"
#include "tests/api/process.h"
#include "tests/test_util.h"

namespace tether {
namespace {

using ::testing::HasSubstr;

// Cyclone on loopback only, unicast discovery: no multicast needed (see BUILD-NOTES).
constexpr const char* kLoopbackDds =
    "<CycloneDDS><Domain><General><Interfaces><NetworkInterface name=\"lo\"/></Interfaces>"
    "<AllowMulticast>false</AllowMulticast></General><Discovery><ParticipantIndex>auto</ParticipantIndex>"
    "<Peers><Peer address=\"127.0.0.1\"/></Peers></Discovery></Domain></CycloneDDS>";

bool WaitFor(const std::function<bool()>& done, double timeout_s) {
  const auto deadline = std::chrono::steady_clock::now() + std::chrono::duration<double>(timeout_s);
  while (std::chrono::steady_clock::now() < deadline) {
    if (done()) return true;
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  }
  return false;
}

TEST(DdsApi, PointCloudsPublishedOverDdsComeBackAsAPathInTheMapFrame) {
  setenv("CYCLONEDDS_URI", kLoopbackDds, 1);  // for this process and the bridge it starts
  const int domain = 100 + static_cast<int>(getpid() % 100);
  testing::TempDir dir;
  const std::string run = dir.path() + "/run";
  std::string output;
  ASSERT_EQ(testing::RunCommand(std::string(TETHER_CLI_BINARY) + " simulate --preset office --seed 1 --lidar 3d --max-scans 150 -o " + run,
                                &output),
            0)
      << output;
  const testing::Services services = testing::StartServices(dir.path());
  const std::string &backend_address = services.backend_address, &frontend_address = services.frontend_address;
  ASSERT_FALSE(backend_address.empty());
  ASSERT_FALSE(frontend_address.empty());
  auto source = io::ScanSource::Open(run + "/robot_0", {});
  ASSERT_TRUE(source.ok()) << source.status();
  const Pose3& T = (*source)->T_base_sensor();
  testing::ChildProcess bridge({TETHER_DDS_BINARY, "--domain", std::to_string(domain), "--frontend", frontend_address,
                                "--backend", backend_address, "--map", "ros", "--trajectory", "robot_0", "--points",
                                "rt/robot_0/points", "--odom", "rt/robot_0/odom", "--path", "rt/robot_0/path",
                                "--map-to-odom", "rt/robot_0/map_to_odom", "--base-sensor",
                                std::to_string(T.translation.x()), std::to_string(T.translation.y()),
                                std::to_string(T.translation.z()), std::to_string(T.rotation.x()),
                                std::to_string(T.rotation.y()), std::to_string(T.rotation.z()),
                                std::to_string(T.rotation.w())});
  ASSERT_FALSE(bridge.WaitForLine("bridging DDS domain").empty());

  // The robot's side: PointCloud2 and Odometry writers, Path and TransformStamped readers.
  const dds_entity_t participant = dds_create_participant(static_cast<dds_domainid_t>(domain), nullptr, nullptr);
  ASSERT_GT(participant, 0);
  dds_qos_t* qos = dds_create_qos();
  dds_qset_reliability(qos, DDS_RELIABILITY_RELIABLE, DDS_SECS(1));
  dds_qset_history(qos, DDS_HISTORY_KEEP_LAST, 10);
  const auto topic = [&](const dds_topic_descriptor_t* type, const char* name) {
    return dds_create_topic(participant, type, name, nullptr, nullptr);
  };
  const dds_entity_t points_writer =
      dds_create_writer(participant, topic(&sensor_msgs_msg_dds__PointCloud2__desc, "rt/robot_0/points"), qos, nullptr);
  const dds_entity_t odom_writer =
      dds_create_writer(participant, topic(&nav_msgs_msg_dds__Odometry__desc, "rt/robot_0/odom"), qos, nullptr);
  const dds_entity_t path_reader =
      dds_create_reader(participant, topic(&nav_msgs_msg_dds__Path__desc, "rt/robot_0/path"), qos, nullptr);
  const dds_entity_t transform_reader = dds_create_reader(
      participant, topic(&geometry_msgs_msg_dds__TransformStamped__desc, "rt/robot_0/map_to_odom"), qos, nullptr);
  dds_delete_qos(qos);
  ASSERT_GT(points_writer, 0);
  ASSERT_GT(path_reader, 0);
  ASSERT_TRUE(WaitFor(
      [&] {
        dds_publication_matched_status_t pub;
        dds_subscription_matched_status_t sub;
        dds_get_publication_matched_status(points_writer, &pub);
        dds_get_subscription_matched_status(path_reader, &sub);
        return pub.current_count > 0 && sub.current_count > 0;
      },
      20))
      << "the bridge's reader and writer were not discovered";

  // 150 scans at 25 Hz, each after its odometry.
  int64_t last_stamp_ns = 0;
  for (size_t k = 0; k < (*source)->size(); ++k) {
    auto scan = (*source)->Read(k);
    ASSERT_TRUE(scan.ok()) << scan.status();
    if (scan->T_odom_base) {
      nav_msgs_msg_dds__Odometry_ odom{};
      char odom_frame[] = "odom", base_frame[] = "base_link";
      odom.header.stamp = dds::ToStamp(scan->stamp_ns);
      odom.header.frame_id = odom_frame;
      odom.child_frame_id = base_frame;
      odom.pose.pose = dds::ToRos(*scan->T_odom_base);
      ASSERT_EQ(dds_write(odom_writer, &odom), DDS_RETCODE_OK);
    }
    dds::CloudStorage storage;
    storage.frame_id = "lidar";
    sensor_msgs_msg_dds__PointCloud2_ cloud;
    dds::FillCloud(scan->points, scan->stamp_ns, &storage, &cloud);
    ASSERT_EQ(dds_write(points_writer, &cloud), DDS_RETCODE_OK);
    last_stamp_ns = scan->stamp_ns;
    std::this_thread::sleep_for(std::chrono::milliseconds(40));
  }

  // The Path grows as keyframes reach the backend; wait for one that reaches the end of the run.
  io::Trajectory path;
  std::string path_frame;
  int transforms = 0;
  std::string transform_frames;
  const bool complete = WaitFor(
      [&] {
        void* samples[4] = {nullptr, nullptr, nullptr, nullptr};
        dds_sample_info_t infos[4];
        int n = dds_take(path_reader, samples, infos, 4, 4);
        for (int i = 0; i < n; ++i) {
          if (!infos[i].valid_data) continue;
          const auto* m = static_cast<const nav_msgs_msg_dds__Path_*>(samples[i]);
          path.clear();
          path_frame = m->header.frame_id;
          for (uint32_t p = 0; p < m->poses._length; ++p) {
            path.push_back({static_cast<double>(dds::StampNs(m->poses._buffer[p].header.stamp)) * 1e-9,
                            dds::FromRos(m->poses._buffer[p].pose)});
          }
        }
        if (n > 0) dds_return_loan(path_reader, samples, n);
        std::fill(std::begin(samples), std::end(samples), nullptr);
        n = dds_take(transform_reader, samples, infos, 4, 4);
        for (int i = 0; i < n; ++i) {
          if (!infos[i].valid_data) continue;
          const auto* m = static_cast<const geometry_msgs_msg_dds__TransformStamped_*>(samples[i]);
          ++transforms;
          transform_frames = std::string(m->header.frame_id) + "->" + m->child_frame_id;
        }
        if (n > 0) dds_return_loan(transform_reader, samples, n);
        return !path.empty() && path.back().stamp_s * 1e9 >= static_cast<double>(last_stamp_ns) - 1.5e9;
      },
      90);
  ASSERT_TRUE(complete) << "no Path reached the end of the run; last one had " << path.size() << " poses";
  EXPECT_EQ(path_frame, "map");
  EXPECT_GT(transforms, 0);
  EXPECT_EQ(transform_frames, "map->odom");

  // The keyframes of the Path against the ground truth.
  auto truth = io::LoadTrajectory(run + "/robot_0/groundtruth.tum");
  ASSERT_TRUE(truth.ok());
  const eval::Association association = eval::AssociateByStamp(path, *truth, 1e-3);
  EXPECT_EQ(association.pairs.size(), path.size());
  EXPECT_GT(path.size(), 10u);
  auto ate = eval::ComputeAte(path, *truth, association, {});
  ASSERT_TRUE(ate.ok()) << ate.status();
  EXPECT_LT(ate->translation_m.rmse, 0.1);
  dds_delete(participant);

  bridge.Signal(SIGTERM);
  const std::string stopped = bridge.WaitForLine("stopped: ");
  // Every scan the bridge received reached the frontend, none dropped or refused. (Its reader
  // is best effort, as ROS 2 sensor topics are: loopback UDP may lose a sample under load.)
  unsigned received = 0, sent = 0, dropped = 0, refused = 0;
  ASSERT_EQ(std::sscanf(stopped.c_str(), "%u scans received, %u sent, %u dropped, %u refused", &received, &sent,
                        &dropped, &refused),
            4)
      << stopped;
  EXPECT_GE(received, 140u) << stopped;
  EXPECT_EQ(sent, received) << stopped;
  EXPECT_EQ(dropped, 0u);
  EXPECT_EQ(refused, 0u);
  EXPECT_EQ(bridge.Wait(20), 0);
}

}  // namespace
}  // namespace tether
