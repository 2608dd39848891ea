#include "common/graph/pose_graph.h"

#include <cctype>
#include <cmath>
#include <numeric>

#include <Eigen/Cholesky>

#include "absl/strings/str_cat.h"

namespace tether::graph {

std::string_view EdgeKindName(EdgeKind kind) {
  switch (kind) {
    case EdgeKind::kOdometry:
      return "odometry";
    case EdgeKind::kLoop:
      return "loop";
    case EdgeKind::kInterRobot:
      return "inter_robot";
    case EdgeKind::kPrior:
      return "prior";
  }
  return "unknown";
}

bool SameContent(const Node& a, const Node& b) {
  return a.id == b.id && a.trajectory == b.trajectory && a.stamp_ns == b.stamp_ns &&
         a.planar == b.planar && a.T_map_node == b.T_map_node;
}

bool SameContent(const Edge& a, const Edge& b) {
  return a.id == b.id && a.from_id == b.from_id && a.to_id == b.to_id && a.kind == b.kind &&
         a.planar == b.planar && a.T_from_to == b.T_from_to &&
         a.information.rows() == b.information.rows() &&
         a.information.cols() == b.information.cols() && a.information == b.information;
}

void PoseGraph::AddNode(Node node) {
  node_index[node.id] = nodes.size();
  nodes.push_back(std::move(node));
}

const Node* PoseGraph::FindNode(uint64_t id) const {
  auto it = node_index.find(id);
  return it == node_index.end() ? nullptr : &nodes[it->second];
}

void PoseGraph::RebuildIndex() {
  node_index.clear();
  node_index.reserve(nodes.size());
  for (size_t i = 0; i < nodes.size(); ++i) node_index[nodes[i].id] = i;
}

bool PoseGraph::planar() const {
  for (const Node& n : nodes)
    if (!n.planar) return false;
  return !nodes.empty();
}

absl::Status ValidateNodeContent(const Node& node) {
  if (!node.T_map_node.translation.allFinite() || !node.T_map_node.rotation.coeffs().allFinite()) {
    return absl::InvalidArgumentError(absl::StrCat("node ", node.id, ": pose is not finite"));
  }
  if (std::abs(node.T_map_node.rotation.norm() - 1.0) > 1e-6) {
    return absl::InvalidArgumentError(
        absl::StrCat("node ", node.id, ": rotation quaternion is not unit length"));
  }
  if (node.planar) {
    const Eigen::Quaterniond& q = node.T_map_node.rotation;
    if (node.T_map_node.translation.z() != 0.0 || std::abs(q.x()) > 1e-9 ||
        std::abs(q.y()) > 1e-9) {
      return absl::InvalidArgumentError(absl::StrCat(
          "node ", node.id, ": planar node must have z = 0 and a rotation about z only"));
    }
  }
  return absl::OkStatus();
}

absl::Status ValidateEdgeContent(const Edge& edge) {
  const auto fail = [&](const std::string& why) {
    return absl::InvalidArgumentError(absl::StrCat("edge ", edge.id, " (", edge.from_id, " -> ",
                                                   edge.to_id, "): ", why));
  };
  if (edge.kind != EdgeKind::kPrior && edge.from_id == edge.to_id) {
    return fail("self-edge; only a prior edge may name the same node twice");
  }
  if (edge.kind == EdgeKind::kPrior && edge.from_id != edge.to_id) {
    return fail("a prior edge must have from == to (it measures T_map_node)");
  }
  if (!edge.T_from_to.translation.allFinite() || !edge.T_from_to.rotation.coeffs().allFinite()) {
    return fail("measurement is not finite");
  }
  if (std::abs(edge.T_from_to.rotation.norm() - 1.0) > 1e-6) {
    return fail("measurement quaternion is not unit length");
  }
  if (edge.planar) {
    const Eigen::Quaterniond& q = edge.T_from_to.rotation;
    if (edge.T_from_to.translation.z() != 0.0 || std::abs(q.x()) > 1e-9 ||
        std::abs(q.y()) > 1e-9) {
      return fail("a planar measurement must have z = 0 and a rotation about z only");
    }
  }
  const int dim = edge.planar ? 3 : 6;
  if (edge.information.rows() != dim || edge.information.cols() != dim) {
    return fail(absl::StrCat("information must be ", dim, "x", dim, " for a ",
                             edge.planar ? "planar" : "3D", " edge"));
  }
  if (!edge.information.allFinite()) return fail("information is not finite");
  const double scale = edge.information.cwiseAbs().maxCoeff();
  if ((edge.information - edge.information.transpose()).cwiseAbs().maxCoeff() > 1e-9 * scale) {
    return fail("information is not symmetric");
  }
  Eigen::LLT<Eigen::MatrixXd> llt(edge.information);
  if (llt.info() != Eigen::Success || scale == 0.0) {
    return fail("information is not positive definite");
  }
  return absl::OkStatus();
}

namespace {
int FindRoot(std::vector<int>& parent, int i) {
  while (parent[i] != i) {
    parent[i] = parent[parent[i]];
    i = parent[i];
  }
  return i;
}
}  // namespace

ComponentInfo ConnectedComponents(const PoseGraph& graph) {
  const int n = static_cast<int>(graph.nodes.size());
  std::vector<int> parent(n);
  std::iota(parent.begin(), parent.end(), 0);
  for (const Edge& e : graph.edges) {
    const int a = FindRoot(parent, static_cast<int>(graph.node_index.at(e.from_id)));
    const int b = FindRoot(parent, static_cast<int>(graph.node_index.at(e.to_id)));
    if (a != b) parent[a] = b;
  }
  ComponentInfo info;
  info.component_of_node.assign(n, -1);
  std::vector<int> label(n, -1);
  for (int i = 0; i < n; ++i) {
    const int root = FindRoot(parent, i);
    if (label[root] < 0) label[root] = info.count++;
    info.component_of_node[i] = label[root];
  }
  info.anchored.assign(info.count, false);
  for (const Edge& e : graph.edges) {
    if (e.kind == EdgeKind::kPrior) {
      info.anchored[info.component_of_node[graph.node_index.at(e.from_id)]] = true;
    }
  }
  return info;
}

absl::Status ValidateMapName(const std::string& name) {
  if (name.empty() || name.size() > 128) {
    return absl::InvalidArgumentError("map name must have 1 to 128 characters");
  }
  for (char c : name) {
    if (!(std::isalnum(static_cast<unsigned char>(c)) || c == '_' || c == '-' || c == '.')) {
      return absl::InvalidArgumentError(
          absl::StrCat("map name '", name, "' may only contain letters, digits, '_', '-', '.'"));
    }
  }
  return absl::OkStatus();
}

absl::Status ValidateTrajectoryName(const std::string& name) {
  if (name.empty() || name.size() > 128) {
    return absl::InvalidArgumentError("trajectory name must have 1 to 128 characters");
  }
  for (char c : name) {
    if (!std::isprint(static_cast<unsigned char>(c))) {
      return absl::InvalidArgumentError("trajectory name must be printable");
    }
  }
  return absl::OkStatus();
}

}  // namespace tether::graph
