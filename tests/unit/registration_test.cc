#include "frontend/registration/registration.h"

#include <gtest/gtest.h>

#include <Eigen/Eigenvalues>

#include <algorithm>
#include <fstream>
#include <random>

#include <atomic>
#include <thread>

#include "common/io/point_cloud_io.h"
#include "common/io/trajectory_io.h"
#include "frontend/registration/point_index.h"
#include "frontend/registration/voxel_hash.h"
#include "frontend/registration/worker_pool.h"
#include "tests/test_util.h"

namespace tether::registration {
namespace {

// Points on the walls, floor, ceiling and two boxes of a 10 x 6 x 3 m room, 2 cm apart on
// average, with 1 cm noise: a seeded scene with known geometry.
std::vector<Eigen::Vector3d> Room(uint64_t seed, double length = 10.0, bool end_walls = true) {
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> u(0.0, 1.0);
  std::normal_distribution<double> noise(0.0, 0.01);
  std::vector<Eigen::Vector3d> points;
  const auto plane = [&](Eigen::Vector3d origin, Eigen::Vector3d a, Eigen::Vector3d b, int n) {
    for (int i = 0; i < n; ++i) {
      points.push_back(origin + u(rng) * a + u(rng) * b +
                       Eigen::Vector3d(noise(rng), noise(rng), noise(rng)));
    }
  };
  const double w = 6.0, h = 3.0;
  plane({0, 0, 0}, {length, 0, 0}, {0, w, 0}, 8000);   // floor
  plane({0, 0, h}, {length, 0, 0}, {0, w, 0}, 8000);   // ceiling
  plane({0, 0, 0}, {length, 0, 0}, {0, 0, h}, 6000);   // side walls
  plane({0, w, 0}, {length, 0, 0}, {0, 0, h}, 6000);
  if (end_walls) {
    plane({0, 0, 0}, {0, w, 0}, {0, 0, h}, 3000);
    plane({length, 0, 0}, {0, w, 0}, {0, 0, h}, 3000);
    plane({3, 2, 0}, {1, 0, 0}, {0, 0, 1}, 500);  // a box's faces
    plane({3, 2, 0}, {0, 1, 0}, {0, 0, 1}, 500);
    plane({3, 2, 1}, {1, 0, 0}, {0, 1, 0}, 500);
  }
  return points;
}

std::vector<Eigen::Vector3d> Transformed(const std::vector<Eigen::Vector3d>& points, const Pose3& T) {
  std::vector<Eigen::Vector3d> out;
  for (const auto& p : points) out.push_back(T * p);
  return out;
}

// The room seen twice, the second time from a sensor moved by T_target_source (which maps the
// source points back), each with its own sampling and noise.
struct RoomPair {
  Pose3 T_target_source{Eigen::Quaterniond(Eigen::AngleAxisd(0.05, Eigen::Vector3d(0.2, 0.1, 1).normalized())),
                        Eigen::Vector3d(0.3, -0.2, 0.05)};
  std::vector<Eigen::Vector3d> source = Transformed(Room(2), T_target_source.Inverse());
  std::vector<Eigen::Vector3d> target = Room(1);
};

// Converged to the truth, with a symmetric positive-definite information matrix.
void ExpectRecovered(const RegistrationResult& r, const Pose3& truth) {
  EXPECT_TRUE(r.converged);
  EXPECT_POSE_NEAR(r.T_target_source, truth, 0.01, 0.1);
  EXPECT_GT(r.overlap, 0.9);
  EXPECT_FALSE(r.degenerate);
  EXPECT_TRUE(r.information.isApprox(r.information.transpose()));
  EXPECT_GT(Eigen::SelfAdjointEigenSolver<Matrix6d>(r.information).eigenvalues().minCoeff(), 0.0);
}

class RegistrationMethods : public ::testing::TestWithParam<Method> {};

TEST_P(RegistrationMethods, RecoversAKnownMotionFromIdentity) {
  const RoomPair pair;
  const auto& [T_target_source, source, target] = pair;
  RegistrationConfig config;
  config.method = GetParam();
  config.max_iterations = 100;
  const PreparedCloud s(VoxelDownsample(source, 0.1), config.covariance_neighbors, 2);
  const PreparedCloud t(VoxelDownsample(target, 0.1), config.covariance_neighbors, 2);
  ExpectRecovered(Align(s, t, Pose3::Identity(), config), T_target_source);
}

INSTANTIATE_TEST_SUITE_P(Methods, RegistrationMethods,
                         ::testing::Values(Method::kPointToPoint, Method::kPointToPlane,
                                           Method::kGicp));

TEST(Registration, VgicpRecoversAKnownMotionFromIdentity) {
  const RoomPair pair;
  const auto& [T_target_source, source, target] = pair;
  RegistrationConfig config;
  config.max_iterations = 100;
  // Room scale: 0.5 m voxels and 0.25 m covariance cells for a 10 m room at 0.1 m spacing (the
  // 1 m / 0.5 m defaults are for outdoor scans at 0.25 m; here they end 2 cm / 0.2 deg off).
  config.vgicp_resolution_m = 0.5;
  config.vgicp_covariance_cell_m = 0.25;
  const VoxelizedCloud s(VoxelDownsample(source, 0.1, 2), config.vgicp_covariance_cell_m, config.vgicp_resolution_m, 2);
  const VoxelizedCloud t(VoxelDownsample(target, 0.1, 2), config.vgicp_covariance_cell_m, config.vgicp_resolution_m, 2);
  ExpectRecovered(Align(s, t, Pose3::Identity(), config), T_target_source);
  // The voxel map holds every target point once.
  size_t counted = 0;
  for (const VoxelizedCloud::Voxel& v : t.voxels()) counted += static_cast<size_t>(v.count);
  EXPECT_EQ(counted, t.points().size());
  // A wall's points get the plane model: variance 1e-3 across it (along y for the side wall).
  size_t wall = 0;
  while (wall < t.points().size() && !(std::abs(t.points()[wall].y()) < 0.02 && std::abs(t.points()[wall].z() - 1.5) < 0.25 &&
                                       t.points()[wall].x() > 2.0 && t.points()[wall].x() < 8.0)) {
    ++wall;
  }
  ASSERT_LT(wall, t.points().size());
  EXPECT_NEAR(t.covariance(wall)(1, 1), 1e-3, 2e-3);
  EXPECT_NEAR(t.covariance(wall)(0, 0), 1.0, 0.01);
}

// An 8 x 6 x 3 m room split by a wall 0.1 m thick (faces at x = -0.05 and +0.05, 3 m wide,
// 2.5 m high), seen by a sensor on each side: each sees the room's shell and only its own face
// of the wall. Points in the sensor's frame (the sensor at `T_world_sensor`), 1 cm noise.
std::vector<Eigen::Vector3d> SplitRoomSeenFrom(const Pose3& T_world_sensor, bool from_the_left, uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> u(0.0, 1.0);
  std::normal_distribution<double> noise(0.0, 0.01);
  const Pose3 T_sensor_world = T_world_sensor.Inverse();
  std::vector<Eigen::Vector3d> points;
  const auto plane = [&](Eigen::Vector3d origin, Eigen::Vector3d a, Eigen::Vector3d b, int n) {
    for (int i = 0; i < n; ++i) {
      const Eigen::Vector3d p = origin + u(rng) * a + u(rng) * b + Eigen::Vector3d(noise(rng), noise(rng), noise(rng));
      points.push_back(T_sensor_world * p);
    }
  };
  plane({-4, -3, 0}, {8, 0, 0}, {0, 6, 0}, 3000);  // floor
  plane({-4, -3, 3}, {8, 0, 0}, {0, 6, 0}, 3000);  // ceiling
  plane({-4, -3, 0}, {8, 0, 0}, {0, 0, 3}, 1500);  // the shell's walls
  plane({-4, 3, 0}, {8, 0, 0}, {0, 0, 3}, 1500);
  plane({-4, -3, 0}, {0, 6, 0}, {0, 0, 3}, 1500);
  plane({4, -3, 0}, {0, 6, 0}, {0, 0, 3}, 1500);
  plane({from_the_left ? -0.05 : 0.05, -1.5, 0}, {0, 3, 0}, {0, 0, 2.5}, 4000);  // the wall's near face
  return points;
}

// The two faces of a thin wall are 0.1 m apart: paired with each other they pull the result
// towards the wall by its thickness, unless only surfaces facing the same way are paired.
TEST(Registration, TheTwoFacesOfAThinWallAreNotPaired) {
  const Pose3 T_world_target{Eigen::Quaterniond(Eigen::AngleAxisd(0.3, Eigen::Vector3d::UnitZ())), {-2.0, 0.5, 1.0}};
  const Pose3 T_world_source{Eigen::Quaterniond(Eigen::AngleAxisd(2.8, Eigen::Vector3d::UnitZ())), {2.0, -0.5, 1.0}};
  const Pose3 truth = T_world_target.Inverse() * T_world_source;
  RegistrationConfig config;
  const auto errors = [&](bool same_side_only) {
    RegistrationConfig c = config;
    c.same_side_pairs_only = same_side_only;
    // Each cloud in its sensor's frame: the viewpoint is the origin (the default).
    const PreparedCloud source(VoxelDownsample(SplitRoomSeenFrom(T_world_source, false, 2), 0.1), c.covariance_neighbors, 2);
    const PreparedCloud target(VoxelDownsample(SplitRoomSeenFrom(T_world_target, true, 1), 0.1), c.covariance_neighbors, 2);
    const RegistrationResult r = Align(source, target, truth, c);
    EXPECT_TRUE(r.converged);
    return (r.T_target_source.translation - truth.translation).norm();
  };
  const double paired_across = errors(false);
  const double same_side = errors(true);
  EXPECT_LT(same_side, 0.01);
  EXPECT_GT(paired_across, 0.02) << "the scene must show the faces' pull for the check to mean anything";
}

// Registered onto the true pose the query lies on the candidate's surfaces; turned end for end
// most of its points still have a target point within a metre (what overlap counts), but far
// fewer lie on the surface they are paired with.
TEST(Registration, SurfaceAgreementTellsAPlaceFromALookAlike) {
  const ::tether::testing::CorridorLookAlike corridor = ::tether::testing::MakeCorridorLookAlike(3, 4);
  const Pose3& truth = corridor.truth;
  const Pose3& turned = corridor.turned;
  RegistrationConfig config;
  const PreparedCloud source(VoxelDownsample(corridor.query_points, 0.15), config.covariance_neighbors, 2);
  const PreparedCloud target(VoxelDownsample(corridor.candidate_points, 0.15), config.covariance_neighbors, 2);
  const auto within_a_metre = [&](const Pose3& T) {
    size_t near = 0, index = 0;
    double d2 = 0.0;
    for (const Eigen::Vector3d& p : source.points()) near += target.index().Nearest(T * p, &index, &d2) && d2 <= 1.0 ? 1 : 0;
    return static_cast<double>(near) / static_cast<double>(source.points().size());
  };
  const double on_place = SurfaceAgreement(source, target, truth, 0.05, 1.0);
  const double on_look_alike = SurfaceAgreement(source, target, turned, 0.05, 1.0);
  // Measured: 0.99 on the place, 0.49 turned, where 0.89 of the points have a partner within a
  // metre. Place recognition's bars: overlap 0.85, surface agreement 0.8.
  EXPECT_GT(on_place, 0.95);
  EXPECT_LT(on_look_alike, 0.8);
  EXPECT_GT(within_a_metre(turned), 0.85) << "the scene must pass the overlap bar for the check to mean anything";
  // Nothing to compare with: no agreement.
  const PreparedCloud empty({}, config.covariance_neighbors, 1);
  EXPECT_EQ(SurfaceAgreement(empty, target, truth, 0.05, 1.0), 0.0);
  EXPECT_EQ(SurfaceAgreement(source, empty, truth, 0.05, 1.0), 0.0);
}

TEST(Registration, VoxelHashIndexFindsWhatWasInserted) {
  VoxelHashIndex index(4);  // grows well past its first size
  std::vector<uint64_t> keys;
  for (int64_t x = -20; x <= 20; ++x)
    for (int64_t y = -5; y <= 5; ++y) keys.push_back(VoxelKey({x, y, -x * y}));
  bool inserted;
  for (size_t i = 0; i < keys.size(); ++i) {
    EXPECT_EQ(index.FindOrInsert(keys[i], static_cast<int32_t>(i), &inserted), static_cast<int32_t>(i));
    EXPECT_TRUE(inserted);
  }
  for (size_t i = 0; i < keys.size(); ++i) {
    EXPECT_EQ(index.Find(keys[i]), static_cast<int32_t>(i));
    EXPECT_EQ(index.FindOrInsert(keys[i], -7, &inserted), static_cast<int32_t>(i));
    EXPECT_FALSE(inserted);
  }
  EXPECT_EQ(index.Find(VoxelKey({100, 100, 100})), -1);
  // floor, not truncation: -0.5 lies in voxel -1.
  EXPECT_EQ(VoxelOf(Eigen::Vector3d(-0.5, 0.5, -1.0), 1.0).x, -1);
  EXPECT_EQ(VoxelOf(Eigen::Vector3d(-0.5, 0.5, -1.0), 1.0).y, 0);
  EXPECT_EQ(VoxelOf(Eigen::Vector3d(-0.5, 0.5, -1.0), 1.0).z, -1);
}

TEST(Registration, ParallelDownsamplingEqualsSequential) {
  const std::vector<Eigen::Vector3d> room = Room(7);
  const auto one = VoxelDownsample(room, 0.2, 1);
  const auto two = VoxelDownsample(room, 0.2, 2);
  ASSERT_EQ(one.size(), two.size());
  for (size_t i = 0; i < one.size(); ++i) EXPECT_LT((one[i] - two[i]).norm(), 1e-12) << i;
}

// Loops from several threads at once all complete with every index visited exactly once (a
// caller that finds the pool busy runs its chunks itself).
TEST(Registration, ParallelForServesConcurrentCallers) {
  std::atomic<int> failures{0};
  std::vector<std::thread> callers;
  for (int c = 0; c < 4; ++c) {
    callers.emplace_back([&failures, c] {
      for (int round = 0; round < 200; ++round) {
        std::vector<int> visits(1000 + 37 * c, 0);
        ParallelFor(visits.size(), 2, [&](size_t begin, size_t end, int) {
          for (size_t i = begin; i < end; ++i) ++visits[i];
        });
        for (int v : visits) failures += v != 1;
      }
    });
  }
  for (std::thread& t : callers) t.join();
  EXPECT_EQ(failures.load(), 0);
}

TEST(Registration, PlanarScansRecoverXYAndYawOnly) {
  // A 2D scan of a room outline with a pillar: points on line segments in the plane, 5 mm noise.
  std::mt19937_64 rng(5);
  std::uniform_real_distribution<double> u(0.0, 1.0);
  std::normal_distribution<double> noise(0.0, 0.005);
  std::vector<Eigen::Vector3d> target;
  const auto segment = [&](Eigen::Vector2d a, Eigen::Vector2d b, int n) {
    for (int i = 0; i < n; ++i) {
      const Eigen::Vector2d p = a + u(rng) * (b - a);
      target.emplace_back(p.x() + noise(rng), p.y() + noise(rng), 0.0);
    }
  };
  segment({0, 0}, {8, 0}, 800);
  segment({8, 0}, {8, 5}, 500);
  segment({8, 5}, {0, 5}, 800);
  segment({0, 5}, {0, 0}, 500);
  segment({3, 2}, {4, 2}, 100);
  segment({4, 2}, {4, 3}, 100);
  const Pose3 T_target_source = PoseFromPlanar(0.25, -0.15, 0.08);
  std::vector<Eigen::Vector3d> source = Transformed(target, T_target_source.Inverse());
  RegistrationConfig config;
  config.planar = true;
  config.max_correspondence_m = 0.5;
  const PreparedCloud s(VoxelDownsample(source, 0.05), 10, 2, /*planar=*/true);
  const PreparedCloud t(VoxelDownsample(target, 0.05), 10, 2, /*planar=*/true);
  const RegistrationResult r = Align(s, t, Pose3::Identity(), config);
  EXPECT_TRUE(r.converged);
  EXPECT_POSE_NEAR(r.T_target_source, T_target_source, 0.005, 0.05);
  EXPECT_EQ(r.T_target_source.translation.z(), 0.0);
  const Eigen::Matrix3d info = PlanarInformation(r);
  EXPECT_GT(Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d>(info).eigenvalues().minCoeff(), 0.0);
  EXPECT_EQ(r.information(2, 2), 0.0) << "z is not estimated";
}

TEST(Registration, ACorridorIsFlaggedDegenerateAlongItsAxis) {
  // Long walls, floor and ceiling, no end walls: motion along x is not observable.
  const std::vector<Eigen::Vector3d> corridor = Room(3, 40.0, /*end_walls=*/false);
  RegistrationConfig config;
  config.method = Method::kPointToPlane;
  const PreparedCloud s(VoxelDownsample(Room(4, 40.0, false), 0.1), 20, 2);
  const PreparedCloud t(VoxelDownsample(corridor, 0.1), 20, 2);
  const RegistrationResult r = Align(s, t, Pose3::Identity(), config);
  EXPECT_TRUE(r.degenerate) << "alignability " << r.alignability;
  EXPECT_GT(std::abs(r.degenerate_direction.x()), 0.99);
}

TEST(Registration, VoxelDownsampleKeepsOneCentroidPerVoxel) {
  const std::vector<Eigen::Vector3d> points = {{0.01, 0.01, 0.01}, {0.03, 0.03, 0.03}, {1.5, 0, 0}};
  const auto down = VoxelDownsample(points, 1.0);
  ASSERT_EQ(down.size(), 2u);
  EXPECT_TRUE(down[0].isApprox(Eigen::Vector3d(0.02, 0.02, 0.02)));
}

TEST(Registration, PublicPairsReachTheirTolerances) {
  REQUIRE_SHARED_DATA(data);
  struct Pair {
    const char *source, *target, *truth;
    double voxel, tolerance_m, tolerance_deg;
  };
  for (const Pair& p : {Pair{"small_gicp/source.ply", "small_gicp/target.ply",
                             "small_gicp/T_target_source.txt", 0.25, 0.2, 2.5},
                        Pair{"fast_gicp/251371071.pcd", "fast_gicp/251370668.pcd",
                             "fast_gicp/relative.txt", 0.2, 0.05, 1.0}}) {
    const auto load = [&](const char* name) {
      auto cloud = io::ReadPointCloud(data + "/clouds/" + name);
      EXPECT_TRUE(cloud.ok()) << cloud.status();
      std::vector<Eigen::Vector3d> pts;
      for (const auto& q : cloud->points) pts.push_back(q.cast<double>());
      return VoxelDownsample(pts, p.voxel);
    };
    auto truth_file = io::ReadTransformFile(data + "/clouds/" + p.truth);
    ASSERT_TRUE(truth_file.ok()) << truth_file.status();
    const Pose3 truth = *truth_file;
    RegistrationConfig config;
    const PreparedCloud s(load(p.source), config.covariance_neighbors, 2);
    const PreparedCloud t(load(p.target), config.covariance_neighbors, 2);
    const RegistrationResult r = Align(s, t, Pose3::Identity(), config);
    EXPECT_TRUE(r.converged) << p.source;
    EXPECT_POSE_NEAR(r.T_target_source, truth, p.tolerance_m, p.tolerance_deg) << p.source;
    const VoxelizedCloud vs(load(p.source), config.vgicp_covariance_cell_m, config.vgicp_resolution_m, 2);
    const VoxelizedCloud vt(load(p.target), config.vgicp_covariance_cell_m, config.vgicp_resolution_m, 2);
    const RegistrationResult v = Align(vs, vt, Pose3::Identity(), config);
    EXPECT_TRUE(v.converged) << "VGICP " << p.source;
    EXPECT_POSE_NEAR(v.T_target_source, truth, p.tolerance_m, p.tolerance_deg) << "VGICP " << p.source;
  }
}

}  // namespace
}  // namespace tether::registration
