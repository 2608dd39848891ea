#pragma once
// The best current pose of every node of a map between solves. A node added after the last
// solve is placed by composition: from the node its first odometry edge ties it to
// (T_map_b = T_map_a * T_ab), or, before it has an edge, by its trajectory's latest
// correction (T_map_n = T_map_p * T_submitted_p^-1 * T_submitted_n for the trajectory's latest
// estimated node p). Composition along a tree edge is exact: it is what a solve would give
// that node. Only an edge that closes a cycle or joins two connected parts (a loop closure,
// an inter-robot link, a prior, an odometry edge between nodes already tied) changes the
// solution elsewhere and needs a solve. Not thread-safe: the map's mutex guards it.

#include <cstdint>
#include <string>
#include <unordered_map>
#include <unordered_set>
#include <vector>

#include "common/graph/pose_graph.h"

namespace tether::maps {

class LiveEstimate {
 public:
  using Poses = std::unordered_map<uint64_t, Pose3>;

  // Rebuilt for `graph` whose solved poses are `solved` (every other node is composed).
  void Reset(const graph::PoseGraph& graph, const Poses& solved);

  struct Change {
    std::vector<uint64_t> placed;  // nodes whose estimate was set or moved
    bool needs_solve = false;
  };
  // `nodes` and `edges` were just added to `graph` (already in it).
  Change Add(const graph::PoseGraph& graph, const Poses& solved, const std::vector<graph::Node>& nodes,
             const std::vector<graph::Edge>& edges);

  // After a solve whose poses are now in `solved`: the composed nodes it covered are dropped,
  // the others (added while it ran) are composed again from its poses. `latest_solved`: each
  // trajectory's latest node in the solve. Returns the nodes that moved.
  std::vector<uint64_t> Recompose(const graph::PoseGraph& graph, const Poses& solved,
                                  const std::unordered_map<std::string, uint64_t>& latest_solved);

  // Solved pose, else composed, else the node's submitted pose; nullptr for an unknown node.
  const Pose3* Estimate(const graph::PoseGraph& graph, const Poses& solved, uint64_t id) const;
  size_t composed_count() const { return composed_.size(); }

 private:
  struct Composed {
    bool has_parent = false;
    uint64_t parent = 0;
    Pose3 T_parent_node;
    Pose3 pose;
  };
  void PlaceNew(const graph::PoseGraph& graph, const Poses& solved, const graph::Node& node);

  std::unordered_map<uint64_t, Composed> composed_;
  std::vector<uint64_t> order_;  // composed node ids, parents before children
  std::unordered_set<uint64_t> attached_;  // nodes with at least one edge
  std::unordered_map<std::string, uint64_t> latest_of_trajectory_;  // by addition
};

}  // namespace tether::maps
