#pragma once
// Correlative scan matching in the plane by branch and bound (Olson, "Real-time correlative
// scan matching", ICRA 2009; the multi-resolution search Cartographer's loop closure uses):
// the exhaustive search over a window of (x, y, yaw) for the pose that lays a scan best onto a
// likelihood grid of a submap, made fast with bounds. For a yaw, the scan's score at a
// translation offset is the mean likelihood of the cells its points fall in; at depth h the
// precomputed grid P_h holds the maximum of 2^h x 2^h cells, so the mean over P_h bounds the
// score of every offset in that block from above, and blocks whose bound cannot beat the best
// score found are never descended into. The result is the best pose on the search lattice
// (resolution and angular step), exactly as the exhaustive search would find it.
//
// It finds loop closures after drift that proximity cannot reach: metres of error in the
// estimates, where registration from the estimates' guess would fall into the wrong basin.

#include <cstdint>
#include <vector>

#include <Eigen/Core>

namespace tether::loops {

struct CorrelativeMatchConfig {
  double resolution_m = 0.1;     // grid cell and translation step
  double sigma_m = 0.1;          // likelihood of a cell: exp(-d^2 / (2 sigma^2)), d to the nearest point
  double linear_window_m = 20.0;  // search x, y within +- this of the guess
  double angular_window_rad = 0.35;  // and yaw within +- this (20 degrees)
  double min_score = 0.6;        // mean likelihood a match must reach (0..1)
};

// A submap's points (x, y in its frame) as a likelihood grid with its max-pooled pyramid.
class LikelihoodGrid {
 public:
  LikelihoodGrid(const std::vector<Eigen::Vector2d>& points, const CorrelativeMatchConfig& config,
                 int depth);
  double resolution() const { return resolution_; }
  int depth() const { return static_cast<int>(levels_.size()) - 1; }
  // Likelihood at depth h of the block whose lowest cell is (x, y) (0 outside the grid).
  float At(int h, int x, int y) const;
  // Continuous cell coordinates of a point in the submap frame.
  Eigen::Vector2d ToCell(const Eigen::Vector2d& p) const { return (p - origin_) / resolution_; }

 private:
  struct Level {
    int offset = 0;  // cells x, y in [-offset, size) are stored
    int width = 0, height = 0;
    std::vector<float> values;
  };
  double resolution_ = 0.1;
  Eigen::Vector2d origin_ = Eigen::Vector2d::Zero();  // the lower corner of cell (0, 0)
  int width_ = 0, height_ = 0;
  std::vector<Level> levels_;
};

struct CorrelativeMatch {
  bool found = false;   // a pose reached min_score
  double score = 0.0;   // mean likelihood of the best pose
  double x = 0.0, y = 0.0, yaw = 0.0;  // T_submap_scan
  uint64_t evaluated_nodes = 0;  // search-tree nodes scored (bounds and leaves)
};

// Searches around the guess T_submap_scan = (guess_x, guess_y, guess_yaw) for the pose that
// lays `scan_points` (x, y in the scan's frame) best onto `grid`.
CorrelativeMatch MatchScan(const LikelihoodGrid& grid, const std::vector<Eigen::Vector2d>& scan_points,
                           double guess_x, double guess_y, double guess_yaw,
                           const CorrelativeMatchConfig& config);

// The pyramid depth that covers a search window of +- window cells with a few top blocks.
int PyramidDepthFor(const CorrelativeMatchConfig& config);

}  // namespace tether::loops
