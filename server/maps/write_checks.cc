#include "server/maps/write_checks.h"

#include "absl/strings/str_cat.h"
#include "server/solver/optimizer.h"

namespace tether::maps {

using graph::Edge;
using graph::Node;

absl::Status ClassifyNodes(const store::MapRecord& record,
                           const std::map<std::string, bool>& trajectories,
                           std::vector<Node>& incoming, std::vector<Node>* fresh,
                           uint32_t* unchanged) {
  std::unordered_map<uint64_t, size_t> in_batch;
  for (Node& n : incoming) {
    auto traj = trajectories.find(n.trajectory);
    if (traj == trajectories.end()) {
      return absl::FailedPreconditionError(absl::StrCat(
          "node ", n.id, ": trajectory '", n.trajectory, "' does not exist in map '",
          record.name, "' (add it with AddTrajectory first)"));
    }
    n.planar = traj->second;
    if (auto s = graph::ValidateNodeContent(n); !s.ok()) return s;
    if (const Node* stored = record.graph.FindNode(n.id)) {
      if (!graph::SameContent(*stored, n)) {
        return absl::AlreadyExistsError(
            absl::StrCat("node ", n.id, " already exists with different content"));
      }
      ++*unchanged;
      continue;
    }
    auto [it, inserted] = in_batch.emplace(n.id, fresh->size());
    if (!inserted) {
      if (!graph::SameContent((*fresh)[it->second], n)) {
        return absl::AlreadyExistsError(
            absl::StrCat("node ", n.id, " appears twice in the request with different content"));
      }
      ++*unchanged;
      continue;
    }
    fresh->push_back(n);
  }
  return absl::OkStatus();
}

absl::Status ClassifyEdges(const store::MapRecord& record, const std::unordered_map<uint64_t, size_t>& edge_index,
                           const std::unordered_map<uint64_t, const Node*>& batch_nodes,
                           std::vector<Edge>& incoming, std::vector<Edge>* fresh,
                           uint32_t* unchanged) {
  std::unordered_map<uint64_t, size_t> in_batch;
  const auto find_node = [&](uint64_t id) -> const Node* {
    if (const Node* n = record.graph.FindNode(id)) return n;
    auto it = batch_nodes.find(id);
    return it == batch_nodes.end() ? nullptr : it->second;
  };
  for (Edge& e : incoming) {
    e.planar = e.information.rows() == 3;
    if (auto s = graph::ValidateEdgeContent(e); !s.ok()) return s;
    for (uint64_t endpoint : {e.from_id, e.to_id}) {
      const Node* n = find_node(endpoint);
      if (!n) {
        return absl::FailedPreconditionError(absl::StrCat(
            "edge ", e.id, ": node ", endpoint, " does not exist in map '", record.name, "'"));
      }
      if (n->planar != e.planar) {
        return absl::InvalidArgumentError(absl::StrCat(
            "edge ", e.id, ": node ", endpoint, " is ", n->planar ? "planar" : "3D",
            ", so the information must be ", n->planar ? "3x3" : "6x6"));
      }
    }
    auto stored = edge_index.find(e.id);
    if (stored != edge_index.end()) {
      if (!graph::SameContent(record.graph.edges[stored->second], e)) {
        return absl::AlreadyExistsError(
            absl::StrCat("edge ", e.id, " already exists with different content"));
      }
      ++*unchanged;
      continue;
    }
    auto [it, inserted] = in_batch.emplace(e.id, fresh->size());
    if (!inserted) {
      if (!graph::SameContent((*fresh)[it->second], e)) {
        return absl::AlreadyExistsError(
            absl::StrCat("edge ", e.id, " appears twice in the request with different content"));
      }
      ++*unchanged;
      continue;
    }
    fresh->push_back(e);
  }
  return absl::OkStatus();
}

absl::Status ValidateLiveSettings(const store::LiveSettings& live) {
  if (live.robust < 0 || live.robust > static_cast<int>(solver::RobustMode::kPcmGnc)) {
    return absl::InvalidArgumentError(absl::StrCat("live relaxation: unknown robust mode ", live.robust));
  }
  if (live.max_iterations < 0) return absl::InvalidArgumentError("live relaxation: max_iterations < 0");
  if (live.min_inter_robot_links < 1) {
    return absl::InvalidArgumentError("live relaxation: min_inter_robot_links must be at least 1");
  }
  return absl::OkStatus();
}

}  // namespace tether::maps
