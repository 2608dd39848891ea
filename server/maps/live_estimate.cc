#include "server/maps/live_estimate.h"

namespace tether::maps {

namespace {

bool Moved(const Pose3& a, const Pose3& b) {
  return (a.translation - b.translation).norm() > 1e-9 || a.rotation.angularDistance(b.rotation) > 1e-9;
}

}  // namespace

const Pose3* LiveEstimate::Estimate(const graph::PoseGraph& graph, const Poses& solved, uint64_t id) const {
  if (auto it = solved.find(id); it != solved.end()) return &it->second;
  if (auto it = composed_.find(id); it != composed_.end()) return &it->second.pose;
  const graph::Node* n = graph.FindNode(id);
  return n ? &n->T_map_node : nullptr;
}

void LiveEstimate::PlaceNew(const graph::PoseGraph& graph, const Poses& solved, const graph::Node& node) {
  Composed c;
  c.pose = node.T_map_node;
  if (auto it = latest_of_trajectory_.find(node.trajectory); it != latest_of_trajectory_.end()) {
    const graph::Node* previous = graph.FindNode(it->second);
    const Pose3* estimate = Estimate(graph, solved, it->second);
    // The correction the trajectory's latest node received carries over to the new one.
    if (previous && estimate) c.pose = *estimate * previous->T_map_node.Inverse() * node.T_map_node;
  }
  composed_[node.id] = c;
  order_.push_back(node.id);
  latest_of_trajectory_[node.trajectory] = node.id;
}

void LiveEstimate::Reset(const graph::PoseGraph& graph, const Poses& solved) {
  composed_.clear();
  order_.clear();
  attached_.clear();
  latest_of_trajectory_.clear();
  std::vector<graph::Edge> open_edges;
  for (const graph::Edge& e : graph.edges) {
    if (solved.count(e.from_id) && solved.count(e.to_id)) {
      attached_.insert(e.from_id);
      attached_.insert(e.to_id);
    } else {
      open_edges.push_back(e);
    }
  }
  for (const graph::Node& n : graph.nodes) {
    if (solved.count(n.id)) {
      latest_of_trajectory_[n.trajectory] = n.id;
    } else {
      PlaceNew(graph, solved, n);
    }
  }
  Add(graph, solved, {}, open_edges);
}

LiveEstimate::Change LiveEstimate::Add(const graph::PoseGraph& graph, const Poses& solved,
                                       const std::vector<graph::Node>& nodes,
                                       const std::vector<graph::Edge>& edges) {
  Change change;
  for (const graph::Node& n : nodes) {
    PlaceNew(graph, solved, n);
    change.placed.push_back(n.id);
  }
  // A node is free while no edge ties it and no solve placed it: composing it from its
  // first odometry edge is exact.
  const auto free = [&](uint64_t id) { return !attached_.count(id) && !solved.count(id) && composed_.count(id); };
  const auto compose = [&](uint64_t child, uint64_t parent, const Pose3& T_parent_child) {
    Composed& c = composed_[child];
    c.has_parent = true;
    c.parent = parent;
    c.T_parent_node = T_parent_child;
    c.pose = *Estimate(graph, solved, parent) * T_parent_child;
    // After its parent in the order, for Recompose; its earlier entry is skipped there.
    order_.push_back(child);
    change.placed.push_back(child);
  };
  for (const graph::Edge& e : edges) {
    const bool odometry = e.kind == graph::EdgeKind::kOdometry && e.from_id != e.to_id;
    if (odometry && free(e.to_id) && Estimate(graph, solved, e.from_id)) {
      compose(e.to_id, e.from_id, e.T_from_to);
    } else if (odometry && free(e.from_id) && Estimate(graph, solved, e.to_id)) {
      compose(e.from_id, e.to_id, e.T_from_to.Inverse());
    } else {
      change.needs_solve = true;
    }
    attached_.insert(e.from_id);
    attached_.insert(e.to_id);
  }
  return change;
}

std::vector<uint64_t> LiveEstimate::Recompose(const graph::PoseGraph& graph, const Poses& solved,
                                              const std::unordered_map<std::string, uint64_t>& latest_solved) {
  std::vector<uint64_t> moved;
  std::vector<uint64_t> order;
  std::unordered_set<uint64_t> done;
  // Walk backwards to keep each node's last entry only (a node composed from an edge moved
  // behind its parent), then forwards in that order.
  std::vector<uint64_t> last_entries;
  for (auto it = order_.rbegin(); it != order_.rend(); ++it) {
    if (done.insert(*it).second) last_entries.push_back(*it);
  }
  // The trajectory's latest estimated node: the solve covered an earlier revision than any
  // node still composed, so its latest node per trajectory comes before them.
  std::unordered_map<std::string, uint64_t> latest = latest_solved;
  for (auto it = last_entries.rbegin(); it != last_entries.rend(); ++it) {
    const uint64_t id = *it;
    auto c = composed_.find(id);
    if (c == composed_.end()) continue;
    const graph::Node* node = graph.FindNode(id);
    if (solved.count(id) || node == nullptr) {
      composed_.erase(c);
      continue;
    }
    Pose3 pose = node->T_map_node;
    if (c->second.has_parent) {
      pose = *Estimate(graph, solved, c->second.parent) * c->second.T_parent_node;
    } else if (auto l = latest.find(node->trajectory); l != latest.end()) {
      pose = *Estimate(graph, solved, l->second) * graph.FindNode(l->second)->T_map_node.Inverse() * node->T_map_node;
    }
    if (Moved(pose, c->second.pose)) moved.push_back(id);
    c->second.pose = pose;
    latest[node->trajectory] = id;
    order.push_back(id);
  }
  order_ = std::move(order);
  return moved;
}

}  // namespace tether::maps
