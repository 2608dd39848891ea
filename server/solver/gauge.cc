#include "server/solver/gauge.h"

namespace tether::solver {

Gauge ChooseGauge(const graph::PoseGraph& graph, const std::vector<uint64_t>& fixed_ids) {
  Gauge gauge;
  gauge.components = graph::ConnectedComponents(graph);
  gauge.is_constant.assign(graph.nodes.size(), false);
  std::vector<bool> held(gauge.components.count, false);
  for (int c = 0; c < gauge.components.count; ++c) held[c] = gauge.components.anchored[c];
  for (const uint64_t id : fixed_ids) {
    auto it = graph.node_index.find(id);
    if (it == graph.node_index.end() || gauge.is_constant[it->second]) continue;
    gauge.is_constant[it->second] = true;
    gauge.constant_nodes.push_back(it->second);
    held[gauge.components.component_of_node[it->second]] = true;
  }
  for (size_t i = 0; i < graph.nodes.size(); ++i) {
    const int c = gauge.components.component_of_node[i];
    if (!held[c]) {
      held[c] = true;
      gauge.is_constant[i] = true;
      gauge.constant_nodes.push_back(i);
    }
  }
  return gauge;
}

}  // namespace tether::solver
