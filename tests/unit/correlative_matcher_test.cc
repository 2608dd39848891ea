#include "frontend/loops/correlative_matcher.h"

#include <cmath>
#include <random>

#include <gtest/gtest.h>

namespace tether::loops {
namespace {

// Points every 5 cm along the walls of an irregular floor plan (metres).
std::vector<Eigen::Vector2d> FloorPlan() {
  const std::vector<std::pair<Eigen::Vector2d, Eigen::Vector2d>> walls = {
      {{-6, -4}, {7, -4}}, {{7, -4}, {7, 5}},   {{7, 5}, {-6, 5}},   {{-6, 5}, {-6, -4}},
      {{-2, -4}, {-2, 1}}, {{3, 2}, {7, 2}},    {{1, 5}, {1, 3.5}},  {{-6, 2}, {-4, 2}},
      {{4, -4}, {4, -2}},  {{-4, -1}, {-3, -1}}};
  std::vector<Eigen::Vector2d> points;
  for (const auto& [a, b] : walls) {
    const int n = static_cast<int>((b - a).norm() / 0.05);
    for (int i = 0; i <= n; ++i) points.push_back(a + (b - a) * (static_cast<double>(i) / n));
  }
  return points;
}

// What a sensor at `pose` (x, y, yaw) sees within `range`: the plan's points in its frame.
std::vector<Eigen::Vector2d> ScanFrom(const std::vector<Eigen::Vector2d>& plan, double x, double y, double yaw,
                                      double range) {
  const double c = std::cos(yaw), s = std::sin(yaw);
  std::vector<Eigen::Vector2d> scan;
  for (const auto& p : plan) {
    const Eigen::Vector2d d = p - Eigen::Vector2d(x, y);
    if (d.norm() > range) continue;
    scan.emplace_back(c * d.x() + s * d.y(), -s * d.x() + c * d.y());
  }
  // Thinned to every 4th point, as a downsampled keyframe cloud.
  std::vector<Eigen::Vector2d> thinned;
  for (size_t i = 0; i < scan.size(); i += 4) thinned.push_back(scan[i]);
  return thinned;
}

TEST(CorrelativeMatcher, FindsThePoseFromAGuessMetresAndDegreesOff) {
  const auto plan = FloorPlan();
  CorrelativeMatchConfig config;
  config.linear_window_m = 6.0;
  const LikelihoodGrid grid(plan, config, PyramidDepthFor(config));
  const double x = 1.3, y = -0.7, yaw = 0.4;
  const auto scan = ScanFrom(plan, x, y, yaw, 12.0);
  // 4 m and 12 degrees off.
  const CorrelativeMatch match = MatchScan(grid, scan, x - 3.2, y + 2.4, yaw - 0.21, config);
  ASSERT_TRUE(match.found);
  EXPECT_GT(match.score, 0.8);
  EXPECT_NEAR(match.x, x, 0.11);
  EXPECT_NEAR(match.y, y, 0.11);
  EXPECT_NEAR(match.yaw, yaw, 0.02);
}

TEST(CorrelativeMatcher, BranchAndBoundFindsWhatTheExhaustiveSearchFinds) {
  const auto plan = FloorPlan();
  CorrelativeMatchConfig config;
  config.linear_window_m = 1.5;
  config.angular_window_rad = 0.1;
  config.min_score = 0.0;
  const LikelihoodGrid grid(plan, config, PyramidDepthFor(config));
  const auto scan = ScanFrom(plan, -3.0, 0.5, -1.0, 8.0);
  const double gx = -3.4, gy = 0.9, gyaw = -0.95;
  const CorrelativeMatch match = MatchScan(grid, scan, gx, gy, gyaw, config);
  ASSERT_TRUE(match.found);
  // Every lattice pose the search covers, scored directly on the finest grid.
  double max_range = 0;
  for (const auto& p : scan) max_range = std::max(max_range, p.norm());
  const double r = config.resolution_m;
  const double step = std::acos(1.0 - r * r / (2.0 * max_range * max_range));
  const int rotations = static_cast<int>(std::ceil(config.angular_window_rad / step));
  const int window = static_cast<int>(std::ceil(config.linear_window_m / r));
  double best = -1;
  uint64_t poses = 0;
  for (int k = -rotations; k <= rotations; ++k) {
    const double yaw = gyaw + k * step, c = std::cos(yaw), s = std::sin(yaw);
    for (int ox = -window; ox <= window; ++ox) {
      for (int oy = -window; oy <= window; ++oy) {
        double sum = 0;
        for (const auto& p : scan) {
          const Eigen::Vector2d cell =
              grid.ToCell(Eigen::Vector2d(c * p.x() - s * p.y() + gx, s * p.x() + c * p.y() + gy));
          sum += grid.At(0, static_cast<int>(std::floor(cell.x())) + ox, static_cast<int>(std::floor(cell.y())) + oy);
        }
        best = std::max(best, sum / scan.size());
        ++poses;
      }
    }
  }
  EXPECT_NEAR(match.score, best, 1e-5);
  // The bounds pruned most of the lattice.
  EXPECT_LT(match.evaluated_nodes, poses / 4);
}

TEST(CorrelativeMatcher, AScanOfAnotherPlaceDoesNotReachTheScore) {
  const auto plan = FloorPlan();
  CorrelativeMatchConfig config;
  const LikelihoodGrid grid(plan, config, PyramidDepthFor(config));
  // Random clutter: no arrangement of it lies on the walls.
  std::mt19937 rng(5);
  std::uniform_real_distribution<double> u(-8.0, 8.0);
  std::vector<Eigen::Vector2d> clutter;
  for (int i = 0; i < 150; ++i) clutter.emplace_back(u(rng), u(rng));
  const CorrelativeMatch match = MatchScan(grid, clutter, 0.0, 0.0, 0.0, config);
  EXPECT_FALSE(match.found) << "score " << match.score;
}

}  // namespace
}  // namespace tether::loops
