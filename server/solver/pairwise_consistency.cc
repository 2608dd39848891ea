#include "server/solver/pairwise_consistency.h"

#include <algorithm>
#include <cmath>
#include <unordered_map>

namespace tether::solver {
namespace {

using graph::Edge;
using graph::EdgeKind;

// Mean variances of an edge's translation (per axis) and rotation (per axis, radians) from its
// information, in g2o's error units (3D rotation error vec(q) ~ theta / 2).
void EdgeVariances(const Edge& e, double* var_t, double* var_r) {
  const Eigen::MatrixXd cov = e.information.inverse();
  if (e.planar) {
    *var_t = (cov(0, 0) + cov(1, 1)) / 2;
    *var_r = cov(2, 2);
  } else {
    *var_t = (cov(0, 0) + cov(1, 1) + cov(2, 2)) / 3;
    *var_r = 4.0 * (cov(3, 3) + cov(4, 4) + cov(5, 5)) / 3;
  }
}

}  // namespace

namespace {

// The odometry chain: nodes in id order; dead-reckoned poses along it, restarting at each gap.
struct OdometryChain {
  std::unordered_map<uint64_t, size_t> rank;  // node id -> position in the chain
  std::vector<Pose3> dead_reckoned;
  std::vector<int> segment;   // chain pieces without gaps
  std::vector<double> path;   // path length from the chain's start, m
  double var_t_step = 0.0, var_r_step = 0.0;  // an odometry step's mean variances
  size_t steps = 0;

