#pragma once
// The checks a write to a map passes before it is stored: every node and edge valid, on a
// trajectory and nodes that exist, of the map's kind (planar or 3D); a retry of what is stored
// counted as unchanged, the same id with other content refused. And the live relaxation's
// settings.

#include <cstdint>
#include <map>
#include <string>
#include <unordered_map>
#include <vector>

#include "absl/status/status.h"
#include "common/graph/pose_graph.h"
#include "server/store/sqlite_store.h"

namespace tether::maps {

// Sorts incoming nodes into fresh ones and retries of stored ones; a stored or earlier id with
// other content is ALREADY_EXISTS. `trajectories` is the record's, plus any the same write
// creates.
absl::Status ClassifyNodes(const store::MapRecord& record, const std::map<std::string, bool>& trajectories,
                           std::vector<graph::Node>& incoming, std::vector<graph::Node>* fresh, uint32_t* unchanged);

// The same for edges; `batch_nodes` are nodes written in the same transaction, `edge_index` the
// record's edge ids with their positions.
absl::Status ClassifyEdges(const store::MapRecord& record, const std::unordered_map<uint64_t, size_t>& edge_index,
                           const std::unordered_map<uint64_t, const graph::Node*>& batch_nodes,
                           std::vector<graph::Edge>& incoming, std::vector<graph::Edge>* fresh, uint32_t* unchanged);

// A known robust mode, a non-negative iteration cap, at least one inter-robot link to merge on.
absl::Status ValidateLiveSettings(const store::LiveSettings& live);

}  // namespace tether::maps
