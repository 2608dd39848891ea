#pragma once
// Edges as rows, shared by the backend's and the frontend's stores: the columns
// id, from_id, to_id, kind, planar, x, y, z, qx, qy, qz, qw, information (13 in a row).

#include "absl/status/statusor.h"
#include "common/graph/pose_graph.h"
#include "common/store/sqlite_db.h"

namespace tether::store {

// Reads the 13 edge columns starting at `first`.
absl::StatusOr<graph::Edge> ReadEdgeRow(const sqlite::Statement& q, int first);
// Binds the 13 edge columns starting at `first`.
void BindEdgeRow(sqlite::Statement& q, int first, const graph::Edge& e);

}  // namespace tether::store
