#include "frontend/loops/correlative_matcher.h"

#include <algorithm>
#include <cmath>

namespace tether::loops {

LikelihoodGrid::LikelihoodGrid(const std::vector<Eigen::Vector2d>& points,
                               const CorrelativeMatchConfig& config, int depth)
    : resolution_(config.resolution_m) {
  const double r = resolution_;
  const int kernel = std::max(1, static_cast<int>(std::ceil(3.0 * config.sigma_m / r)));
  Eigen::Vector2d lo = Eigen::Vector2d::Zero(), hi = Eigen::Vector2d::Zero();
  if (!points.empty()) {
    lo = hi = points.front();
    for (const auto& p : points) {
      lo = lo.cwiseMin(p);
      hi = hi.cwiseMax(p);
    }
  }
  const double margin = (kernel + 1) * r;
  origin_ = lo - Eigen::Vector2d::Constant(margin);
  width_ = static_cast<int>(std::ceil((hi.x() - origin_.x() + margin) / r)) + 1;
  height_ = static_cast<int>(std::ceil((hi.y() - origin_.y() + margin) / r)) + 1;

  Level base;
  base.width = width_;
  base.height = height_;
  base.values.assign(static_cast<size_t>(width_) * height_, 0.0f);
  const double inv_two_sigma2 = 1.0 / (2.0 * config.sigma_m * config.sigma_m);
  for (const auto& p : points) {
    const Eigen::Vector2d c = ToCell(p);
    const int cx = static_cast<int>(std::floor(c.x())), cy = static_cast<int>(std::floor(c.y()));
    for (int y = std::max(0, cy - kernel); y <= std::min(height_ - 1, cy + kernel); ++y) {
      for (int x = std::max(0, cx - kernel); x <= std::min(width_ - 1, cx + kernel); ++x) {
        // Distance from the point to the cell's centre.
        const double dx = (x + 0.5 - c.x()) * r, dy = (y + 0.5 - c.y()) * r;
        const float value = static_cast<float>(std::exp(-(dx * dx + dy * dy) * inv_two_sigma2));
        float& cell = base.values[static_cast<size_t>(x) + static_cast<size_t>(y) * width_];
        cell = std::max(cell, value);
      }
    }
  }
  levels_.push_back(std::move(base));
  // P_h(x, y) = max of G over [x, x + 2^h) x [y, y + 2^h), from four blocks of P_{h-1}.
  for (int h = 1; h <= depth; ++h) {
    const int s = 1 << (h - 1);
    Level level;
    level.offset = (1 << h) - 1;
    level.width = width_ + level.offset;
    level.height = height_ + level.offset;
    level.values.resize(static_cast<size_t>(level.width) * level.height);
    for (int y = -level.offset; y < height_; ++y) {
      for (int x = -level.offset; x < width_; ++x) {
        const float m = std::max(std::max(At(h - 1, x, y), At(h - 1, x + s, y)),
                                 std::max(At(h - 1, x, y + s), At(h - 1, x + s, y + s)));
        level.values[static_cast<size_t>(x + level.offset) +
                     static_cast<size_t>(y + level.offset) * level.width] = m;
      }
    }
    levels_.push_back(std::move(level));
  }
}

float LikelihoodGrid::At(int h, int x, int y) const {
  const Level& level = levels_[static_cast<size_t>(h)];
  const int ix = x + level.offset, iy = y + level.offset;
  if (ix < 0 || iy < 0 || ix >= level.width || iy >= level.height) return 0.0f;
  return level.values[static_cast<size_t>(ix) + static_cast<size_t>(iy) * level.width];
}

int PyramidDepthFor(const CorrelativeMatchConfig& config) {
  const int window = static_cast<int>(std::ceil(config.linear_window_m / config.resolution_m));
  int depth = 0;
  while ((1 << depth) < window && depth < 12) ++depth;
  return depth;
}

namespace {

struct Node {
  int rotation = 0;
  int ox = 0, oy = 0;  // lowest translation offset of the block, cells
  float bound = 0.0f;
};

struct Search {
  Search(const LikelihoodGrid& g, const std::vector<std::vector<Eigen::Vector2i>>& c, int w)
      : grid(g), cells(c), window(w) {}
  const LikelihoodGrid& grid;
  const std::vector<std::vector<Eigen::Vector2i>>& cells;  // per rotation, the points' cells
  int window = 0;
  float best = 0.0f;
  Node best_node;
  bool found = false;
  uint64_t evaluated = 0;

