#include "server/solver/merge_gate.h"

#include <algorithm>
#include <cmath>
#include <functional>
#include <map>
#include <numeric>
#include <set>

#include "absl/strings/str_cat.h"

namespace tether::solver {
namespace {

using graph::Edge;
using graph::EdgeKind;

struct UnionFind {
  explicit UnionFind(size_t n) : parent(n) { std::iota(parent.begin(), parent.end(), size_t{0}); }
  size_t Find(size_t x) {
    while (parent[x] != x) x = parent[x] = parent[parent[x]];
    return x;
  }
  void Join(size_t a, size_t b) { parent[Find(a)] = Find(b); }
  std::vector<size_t> parent;
};

// Mean per-axis variances of translation and rotation (radians) from an edge's information, in
// g2o's error units (3D rotation error vec(q) ~ theta / 2).
void Variances(const Edge& e, double* var_t, double* var_r) {
  const Eigen::MatrixXd cov = e.information.inverse();
  if (e.planar) {
    *var_t = (cov(0, 0) + cov(1, 1)) / 2;
    *var_r = cov(2, 2);
  } else {
    *var_t = (cov(0, 0) + cov(1, 1) + cov(2, 2)) / 3;
    *var_r = 4.0 * (cov(3, 3) + cov(4, 4) + cov(5, 5)) / 3;
  }
}

// Maximum clique by branch and bound (Carraghan & Pardalos 1990) for the small consistency
// graphs of inter-robot edges; past 64 vertices, a greedy clique by degree.
std::vector<size_t> MaximumClique(const std::vector<std::vector<bool>>& adjacent) {
  const size_t n = adjacent.size();
  std::vector<size_t> best, current;
  if (n > 64) {
    std::vector<size_t> order(n);
    std::iota(order.begin(), order.end(), size_t{0});
    std::vector<size_t> degree(n, 0);
    for (size_t i = 0; i < n; ++i)
      for (size_t j = 0; j < n; ++j) degree[i] += adjacent[i][j] ? 1 : 0;
    std::sort(order.begin(), order.end(), [&](size_t a, size_t b) { return degree[a] > degree[b]; });
    for (size_t v : order) {
      bool fits = true;
      for (size_t u : best) fits = fits && adjacent[u][v];
      if (fits) best.push_back(v);
    }
    return best;
  }
  std::function<void(std::vector<size_t>)> expand = [&](std::vector<size_t> candidates) {
    if (candidates.empty()) {
      if (current.size() > best.size()) best = current;
      return;
    }
    while (!candidates.empty()) {
      if (current.size() + candidates.size() <= best.size()) return;  // cannot beat the best
      const size_t v = candidates.back();
      candidates.pop_back();
      std::vector<size_t> next;
      for (size_t u : candidates)
        if (adjacent[v][u]) next.push_back(u);
      current.push_back(v);
      expand(next);
      current.pop_back();
    }
    if (current.size() > best.size()) best = current;
  };
  std::vector<size_t> all(n);
  std::iota(all.begin(), all.end(), size_t{0});
  expand(all);
  return best;
}

}  // namespace

MergeGateResult GateInterRobotEdges(const graph::PoseGraph& graph, const MergeGateOptions& options) {
  MergeGateResult result;
  UnionFind components(graph.nodes.size());
  std::vector<const Edge*> inter;
  for (const Edge& e : graph.edges) {
    const auto a = graph.node_index.find(e.from_id), b = graph.node_index.find(e.to_id);
    if (a == graph.node_index.end() || b == graph.node_index.end()) continue;
    if (e.kind == EdgeKind::kInterRobot) inter.push_back(&e);
    else components.Join(a->second, b->second);
  }
  if (inter.empty()) return result;
  // Each component is named by its lowest node id, and holds trajectories.
  std::map<size_t, uint64_t> name_of_root;
  std::map<uint64_t, std::set<std::string>> trajectories_of;
  for (size_t i = 0; i < graph.nodes.size(); ++i) {
    auto [it, inserted] = name_of_root.emplace(components.Find(i), graph.nodes[i].id);
    if (!inserted) it->second = std::min(it->second, graph.nodes[i].id);
  }
  for (size_t i = 0; i < graph.nodes.size(); ++i) {
    trajectories_of[name_of_root.at(components.Find(i))].insert(graph.nodes[i].trajectory);
  }
  struct Link {
    const Edge* edge;
    size_t a, b;  // node positions, a in the lower-named component
    Pose3 Z;      // T_a_b
    double var_t = 0, var_r = 0;
  };
  std::map<std::pair<uint64_t, uint64_t>, std::vector<Link>> by_pair;
  for (const Edge* e : inter) {
    size_t a = graph.node_index.at(e->from_id), b = graph.node_index.at(e->to_id);
    uint64_t ca = name_of_root.at(components.Find(a)), cb = name_of_root.at(components.Find(b));
    if (ca == cb) continue;  // within one component: an ordinary closure, for the robust stage
    Pose3 Z = e->T_from_to;
    if (ca > cb) {
      std::swap(a, b);
      std::swap(ca, cb);
      Z = Z.Inverse();
    }
    Link link{e, a, b, Z};
    Variances(*e, &link.var_t, &link.var_r);
    by_pair[{ca, cb}].push_back(link);
  }
  const auto relative = [&](size_t x, size_t y) {
    return graph.nodes[x].T_map_node.Inverse() * graph.nodes[y].T_map_node;
  };
  for (const auto& [pair, links] : by_pair) {
    const size_t n = links.size();
    std::vector<std::vector<bool>> consistent(n, std::vector<bool>(n, false));
    for (size_t i = 0; i < n; ++i) {
      for (size_t j = i + 1; j < n; ++j) {
        const Link& p = links[i];
        const Link& q = links[j];
        const Pose3 cycle = p.Z * relative(p.b, q.b) * q.Z.Inverse() * relative(q.a, p.a);
        const double d_a = relative(q.a, p.a).translation.norm();
        const double d_b = relative(p.b, q.b).translation.norm();
        const double drift_t2 = std::pow(options.drift_translation, 2) * (d_a * d_a + d_b * d_b);
        const double drift_r2 = std::pow(options.drift_rotation, 2) * (d_a * d_a + d_b * d_b);
        const double var_r = p.var_r + q.var_r + drift_r2;
        // Rotation uncertainty swung through the lever arms of the edges and of the paths.
        const double var_t = p.var_t + q.var_t + drift_t2 +
                             var_r * (p.Z.translation.squaredNorm() + d_b * d_b);
        const bool planar = p.edge->planar;
        const double k = options.sigma_bound;
        consistent[i][j] = consistent[j][i] =
            cycle.translation.norm() <= k * std::sqrt((planar ? 2.0 : 3.0) * var_t) &&
            cycle.rotation.angularDistance(Eigen::Quaterniond::Identity()) <=
                k * std::sqrt((planar ? 1.0 : 3.0) * var_r);
      }
    }
    const std::vector<size_t> clique = MaximumClique(consistent);
    // The runner-up: the largest consistent set among the links that contradict it. Look-alike places (a
    // corridor's repeated doors, identical rooms) give several mutually consistent but
    // incompatible groups; a merge needs its group to dominate.
    std::vector<bool> in_best(n, false);
    for (size_t v : clique) in_best[v] = true;
    // Links that agree with most of the best set support its hypothesis, even when noise breaks a
    // few pairwise checks; the competition is among the links that contradict it.
    std::vector<size_t> rest;
    for (size_t i = 0; i < n; ++i) {
      if (in_best[i]) continue;
      size_t agree = 0;
      for (size_t v : clique) agree += consistent[i][v] ? 1 : 0;
      if (2 * agree < clique.size()) rest.push_back(i);
    }
    std::vector<std::vector<bool>> rest_consistent(rest.size(), std::vector<bool>(rest.size(), false));
    for (size_t x = 0; x < rest.size(); ++x)
      for (size_t y = 0; y < rest.size(); ++y) rest_consistent[x][y] = consistent[rest[x]][rest[y]];
    const size_t runner_up = rest.empty() ? 0 : MaximumClique(rest_consistent).size();
    ComponentLink report;
    report.runner_up = runner_up;
    report.component_a = pair.first;
    report.component_b = pair.second;
    report.trajectories_a.assign(trajectories_of[pair.first].begin(), trajectories_of[pair.first].end());
    report.trajectories_b.assign(trajectories_of[pair.second].begin(), trajectories_of[pair.second].end());
    report.edges = n;
    report.consistent = clique.size();
    const size_t needed = static_cast<size_t>(std::max(1, options.min_links));
    const bool dominant = static_cast<double>(clique.size()) >= options.min_dominance * static_cast<double>(runner_up);
    report.merged = clique.size() >= needed && dominant;
    if (report.merged) {
      report.reason = absl::StrCat(clique.size(), " of ", n, " inter-robot edges mutually consistent (runner-up ",
                                   runner_up, ")");
    } else if (clique.size() < needed) {
      report.reason = absl::StrCat("not merged: ", clique.size(), " mutually consistent inter-robot edge",
                                   clique.size() == 1 ? "" : "s", " of ", needed, " needed (", n, " in all)");
    } else {
      report.reason = absl::StrCat("not merged: ambiguous, ", clique.size(), " mutually consistent inter-robot edges against a competing set of ",
                                   runner_up, " (", n, " in all)");
    }
    std::vector<bool> in_clique(n, false);
    for (size_t v : clique) in_clique[v] = true;
    for (size_t i = 0; i < n; ++i) {
      (report.merged && in_clique[i] ? result.merging_edge_ids : result.held_edge_ids).push_back(links[i].edge->id);
    }
    result.links.push_back(std::move(report));
  }
  std::sort(result.merging_edge_ids.begin(), result.merging_edge_ids.end());
  std::sort(result.held_edge_ids.begin(), result.held_edge_ids.end());
  return result;
}

}  // namespace tether::solver
