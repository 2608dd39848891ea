#include "server/maps/pose_views.h"

#include <algorithm>
#include <unordered_set>

namespace tether::maps {

using graph::Node;

PoseRecord LatestPose(const store::MapRecord& record, const LiveEstimate& estimate, const Node& n) {
  return {n.id, n.trajectory, n.stamp_ns, *estimate.Estimate(record.graph, record.optimized, n.id),
          record.optimized.count(n.id) > 0};
}

std::vector<PoseRecord> LatestPoses(const store::MapRecord& record, const LiveEstimate& estimate) {
  std::vector<PoseRecord> poses;
  poses.reserve(record.graph.nodes.size());
  for (const Node& n : record.graph.nodes) {
    poses.push_back(LatestPose(record, estimate, n));
  }
  std::sort(poses.begin(), poses.end(), [](const PoseRecord& a, const PoseRecord& b) {
    return a.trajectory != b.trajectory ? a.trajectory < b.trajectory : a.id < b.id;
  });
  return poses;
}

std::vector<TrajectoryAnchor> Anchors(const graph::PoseGraph& graph, const std::map<std::string, bool>& trajectories,
                                      const std::map<std::string, Node>& first_node,
                                      const std::vector<uint64_t>& held_edge_ids,
                                      const std::function<const Pose3*(uint64_t)>& solved) {
  const std::unordered_set<uint64_t> held(held_edge_ids.begin(), held_edge_ids.end());
  std::map<std::string, std::string> parent;
  for (const auto& [name, planar] : trajectories) parent[name] = name;
  const std::function<std::string(const std::string&)> find = [&](const std::string& x) {
    return parent[x] == x ? x : parent[x] = find(parent[x]);
  };
  for (const graph::Edge& e : graph.edges) {
    if (held.count(e.id)) continue;
    const Node* a = graph.FindNode(e.from_id);
    const Node* b = graph.FindNode(e.to_id);
    if (a && b && a->trajectory != b->trajectory) parent[find(a->trajectory)] = find(b->trajectory);
  }
  std::map<std::string, std::vector<std::string>> groups;
  for (const auto& [name, planar] : trajectories) groups[find(name)].push_back(name);
  std::vector<TrajectoryAnchor> anchors;
  for (const auto& [name, planar] : trajectories) {
    TrajectoryAnchor a;
    a.trajectory = name;
    a.linked = groups[find(name)];
    if (auto it = first_node.find(name); it != first_node.end()) {
      if (const Pose3* pose = solved(it->second.id)) a.T_map_odom = *pose * it->second.T_map_node.Inverse();
    }
    anchors.push_back(std::move(a));
  }
  return anchors;
}

std::vector<TrajectoryAnchor> Anchors(const store::MapRecord& record, const std::map<std::string, Node>& first_node) {
  return Anchors(record.graph, record.trajectories, first_node, record.last_optimization.held_edge_ids,
                 [&](uint64_t id) -> const Pose3* {
                   auto it = record.optimized.find(id);
                   return it == record.optimized.end() ? nullptr : &it->second;
                 });
}

void IndexRecord(const store::MapRecord& record, std::unordered_map<uint64_t, size_t>* edge_index,
                 std::map<std::string, Node>* first_node) {
  edge_index->clear();
  for (size_t i = 0; i < record.graph.edges.size(); ++i) edge_index->emplace(record.graph.edges[i].id, i);
  first_node->clear();
  for (const Node& n : record.graph.nodes) {
    auto [it, inserted] = first_node->emplace(n.trajectory, n);
    if (!inserted && n.id < it->second.id) it->second = n;
  }
}

}  // namespace tether::maps