  float Bound(const Node& n, int h) {
    ++evaluated;
    const auto& points = cells[static_cast<size_t>(n.rotation)];
    float sum = 0.0f;
    for (const Eigen::Vector2i& c : points) sum += grid.At(h, c.x() + n.ox, c.y() + n.oy);
    return sum / static_cast<float>(points.size());
  }

  // Best first through `nodes` (depth h, sorted by bound, highest first).
  void Descend(std::vector<Node>& nodes, int h) {
    for (const Node& n : nodes) {
      if (n.bound <= best) break;  // the rest bound lower still
      if (h == 0) {
        best = n.bound;  // a leaf's bound is its score
        best_node = n;
        found = true;
        continue;
      }
      const int s = 1 << (h - 1);
      std::vector<Node> children;
      children.reserve(4);
      for (const auto& [dx, dy] : {std::pair{0, 0}, {s, 0}, {0, s}, {s, s}}) {
        Node c{n.rotation, n.ox + dx, n.oy + dy, 0.0f};
        if (c.ox > window || c.oy > window) continue;
        c.bound = Bound(c, h - 1);
        children.push_back(c);
      }
      std::sort(children.begin(), children.end(), [](const Node& a, const Node& b) { return a.bound > b.bound; });
      Descend(children, h - 1);
    }
  }
};

}  // namespace

CorrelativeMatch MatchScan(const LikelihoodGrid& grid, const std::vector<Eigen::Vector2d>& scan_points,
                           double guess_x, double guess_y, double guess_yaw,
                           const CorrelativeMatchConfig& config) {
  CorrelativeMatch match;
  if (scan_points.empty()) return match;
  const double r = grid.resolution();
  // Yaw step: the farthest point moves by at most one cell (Cartographer's choice).
  double max_range = 0.0;
  for (const auto& p : scan_points) max_range = std::max(max_range, p.norm());
  const double step = max_range > r ? std::acos(1.0 - r * r / (2.0 * max_range * max_range)) : 0.1;
  const int rotations = static_cast<int>(std::ceil(config.angular_window_rad / step));
  const int window = static_cast<int>(std::ceil(config.linear_window_m / r));
  const int depth = grid.depth();

  std::vector<std::vector<Eigen::Vector2i>> cells;
  std::vector<double> yaws;
  for (int k = -rotations; k <= rotations; ++k) {
    const double yaw = guess_yaw + k * step;
    const double c = std::cos(yaw), s = std::sin(yaw);
    std::vector<Eigen::Vector2i> rotated;
    rotated.reserve(scan_points.size());
    for (const auto& p : scan_points) {
      const Eigen::Vector2d q(c * p.x() - s * p.y() + guess_x, s * p.x() + c * p.y() + guess_y);
      const Eigen::Vector2d cell = grid.ToCell(q);
      rotated.emplace_back(static_cast<int>(std::floor(cell.x())), static_cast<int>(std::floor(cell.y())));
    }
    cells.push_back(std::move(rotated));
    yaws.push_back(yaw);
  }

  Search search(grid, cells, window);
  search.best = static_cast<float>(config.min_score);
  std::vector<Node> top;
  const int block = 1 << depth;
  for (int rotation = 0; rotation < static_cast<int>(cells.size()); ++rotation) {
    for (int ox = -window; ox <= window; ox += block) {
      for (int oy = -window; oy <= window; oy += block) {
        Node n{rotation, ox, oy, 0.0f};
        n.bound = search.Bound(n, depth);
        top.push_back(n);
      }
    }
  }
  std::sort(top.begin(), top.end(), [](const Node& a, const Node& b) { return a.bound > b.bound; });
  search.Descend(top, depth);
  match.evaluated_nodes = search.evaluated;
  if (!search.found) return match;
  match.found = true;
  match.score = search.best;
  match.x = guess_x + search.best_node.ox * r;
  match.y = guess_y + search.best_node.oy * r;
  match.yaw = yaws[static_cast<size_t>(search.best_node.rotation)];
  return match;
}

}  // namespace tether::loops
