#pragma once
// The gate in front of a merge: trajectories (or whole maps) that only inter-robot edges join
// are merged into one frame only when enough of those edges agree with each other. One wrong
// inter-robot closure would otherwise drag a whole robot's map into a wrong place, and a
// single closure cannot be checked against anything.
//
// Components are taken without the inter-robot edges. Two inter-robot edges i = (a_i -> b_i)
// and j = (a_j -> b_j) between components A and B close the cycle
//     Z_i * T_B(b_i -> b_j) * Z_j^-1 * T_A(a_j -> a_i)  ~  identity,
// where T_A, T_B are relative poses within each component from its current estimate (the
// optimizer judges on each component's own solution). The cycle is compared with 3 sigma bounds from the two
// edges' covariances plus a drift that grows with the distance travelled between the ends in
// each component (Mangelson et al., "Pairwise Consistent Measurement Set Maximization", 2018).
// The largest set of mutually consistent edges (a maximum clique of the consistency graph) is
// accepted when it has at least `min_links` edges and dominates the largest consistent set
// among the rest (look-alike places give competing, mutually consistent groups); the other
// edges of the pair are held out of the solve, as are all of them while too few agree.

#include <cstdint>
#include <string>
#include <vector>

#include "common/graph/pose_graph.h"

namespace tether::solver {

struct MergeGateOptions {
  int min_links = 3;             // 0 or 1: no gate
  double sigma_bound = 3.0;
  // Relative error of a robot's own (optimised) map per metre between the two ends: 1 % and
  // 0.1 degree per metre. Looser bounds let links that a look-alike place turned by 180
  // degrees or shifted by a room pass as consistent.
  double drift_translation = 0.01;
  double drift_rotation = 0.002;
  // The consistent set must be this many times larger than the largest consistent set among
  // the links that contradict it (a ratio test against look-alike places).
  double min_dominance = 2.0;
};

struct ComponentLink {
  // The two components, each named by its lowest node id.
  uint64_t component_a = 0, component_b = 0;
  std::vector<std::string> trajectories_a, trajectories_b;  // sorted
  size_t edges = 0;
  size_t consistent = 0;  // the largest mutually consistent set
  size_t runner_up = 0;   // the largest consistent set among the edges that contradict it
  bool merged = false;
  std::string reason;
};

struct MergeGateResult {
  std::vector<uint64_t> merging_edge_ids;  // accepted edges that join two components
  std::vector<uint64_t> held_edge_ids;     // left out of this solve
  std::vector<ComponentLink> links;
};

MergeGateResult GateInterRobotEdges(const graph::PoseGraph& graph, const MergeGateOptions& options);

}  // namespace tether::solver
