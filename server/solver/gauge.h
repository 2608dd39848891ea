#pragma once
// Gauge freedom: a pose graph without priors is defined only up to a rigid motion of each
// connected component. We hold one node per unanchored component constant.

#include <cstdint>
#include <vector>

#include "common/graph/pose_graph.h"

namespace tether::solver {

struct Gauge {
  graph::ComponentInfo components;
  // Node positions held constant: every fixed id, plus, for each component with neither a prior
  // nor a fixed node, its first node.
  std::vector<size_t> constant_nodes;
  std::vector<bool> is_constant;  // by node position
};

Gauge ChooseGauge(const graph::PoseGraph& graph, const std::vector<uint64_t>& fixed_ids);

}  // namespace tether::solver
