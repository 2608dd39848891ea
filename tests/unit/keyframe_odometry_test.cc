#include "frontend/odometry/keyframe_odometry.h"

#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <sstream>

#include <Eigen/Eigenvalues>

#include "common/io/point_cloud_io.h"
#include "common/io/trajectory_io.h"
#include "common/sim/simulator.h"
#include "tests/test_util.h"

namespace tether::odometry {
namespace {

namespace fs = std::filesystem;

TEST(KeyframeOdometry, TracksASimulatedOfficeRunAndBuildsAConsistentGraph) {
  testing::TempDir dir;
  sim::SimulationConfig config;
  config.max_scans = 80;
  auto run = sim::Simulate(config, dir.path());
  ASSERT_TRUE(run.ok()) << run.status();
  const fs::path robot = run->robots[0].folder;
  std::ifstream truth_file(robot / "groundtruth.tum");
  std::stringstream truth_text;
  truth_text << truth_file.rdbuf();
  auto truth = io::ReadTum(truth_text.str(), "truth");
  ASSERT_TRUE(truth.ok());

  KeyframeConfig kf;
  kf.voxel_m = 0.15;
  KeyframeOdometry pipeline(kf, config.lidar.T_base_sensor);
  auto scans = io::ListScans((robot / "scans").string());
  ASSERT_TRUE(scans.ok());
  io::Trajectory estimate;
  for (const std::string& file : *scans) {
    auto cloud = io::ReadPointCloud(file);
    ASSERT_TRUE(cloud.ok());
    ScanInput input;
    input.stamp_ns = cloud->stamp_ns;
    for (const auto& p : cloud->points) input.points_sensor.push_back(p.cast<double>());
    const ScanOutput out = pipeline.Process(input);  // no wheel odometry: LiDAR alone
    estimate.push_back({cloud->stamp_ns * 1e-9, out.T_map_base});
  }
  // The map frame is the first scan's base: compare with the truth relative to its start (an
  // alignment fitted to a nearly straight path would leave its roll free).
  ASSERT_EQ(estimate.size(), truth->size());
  double worst_m = 0.0, worst_deg = 0.0;
  for (size_t k = 0; k < estimate.size(); ++k) {
    const Pose3 expected = (*truth)[0].T_world_body.Inverse() * (*truth)[k].T_world_body;
    const Pose3& actual = estimate[k].T_world_body;
    worst_m = std::max(worst_m, (actual.translation - expected.translation).norm());
    worst_deg = std::max(worst_deg, actual.rotation.angularDistance(expected.rotation) * 180 / M_PI);
  }
  // Over these 8 m the LiDAR alone keeps within 5 cm; rotation within 1 degree (what remains is
  // roll and pitch drift of a few tenths of a degree from the 16 rings on floor and ceiling).
  EXPECT_LT(worst_m, 0.05);
  EXPECT_LT(worst_deg, 1.0);

  const graph::PoseGraph& g = pipeline.graph();
  ASSERT_GE(g.nodes.size(), 3u);
  EXPECT_EQ(g.edges.size(), g.nodes.size() - 1);
  for (const graph::Edge& e : g.edges) {
    EXPECT_EQ(e.to_id, e.from_id + 1);
    EXPECT_TRUE(graph::ValidateEdgeContent(e).ok()) << graph::ValidateEdgeContent(e);
  }
}

TEST(KeyframeOdometry, G2oInformationScalesTheRotationByTwo) {
  Matrix6d info = Matrix6d::Identity();
  info(0, 3) = info(3, 0) = 0.5;
  const Matrix6d g2o = ToG2oInformation(info);
  EXPECT_EQ(g2o(0, 0), 1.0);
  EXPECT_EQ(g2o(3, 3), 4.0);
  EXPECT_EQ(g2o(0, 3), 1.0);
}

}  // namespace
}  // namespace tether::odometry