  Pose3 Between(size_t a, size_t b) const { return dead_reckoned[a].Inverse() * dead_reckoned[b]; }  // T_a_b
};

OdometryChain ChainOf(const graph::PoseGraph& graph) {
  OdometryChain chain;
  std::vector<size_t> order(graph.nodes.size());
  for (size_t i = 0; i < order.size(); ++i) order[i] = i;
  std::sort(order.begin(), order.end(), [&](size_t a, size_t b) { return graph.nodes[a].id < graph.nodes[b].id; });
  for (size_t r = 0; r < order.size(); ++r) chain.rank[graph.nodes[order[r]].id] = r;
  std::unordered_map<uint64_t, const Edge*> odometry_from;  // chain position -> edge to next
  for (const Edge& e : graph.edges) {
    if (e.kind != EdgeKind::kOdometry) continue;
    const size_t a = chain.rank.at(e.from_id), b = chain.rank.at(e.to_id);
    if (b != a + 1) continue;
    odometry_from[a] = &e;
    double vt, vr;
    EdgeVariances(e, &vt, &vr);
    chain.var_t_step += vt;
    chain.var_r_step += vr;
    ++chain.steps;
  }
  if (chain.steps == 0) return chain;
  chain.var_t_step /= static_cast<double>(chain.steps);
  chain.var_r_step /= static_cast<double>(chain.steps);
  chain.dead_reckoned.assign(order.size(), Pose3::Identity());
  chain.segment.assign(order.size(), 0);
  chain.path.assign(order.size(), 0.0);
  for (size_t r = 1; r < order.size(); ++r) {
    auto it = odometry_from.find(r - 1);
    if (it == odometry_from.end()) {
      chain.segment[r] = chain.segment[r - 1] + 1;
      continue;
    }
    chain.segment[r] = chain.segment[r - 1];
    chain.dead_reckoned[r] = chain.dead_reckoned[r - 1] * it->second->T_from_to;
    chain.path[r] = chain.path[r - 1] + it->second->T_from_to.translation.norm();
  }
  return chain;
}

struct Loop {
  const Edge* edge;
  size_t from, to;  // chain positions, from < to
  Pose3 T_from_to;
  double var_t, var_r;
};

// The loop closures along the chain, by their earlier end.
std::vector<Loop> LoopsOf(const graph::PoseGraph& graph, const OdometryChain& chain) {
  std::vector<Loop> loops;
  for (const Edge& e : graph.edges) {
    if (e.kind != EdgeKind::kLoop) continue;
    Loop l{&e, chain.rank.at(e.from_id), chain.rank.at(e.to_id), e.T_from_to, 0, 0};
    if (l.from > l.to) {
      std::swap(l.from, l.to);
      l.T_from_to = e.T_from_to.Inverse();
    }
    EdgeVariances(e, &l.var_t, &l.var_r);
    loops.push_back(l);
  }
  std::sort(loops.begin(), loops.end(), [](const Loop& a, const Loop& b) { return a.from < b.from; });
  return loops;
}

// A pair's cycle error over its propagated bound (the larger of translation and rotation):
// consistent when at most sigma_bound.
struct Pair {
  size_t x, y;
  double ratio;
};

// Every pair of loop closures whose ends lie within `window` chain positions of each other.
std::vector<Pair> PairRatios(const std::vector<Loop>& loops, const OdometryChain& chain, size_t window, bool planar) {
  std::vector<Pair> pairs;
  for (size_t x = 0; x < loops.size(); ++x) {
    const Loop& a = loops[x];
    for (size_t y = x + 1; y < loops.size() && loops[y].from <= a.from + window; ++y) {
      const Loop& b = loops[y];
      if (b.to + window < a.to || a.to + window < b.to) continue;
      if (chain.segment[a.from] != chain.segment[b.from] || chain.segment[a.to] != chain.segment[b.to]) continue;
      // Cycle: a.from -> a.to (loop a) -> b.to (odometry) -> b.from (loop b reversed) -> a.from.
      const Pose3 cycle = a.T_from_to * chain.Between(a.to, b.to) * b.T_from_to.Inverse() * chain.Between(b.from, a.from);
      const double n1 = std::abs(static_cast<double>(b.to) - static_cast<double>(a.to));
      const double n2 = std::abs(static_cast<double>(b.from) - static_cast<double>(a.from));
      const double l1 = std::abs(chain.path[b.to] - chain.path[a.to]);
      const double l2 = std::abs(chain.path[b.from] - chain.path[a.from]);
      const double loop_lever2 = a.T_from_to.translation.squaredNorm();
      // Rotation errors of the pieces, swung through their lever arms, add to the translation.
      const double var_r = a.var_r + b.var_r + (n1 + n2) * chain.var_r_step;
      const double var_t = a.var_t + b.var_t + (n1 + n2) * chain.var_t_step +
                           chain.var_r_step * (n1 * l1 * l1 + n2 * l2 * l2) / 3.0 + (a.var_r + b.var_r) * loop_lever2;
      const double dims = planar ? 2.0 : 3.0;
      const double ratio = std::max(cycle.translation.norm() / std::sqrt(dims * var_t),
                                    cycle.rotation.angularDistance(Eigen::Quaterniond::Identity()) /
                                        std::sqrt((dims == 2.0 ? 1.0 : 3.0) * var_r));
      pairs.push_back({x, y, ratio});
    }
  }
  return pairs;
}

}  // namespace

PairwiseConsistencyResult CheckPairwiseConsistency(const graph::PoseGraph& graph,
                                                   const PairwiseConsistencyOptions& options) {
  PairwiseConsistencyResult result;
  const OdometryChain chain = ChainOf(graph);
  if (chain.steps == 0) return result;
  const std::vector<Loop> loops = LoopsOf(graph, chain);
  result.loops = loops.size();
  const size_t window = static_cast<size_t>(std::max(1, options.window));
  const std::vector<Pair> pairs = PairRatios(loops, chain, window, graph.nodes.front().planar);
  // True pairs outnumber the pairs a false loop closure makes (its random ends have few loop
  // closures near both), so the median ratio is theirs even at 50 % false loop closures
  // (parking-garage: 2.7e-4 clean, 4.7e-4 at 50 %).
  double bound = options.sigma_bound;
  if (!pairs.empty()) {
    std::vector<double> r;
    for (const Pair& p : pairs) r.push_back(p.ratio);
    auto mid = r.begin() + static_cast<std::ptrdiff_t>(r.size() / 2);
    std::nth_element(r.begin(), mid, r.end());
    result.median_ratio = *mid;
    // A median of exactly zero (noise-free cycles) gives no scale to narrow to.
    if (options.spread_multiple > 0.0 && result.median_ratio > 0.0 && options.spread_multiple * result.median_ratio < bound) {
      bound = options.spread_multiple * result.median_ratio;
      result.bound_from_data = true;
    }
  }
  result.bound = bound;
  std::vector<size_t> neighbours(loops.size(), 0), consistent(loops.size(), 0);
  for (const Pair& p : pairs) {
    ++neighbours[p.x];
    ++neighbours[p.y];
    ++result.pairs_checked;
    if (p.ratio <= bound) {
      ++consistent[p.x];
      ++consistent[p.y];
      ++result.pairs_consistent;
    }
  }
  for (size_t x = 0; x < loops.size(); ++x) {
    if (neighbours[x] == 0) {
      result.isolated_edge_ids.push_back(loops[x].edge->id);
    } else if (static_cast<double>(consistent[x]) < options.min_consistent_fraction * static_cast<double>(neighbours[x])) {
      result.rejected_edge_ids.push_back(loops[x].edge->id);
    }
  }
  std::sort(result.rejected_edge_ids.begin(), result.rejected_edge_ids.end());
  std::sort(result.isolated_edge_ids.begin(), result.isolated_edge_ids.end());
  return result;
}

}  // namespace tether::solver
