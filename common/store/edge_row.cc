#include "common/store/edge_row.h"

#include <cstring>

#include "absl/strings/str_cat.h"

namespace tether::store {

absl::StatusOr<graph::Edge> ReadEdgeRow(const sqlite::Statement& q, int first) {
  graph::Edge e;
  e.id = sqlite::FromSql(q.Int(first));
  e.from_id = sqlite::FromSql(q.Int(first + 1));
  e.to_id = sqlite::FromSql(q.Int(first + 2));
  e.kind = static_cast<graph::EdgeKind>(q.Int(first + 3));
  e.planar = q.Int(first + 4) != 0;
  e.T_from_to = q.PoseAt(first + 5);
  const int dim = e.planar ? 3 : 6;
  if (q.BlobBytes(first + 12) != static_cast<size_t>(dim * dim) * sizeof(double)) {
    return absl::DataLossError(
        absl::StrCat("edge ", e.id, ": stored information has the wrong size"));
  }
  e.information.resize(dim, dim);
  std::memcpy(e.information.data(), q.Blob(first + 12), dim * dim * sizeof(double));
  return e;
}

void BindEdgeRow(sqlite::Statement& q, int first, const graph::Edge& e) {
  q.Bind(first, sqlite::ToSql(e.id)).Bind(first + 1, sqlite::ToSql(e.from_id));
  q.Bind(first + 2, sqlite::ToSql(e.to_id)).Bind(first + 3, int64_t{static_cast<int>(e.kind)});
  q.Bind(first + 4, int64_t{e.planar}).BindPose(first + 5, e.T_from_to);
  q.BindBlob(first + 12, e.information.data(), e.information.size() * sizeof(double));
}

}  // namespace tether::store
