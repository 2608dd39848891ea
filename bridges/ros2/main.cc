// tether-dds: bridges a ROS 2 graph (over Cyclone DDS, no ROS installation) to the Tether
// services. See dds_bridge.h for what it subscribes and publishes.
//   tether-dds --frontend HOST:PORT --backend HOST:PORT [--domain 0] [--map ros]
//              [--trajectory robot] [--points rt/points] [--scan rt/scan] [--odom rt/odom]
//              [--path rt/tether/path] [--map-to-odom rt/tether/map_to_odom]
//              [--base-sensor X Y Z QX QY QZ QW]
// Cyclone DDS reads its network configuration from CYCLONEDDS_URI as usual. SIGTERM or
// SIGINT stops it; it prints its counters then.

#include <cmath>
#include <cstdio>
#include <vector>
#include <string>

#include <CLI/CLI.hpp>
#include <spdlog/spdlog.h>

#include "bridges/ros2/dds_bridge.h"
#include "client/channel_security.h"
#include "rpc/serve.h"

int main(int argc, char** argv) {
  CLI::App app{"tether-dds: ROS 2 topics over Cyclone DDS to and from Tether"};
  tether::dds::DdsBridgeOptions o;
  app.add_option("--frontend", o.frontend, "tether-frontend address")->required();
  app.add_option("--backend", o.backend, "tether-server address")->required();
  app.add_option("--domain", o.domain, "DDS domain id (ROS_DOMAIN_ID)")->check(CLI::Range(0, 232));
  app.add_option("--map", o.map, "map the scans go into");
  app.add_option("--trajectory", o.trajectory, "trajectory (robot) the scans belong to");
  app.add_option("--points", o.points_topic, "sensor_msgs/PointCloud2 topic");
  app.add_option("--scan", o.scan_topic, "sensor_msgs/LaserScan topic");
  app.add_option("--odom", o.odom_topic, "nav_msgs/Odometry topic");
  app.add_option("--path", o.path_topic, "nav_msgs/Path topic to publish");
  app.add_option("--map-to-odom", o.map_to_odom_topic, "geometry_msgs/TransformStamped topic to publish");
  app.add_option("--map-frame", o.map_frame, "frame id of the published poses");
  app.add_option("--odom-frame", o.odom_frame, "child frame of the map-to-odom transform");
  std::vector<double> base_sensor;
  app.add_option("--base-sensor", base_sensor, "the sensor in the robot's base frame: x y z qx qy qz qw")
      ->expected(7);
  app.add_option("--queue", o.queue_scans, "scans waiting for the frontend before the oldest is dropped")
      ->check(CLI::Range(1, 100000));
  tether::client::ChannelSecurity security;  // to reach the frontend and the backend
  tether::client::AddChannelSecurityOptions(&app, &security);
  CLI11_PARSE(app, argc, argv);
  if (auto s = tether::client::SetChannelSecurity(security); !s.ok()) {
    std::fprintf(stderr, "tether-dds: %s\n", std::string(s.message()).c_str());
    return 2;
  }
  if (!base_sensor.empty()) {
    o.T_base_sensor.translation = Eigen::Vector3d(base_sensor[0], base_sensor[1], base_sensor[2]);
    o.T_base_sensor.rotation = Eigen::Quaterniond(base_sensor[6], base_sensor[3], base_sensor[4], base_sensor[5]);
    if (std::abs(o.T_base_sensor.rotation.norm() - 1.0) > 1e-3) {
      std::fprintf(stderr, "tether-dds: --base-sensor: the quaternion is not of unit norm\n");
      return 2;
    }
    o.T_base_sensor.rotation.normalize();
  }
  spdlog::set_pattern("%Y-%m-%dT%H:%M:%S.%e %^%l%$ %v");
  const sigset_t stop_signals = tether::wire::BlockStopSignals();
  auto bridge = tether::dds::DdsBridge::Start(o);
  if (!bridge.ok()) {
    std::fprintf(stderr, "tether-dds: %s\n", std::string(bridge.status().message()).c_str());
    return 1;
  }
  std::printf("bridging DDS domain %d: %s -> map %s trajectory %s -> %s\n", o.domain, o.points_topic.c_str(),
              o.map.c_str(), o.trajectory.c_str(), o.path_topic.c_str());
  std::fflush(stdout);
  tether::wire::WaitForStopSignal(stop_signals);
  (*bridge)->Stop();
  const tether::dds::DdsBridgeCounters c = (*bridge)->counters();
  bridge->reset();
  std::printf("stopped: %llu scans received, %llu sent, %llu dropped, %llu refused; %llu odometry; %llu paths, "
              "%llu transforms published\n",
              (unsigned long long)c.scans_received, (unsigned long long)c.scans_sent,
              (unsigned long long)c.scans_dropped, (unsigned long long)c.scans_refused,
              (unsigned long long)c.odometry_received, (unsigned long long)c.paths_published,
              (unsigned long long)c.transforms_published);
  return 0;
}
