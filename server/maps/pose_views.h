#pragma once
// What a map's record shows of its poses: each node's latest pose, every trajectory's anchor in
// the map (and which trajectories are linked), and the indexes kept with a loaded record.

#include <cstdint>
#include <functional>
#include <map>
#include <string>
#include <unordered_map>
#include <vector>

#include "common/graph/pose_graph.h"
#include "server/maps/live_estimate.h"
#include "server/maps/pose_watch.h"
#include "server/store/sqlite_store.h"

namespace tether::maps {

// Node n's latest pose: optimised where a solve covered it, else composed since.
PoseRecord LatestPose(const store::MapRecord& record, const LiveEstimate& estimate, const graph::Node& n);
// The same for every node, by trajectory and id.
std::vector<PoseRecord> LatestPoses(const store::MapRecord& record, const LiveEstimate& estimate);

// Every trajectory's anchor. `graph`: for the edges (held ones left out) that join
// trajectories; `first_node`: each trajectory's first node as submitted; `solved`: its
// latest solved pose, or null.
std::vector<TrajectoryAnchor> Anchors(const graph::PoseGraph& graph, const std::map<std::string, bool>& trajectories,
                                      const std::map<std::string, graph::Node>& first_node,
                                      const std::vector<uint64_t>& held_edge_ids,
                                      const std::function<const Pose3*(uint64_t)>& solved);
// The anchors of a record's last solve.
std::vector<TrajectoryAnchor> Anchors(const store::MapRecord& record,
                                      const std::map<std::string, graph::Node>& first_node);

// Rebuilds the indexes a map keeps with its record (after loading it).
void IndexRecord(const store::MapRecord& record, std::unordered_map<uint64_t, size_t>* edge_index,
                 std::map<std::string, graph::Node>* first_node);

}  // namespace tether::maps
