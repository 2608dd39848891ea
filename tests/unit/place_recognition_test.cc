// Scan Context place recognition on simulated LiDAR scans: the same place seen from another
// heading (and a little offset) matches with the right yaw, other places do not, and the yaw
// guess lets registration verify the closure.
#include "frontend/loops/place_recognition.h"

#include <gtest/gtest.h>

#include "common/sim/scenario.h"
#include "frontend/loops/loop_closer.h"
#include "frontend/odometry/keyframe_odometry.h"
#include "frontend/registration/registration.h"
#include "tests/test_util.h"

namespace tether::loops {
namespace {

// An ideal 32 x 360 spinning LiDAR 1 m above the base, points in the base frame.
std::vector<Eigen::Vector3d> ScanAt(const sim::World& world, const Pose3& T_world_base) {
  std::vector<Eigen::Vector3d> points;
  const Eigen::Vector3d origin = T_world_base * Eigen::Vector3d(0, 0, 1.0);
  for (int ring = 0; ring < 32; ++ring) {
    const double elevation = (-15.0 + 30.0 * ring / 31.0) * M_PI / 180.0;
    for (int col = 0; col < 360; ++col) {
      const double azimuth = 2 * M_PI * col / 360.0;
      const Eigen::Vector3d dir_base(std::cos(elevation) * std::cos(azimuth),
                                     std::cos(elevation) * std::sin(azimuth), std::sin(elevation));
      const double range = world.Raycast(origin, T_world_base.rotation * dir_base, 30.0);
      if (range <= 30.0) points.push_back(Eigen::Vector3d(0, 0, 1.0) + range * dir_base);
    }
  }
  return points;
}

Pose3 At(double x, double y, double yaw) { return PoseFromPlanar(x, y, yaw); }

class PlaceRecognitionTest : public ::testing::Test {
 protected:
  void SetUp() override {
    auto scenario = sim::MakeScenario("office", 3, 1);
    ASSERT_TRUE(scenario.ok()) << scenario.status();
    world_ = scenario->world;
    route_ = scenario->routes.front();
  }
  sim::World world_;
  std::vector<Eigen::Vector2d> route_;
};

TEST_F(PlaceRecognitionTest, SamePlaceFromAnotherHeadingMatchesWithItsYaw) {
  const PlaceRecognitionConfig config;
  const Eigen::Vector2d place = route_[route_.size() / 2];
  const Pose3 T_world_a = At(place.x(), place.y(), 0.3);
  const Pose3 T_world_b = At(place.x() + 0.2, place.y() - 0.1, 0.3 + 2.0);  // turned by 2 rad
  const ScanContext a = MakeScanContext(ScanAt(world_, T_world_a), false, config);
  const ScanContext b = MakeScanContext(ScanAt(world_, T_world_b), false, config);
  const ScanContextMatch m = CompareScanContexts(a, b);
  EXPECT_LT(m.distance, config.max_distance);
  const double true_yaw = PlanarFromPose(T_world_a.Inverse() * T_world_b)[2];
  EXPECT_LT(std::abs(WrapAngle(m.yaw_rad - true_yaw)), 2 * 2 * M_PI / config.sectors);  // two sectors

  // Another place along the route is farther in descriptor space.
  const Eigen::Vector2d elsewhere = route_.front();
  const ScanContext c = MakeScanContext(ScanAt(world_, At(elsewhere.x(), elsewhere.y(), 0.3)), false, config);
  EXPECT_GT(CompareScanContexts(a, c).distance, m.distance);
}

TEST_F(PlaceRecognitionTest, IndexReturnsOtherTrajectoriesAndOwnKeyframesBeyondProximityAndTheYawSeedsVerification) {
  PlaceRecognitionConfig config;
  PlaceIndex index(config);
  std::vector<std::vector<Eigen::Vector3d>> clouds;
  // Robot "a" keyframes along the route; robot "b" revisits one of them turned around.
  for (size_t k = 0; k < route_.size(); ++k) {
    clouds.push_back(ScanAt(world_, At(route_[k].x(), route_[k].y(), 0.1 * k)));
    index.Add(100 + k, "a", MakeScanContext(clouds.back(), false, config));
  }
  const size_t revisit = route_.size() / 3;
  const Pose3 T_world_a = At(route_[revisit].x(), route_[revisit].y(), 0.1 * revisit);
  const Pose3 T_world_b = At(route_[revisit].x() - 0.2, route_[revisit].y() + 0.1, 0.1 * revisit - 2.5);
  const std::vector<Eigen::Vector3d> query = ScanAt(world_, T_world_b);
  const ScanContext descriptor = MakeScanContext(query, false, config);
  EXPECT_TRUE(index.Query(descriptor, "a").empty()) << "a trajectory does not match itself";
  // ... unless its loop closer names the keyframe as out of proximity's reach.
  const std::vector<PlaceMatch> own = index.Query(descriptor, "a", {100 + revisit});
  ASSERT_EQ(own.size(), 1u);
  EXPECT_EQ(own[0].node_id, 100 + revisit);
  const std::vector<PlaceMatch> matches = index.Query(descriptor, "b");
  // Corridors look alike: the revisited keyframe is among the matches verification will try.
  const auto found = std::find_if(matches.begin(), matches.end(),
                                  [&](const PlaceMatch& m) { return m.node_id == 100 + revisit; });
  ASSERT_NE(found, matches.end()) << matches.size() << " matches";
  EXPECT_LT(found - matches.begin(), config.max_verified) << "the true match is not verified first";

  // Verification from the yaw-only guess recovers the true relative pose.
  registration::RegistrationConfig reg = odometry::DefaultConfig3d().registration;
  const std::vector<Eigen::Vector3d> query_down = registration::VoxelDownsample(query, 0.15);
  const registration::PreparedCloud query_cloud(query_down, reg.covariance_neighbors, reg.num_threads, false);
  const Pose3 guess = PoseFromPlanar(0, 0, found->yaw_rad);
  const Verification v = VerifyClosure(query_cloud, 1, registration::VoxelDownsample(clouds[revisit], 0.15),
                                       100 + revisit, guess, config.max_correction_m,
                                       graph::EdgeKind::kInterRobot, LoopClosureConfig{}, reg);
  ASSERT_TRUE(v.verified) << v.reason;
  EXPECT_EQ(v.edge.kind, graph::EdgeKind::kInterRobot);
  EXPECT_POSE_NEAR(v.edge.T_from_to, T_world_a.Inverse() * T_world_b, 0.05, 1.0);
}

}  // namespace
}  // namespace tether::loops
