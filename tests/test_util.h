#pragma once
// Helpers shared by the test executables.

#include <gtest/gtest.h>

#include <cstdlib>
#include <filesystem>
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
