#pragma once
// Helpers shared by the test executables.

#include <gtest/gtest.h>

#include <algorithm>
#include <cstdlib>
#include <filesystem>
#include <random>
#include <string>
#include <vector>

#include "common/geometry.h"

namespace tether::testing {

// Translation error in metres and rotation error in degrees, with a readable failure.
inline ::testing::AssertionResult PoseNear(const Pose3& actual, const Pose3& expected,
                                           double tolerance_m, double tolerance_deg) {
  const double dt = (actual.translation - expected.translation).norm();
  const double dr = actual.rotation.angularDistance(expected.rotation) * 180.0 / M_PI;
  if (dt <= tolerance_m && dr <= tolerance_deg) return ::testing::AssertionSuccess();
  return ::testing::AssertionFailure() << "pose differs by " << dt << " m and " << dr
                                       << " deg (tolerance " << tolerance_m << " m, "
                                       << tolerance_deg << " deg)";
}
#define EXPECT_POSE_NEAR(actual, expected, tol_m, tol_deg) \
  EXPECT_TRUE(::tether::testing::PoseNear(actual, expected, tol_m, tol_deg))

// A planar room, 12 x 8 m, with two pillars so that no direction is degenerate, as seen from
// `T_world_base` (points in the base frame, every 5 cm along each wall).
inline std::vector<Eigen::Vector3d> PlanarRoomFrom(const Pose3& T_world_base) {
  std::vector<Eigen::Vector3d> world;
  for (double a = -6; a <= 6; a += 0.05) {
    world.emplace_back(a, -4, 0);
    world.emplace_back(a, 4, 0);
  }
  for (double b = -4; b <= 4; b += 0.05) {
    world.emplace_back(-6, b, 0);
    world.emplace_back(6, b, 0);
  }
  for (double t = 0; t < 2 * M_PI; t += 0.05) {
    world.emplace_back(-2 + 0.5 * std::cos(t), 1 + 0.5 * std::sin(t), 0);
    world.emplace_back(3 + 0.3 * std::cos(t), -1.5 + 0.3 * std::sin(t), 0);
  }
  const Pose3 T_base_world = T_world_base.Inverse();
  std::vector<Eigen::Vector3d> base;
  for (const auto& p : world) base.push_back(T_base_world * p);
  return base;
}

// A corridor 2 m wide along x (walls at y = -1 and +1, 2.5 m high) with 1 m doors at
// irregular places, each into a room: its back wall (3 m deep to the south, 3.6 m to the north)
// and its side partitions as far as the door shows them, seen from `T_world_sensor` within
// 8 m. Points in the sensor's frame, 1 cm noise. Turned end for end the corridor's long walls
// still coincide, its doors and rooms do not.
inline std::vector<Eigen::Vector3d> CorridorWithRoomsSeenFrom(const Pose3& T_world_sensor, uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> u(0.0, 1.0);
  std::normal_distribution<double> noise(0.0, 0.01);
  const Pose3 T_sensor_world = T_world_sensor.Inverse();
  struct Side {
    double wall_y, back_y;
    std::vector<double> doors;
  };
  const std::vector<Side> sides = {{-1.0, -4.0, {-6.2, -1.9, 0.7, 4.4}}, {1.0, 4.6, {-4.8, -0.6, 2.9, 6.6}}};
  std::vector<Eigen::Vector3d> points;
  const auto keep = [&](const Eigen::Vector3d& p) {
    if ((p - T_world_sensor.translation).head<2>().norm() > 8.0) return;
    points.push_back(T_sensor_world * (p + Eigen::Vector3d(noise(rng), noise(rng), noise(rng))));
  };
  for (const Side& side : sides) {
    for (int i = 0; i < 40000; ++i) {
      const double x = -10.0 + 20.0 * u(rng);
      const bool in_door =
          std::any_of(side.doors.begin(), side.doors.end(), [&](double d) { return std::abs(x - d) < 0.5; });
      if (!in_door) keep({x, side.wall_y, 2.5 * u(rng)});
    }
    for (double d : side.doors) {
      for (int i = 0; i < 500; ++i) {
        keep({d - 1.5 + 3.0 * u(rng), side.back_y, 2.5 * u(rng)});  // the back wall
        // a partition 1.2 m to the door's left, from the corridor to the back wall
        keep({d - 1.2, side.wall_y + (side.back_y - side.wall_y) * u(rng), 2.5 * u(rng)});
      }
    }
  }
  return points;
}

// The corridor seen from two places 0.6 m and 11 deg apart (a candidate at the origin, the
// query beyond it): the true relative pose of the query in the candidate's frame, the
// look-alike that turns it end for end, and each one's points in its own frame.
struct CorridorLookAlike {
  Pose3 truth, turned;
  std::vector<Eigen::Vector3d> query_points, candidate_points;
};
inline CorridorLookAlike MakeCorridorLookAlike(uint64_t query_seed, uint64_t candidate_seed) {
  const Pose3 T_world_candidate = Pose3::Identity();
  const Pose3 T_world_query{Eigen::Quaterniond(Eigen::AngleAxisd(0.2, Eigen::Vector3d::UnitZ())), {0.6, 0.2, 0.0}};
  CorridorLookAlike c;
  c.truth = T_world_candidate.Inverse() * T_world_query;
  c.turned = Pose3{Eigen::Quaterniond(Eigen::AngleAxisd(M_PI, Eigen::Vector3d::UnitZ())), Eigen::Vector3d::Zero()} * c.truth;
  c.query_points = CorridorWithRoomsSeenFrom(T_world_query, query_seed);
  c.candidate_points = CorridorWithRoomsSeenFrom(T_world_candidate, candidate_seed);
  return c;
}

// ../shared/data beside the source tree; empty when absent (tests then skip, saying why).
inline std::string SharedDataDir() {
  const std::filesystem::path dir =
      std::filesystem::path(TETHER_SOURCE_DIR).parent_path() / "shared" / "data";
  return std::filesystem::is_directory(dir) ? dir.string() : std::string();
}

#define REQUIRE_SHARED_DATA(dir)                                                      \
  const std::string dir = ::tether::testing::SharedDataDir();                         \
  if (dir.empty()) GTEST_SKIP() << "../shared/data is absent: skipping a test on the " \
                                   "public benchmark data"

// A fresh empty folder under the system temp dir, removed at destruction.
class TempDir {
 public:
  TempDir() {
    std::string pattern =
        (std::filesystem::temp_directory_path() / "tether-test-XXXXXX").string();
    path_ = mkdtemp(pattern.data());
  }
  ~TempDir() {
    std::error_code ec;
    std::filesystem::remove_all(path_, ec);
  }
  const std::string& path() const { return path_; }

 private:
  std::string path_;
};

}  // namespace tether::testing
