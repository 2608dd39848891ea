#include "common/sim/simulator.h"

#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <random>
#include <sstream>

#include <nlohmann/json.hpp>

#include "common/io/ply_io.h"
#include "common/io/trajectory_io.h"
#include "common/sim/scenario.h"
#include "tests/test_util.h"

namespace tether::sim {
namespace {

namespace fs = std::filesystem;

TEST(World, RaysHitKnownSurfacesAtKnownDistances) {
  const World world({Box{{5.0, -1.0, 0.0}, {5.2, 1.0, 3.0}}}, {Cylinder{{0.0, 4.0}, 0.5, 0.0, 3.0}},
                    0.0, 3.0);
  const Eigen::Vector3d o(0.0, 0.0, 1.0);
  EXPECT_NEAR(world.Raycast(o, {1, 0, 0}, 50.0), 5.0, 1e-9);
  EXPECT_NEAR(world.Raycast(o, {0, 1, 0}, 50.0), 3.5, 1e-9);
  EXPECT_NEAR(world.Raycast(o, {0, 0, -1}, 50.0), 1.0, 1e-9);
  EXPECT_NEAR(world.Raycast(o, {0, 0, 1}, 50.0), 2.0, 1e-9);
  // Falling 1 m over 3.33 m: the floor comes before the wall at x = 5.
  const Eigen::Vector3d down = Eigen::Vector3d(1, 0, -0.3).normalized();
  EXPECT_NEAR(world.Raycast(o, down, 50.0), std::sqrt(1 + 0.09) / 0.3, 1e-9);
  // Falling 0.5 m by x = 5: the wall.
  const Eigen::Vector3d shallow = Eigen::Vector3d(1, 0, -0.1).normalized();
  EXPECT_NEAR(world.Raycast(o, shallow, 50.0), 5.0 * std::sqrt(1 + 0.01), 1e-9);
  EXPECT_GT(world.Raycast({0, 0, 1}, {-1, 0, 0}, 2.0), 2.0) << "nothing within range";
}

TEST(World, GridTraversalAgreesWithBruteForce) {
  auto scenario = MakeScenario("office", 3, 1);
  ASSERT_TRUE(scenario.ok());
  std::mt19937 rng(9);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  const World& w = scenario->world;
  const Eigen::Vector2d lo = w.min_xy(), hi = w.max_xy();
  for (int i = 0; i < 20000; ++i) {
    const Eigen::Vector3d o(lo.x() + (hi.x() - lo.x()) * (0.5 + 0.5 * u(rng)),
                            lo.y() + (hi.y() - lo.y()) * (0.5 + 0.5 * u(rng)), 1.0 + 0.9 * u(rng));
    const Eigen::Vector3d d = Eigen::Vector3d(u(rng), u(rng), 0.3 * u(rng)).normalized();
    const double grid = w.Raycast(o, d, 40.0), brute = w.RaycastBruteForce(o, d, 40.0);
    if (brute <= 40.0) {
      ASSERT_NEAR(grid, brute, 1e-9) << "ray " << i;
    } else {
      ASSERT_GT(grid, 40.0) << "ray " << i;
    }
  }
}

TEST(Scenario, EveryPresetHasFreeRoutes) {
  for (const char* preset : {"office", "warehouse", "corridor"}) {
    auto s = MakeScenario(preset, 1, 3);
    ASSERT_TRUE(s.ok()) << preset;
    ASSERT_EQ(s->routes.size(), 3u);
    for (const auto& route : s->routes) {
      ASSERT_GE(route.size(), 3u);
      for (const auto& p : route) EXPECT_TRUE(s->world.IsFree(p, 0.25)) << preset << " " << p.transpose();
    }
  }
  EXPECT_FALSE(MakeScenario("castle", 1, 1).ok());
}

std::string ReadAll(const fs::path& p) {
  std::ifstream f(p, std::ios::binary);
  std::stringstream s;
  s << f.rdbuf();
  return s.str();
}

// Every file below `dir`, name -> bytes.
std::map<std::string, std::string> Snapshot(const fs::path& dir) {
  std::map<std::string, std::string> files;
  for (const auto& e : fs::recursive_directory_iterator(dir)) {
    if (e.is_regular_file()) files[fs::relative(e.path(), dir).string()] = ReadAll(e.path());
  }
  return files;
}

TEST(Simulate, SameSeedSameBytesWhateverTheThreads) {
  testing::TempDir dir;
  SimulationConfig config;
  config.robots = 2;
  config.max_scans = 6;
  config.threads = 2;
  ASSERT_TRUE(Simulate(config, dir.path() + "/a").ok());
  config.threads = 1;
  ASSERT_TRUE(Simulate(config, dir.path() + "/b").ok());
  config.seed = 2;
  ASSERT_TRUE(Simulate(config, dir.path() + "/c").ok());
  const auto a = Snapshot(dir.path() + "/a"), b = Snapshot(dir.path() + "/b"),
             c = Snapshot(dir.path() + "/c");
  EXPECT_EQ(a.size(), 2u * (6 + 3) + 1);
  EXPECT_TRUE(a == b);
  EXPECT_FALSE(a == c);
}

TEST(Simulate, WholeRoutesStayClearOfObstaclesAndReturnToTheStart) {
  for (const char* preset : {"office", "warehouse", "corridor"}) {
    testing::TempDir dir;
    SimulationConfig config;
    config.preset = preset;
    config.robots = 2;
    config.lidar = Default2dLidar();
    config.lidar.columns = 16;  // only the motion matters here
    auto summary = Simulate(config, dir.path());
    ASSERT_TRUE(summary.ok()) << summary.status();
    auto scenario = MakeScenario(preset, config.seed, config.robots);
    ASSERT_TRUE(scenario.ok());
    for (const RobotSummary& robot : summary->robots) {
      auto truth = io::ReadTum(ReadAll(fs::path(robot.folder) / "groundtruth.tum"), "truth");
      ASSERT_TRUE(truth.ok());
      EXPECT_GT(robot.path_length_m, 50.0) << preset;
      for (const auto& p : *truth) {
        ASSERT_TRUE(scenario->world.IsFree(p.T_world_body.translation.head<2>(), 0.2))
            << preset << " at t = " << p.stamp_s;
      }
      // A closed tour: the robot comes back to where it started (loop closures exist).
      EXPECT_LT((truth->back().T_world_body.translation - truth->front().T_world_body.translation)
                    .norm(),
                0.5)
          << preset;
    }
  }
}

class SimulatedRun : public ::testing::TestWithParam<bool> {};

TEST_P(SimulatedRun, ReplaysAndPointsLieOnTheWorld) {
  const bool planar = GetParam();
  testing::TempDir dir;
  SimulationConfig config;
  config.lidar = planar ? Default2dLidar() : Default3dLidar();
  config.max_scans = 20;
  auto summary = Simulate(config, dir.path());
  ASSERT_TRUE(summary.ok()) << summary.status();
  ASSERT_EQ(summary->robots.size(), 1u);
  const fs::path robot = summary->robots[0].folder;
  auto truth = io::ReadTum(ReadAll(robot / "groundtruth.tum"), "groundtruth.tum");
  auto odometry = io::ReadTum(ReadAll(robot / "odometry.tum"), "odometry.tum");
  ASSERT_TRUE(truth.ok() && odometry.ok());
  ASSERT_EQ(truth->size(), 20u);
  ASSERT_EQ(odometry->size(), 20u);
  EXPECT_POSE_NEAR(odometry->front().T_world_body, Pose3::Identity(), 0.0, 0.0);
  const nlohmann::json meta = nlohmann::json::parse(ReadAll(robot / "meta.json"));
  EXPECT_EQ(meta["scans"], 20);
  EXPECT_EQ(meta["sensor"]["type"], planar ? "lidar_2d" : "lidar_3d");

  auto scenario = MakeScenario(config.preset, config.seed, 1);
  ASSERT_TRUE(scenario.ok());
  size_t checked = 0, consistent = 0;
  for (int k = 0; k < 20; k += 5) {
    char name[16];
    std::snprintf(name, sizeof name, "%06d.ply", k);
    auto cloud = io::ReadPly((robot / "scans" / name).string());
    ASSERT_TRUE(cloud.ok()) << cloud.status();
    EXPECT_EQ(cloud->stamp_ns, static_cast<int64_t>(std::llround((*truth)[k].stamp_s * 1e9)));
    ASSERT_GT(cloud->points.size(), planar ? 500u : 10000u);
    const Pose3 T_world_sensor = (*truth)[k].T_world_body * config.lidar.T_base_sensor;
    for (size_t i = 0; i < cloud->points.size(); i += 7) {
      // Points of a moving sensor are in the frame of the scan start; the robot moves at most
      // 0.1 m during one scan, which the tolerance covers.
      const Eigen::Vector3d p = cloud->points[i].cast<double>();
      const Eigen::Vector3d dir_world = (T_world_sensor.rotation * p).normalized();
      const double expected = scenario->world.Raycast(T_world_sensor.translation, dir_world,
                                                      config.lidar.max_range_m);
      ++checked;
      if (std::abs(expected - p.norm()) < 0.15) ++consistent;
    }
  }
  // Range noise is 1-2 cm, spurious returns 0.1 %: nearly every point must agree.
  EXPECT_GT(static_cast<double>(consistent) / checked, 0.97) << consistent << " of " << checked;
}

INSTANTIATE_TEST_SUITE_P(Lidars, SimulatedRun, ::testing::Values(false, true));

// Points nearer than the static world: returns from people walking through the scene.
size_t PointsInFrontOfTheWorld(int moving_objects) {
  testing::TempDir dir;
  SimulationConfig config;
  config.lidar = Default2dLidar();
  config.max_scans = 60;
  config.moving_objects = moving_objects;
  config.lidar.spurious_probability = 0.0;
  auto summary = Simulate(config, dir.path());
  EXPECT_TRUE(summary.ok()) << summary.status();
  auto scenario = MakeScenario(config.preset, config.seed, 1);
  const fs::path robot = summary->robots[0].folder;
  auto truth = io::ReadTum(ReadAll(robot / "groundtruth.tum"), "truth");
  size_t nearer = 0;
  for (int k = 0; k < config.max_scans; ++k) {
    char name[16];
    std::snprintf(name, sizeof name, "%06d.ply", k);
    auto cloud = io::ReadPly((robot / "scans" / name).string());
    const Pose3 T = (*truth)[k].T_world_body * config.lidar.T_base_sensor;
    for (const auto& p : cloud->points) {
      const Eigen::Vector3d d = p.cast<double>();
      const double expected = scenario->world.Raycast(T.translation, (T.rotation * d).normalized(),
                                                      config.lidar.max_range_m);
      if (d.norm() < expected - 0.2) ++nearer;
    }
  }
  return nearer;
}

TEST(Simulate, MovingObjectsAddReturnsTheStaticWorldDoesNotExplain) {
  EXPECT_EQ(PointsInFrontOfTheWorld(0), 0u);
  EXPECT_GT(PointsInFrontOfTheWorld(20), 100u);
}

}  // namespace
}  // namespace tether::sim
