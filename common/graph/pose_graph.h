#pragma once
// The pose-graph data model of one map: nodes are keyframe poses T_map_node, edges are relative
// measurements T_from_to with an information matrix in [translation; rotation] order.
// A planar node or edge uses SE(2) with a 3x3 information matrix over (x, y, yaw).

#include <cstdint>
#include <string>
#include <string_view>
#include <unordered_map>
#include <vector>

#include <Eigen/Core>

#include "absl/status/status.h"
#include "common/geometry.h"

namespace tether::graph {

enum class EdgeKind : int { kOdometry = 1, kLoop = 2, kInterRobot = 3, kPrior = 4 };

std::string_view EdgeKindName(EdgeKind kind);

struct Node {
  uint64_t id = 0;
  std::string trajectory;  // the trajectory (robot or session) the node belongs to
  int64_t stamp_ns = 0;
  bool planar = false;
  Pose3 T_map_node;  // initial guess, or the optimised pose when stored as a result
};

// A relative measurement between two nodes. A prior edge (kind kPrior) has from_id == to_id and
// measures T_map_node of that node directly.
struct Edge {
  uint64_t id = 0;
  uint64_t from_id = 0;
  uint64_t to_id = 0;
  EdgeKind kind = EdgeKind::kOdometry;
  bool planar = false;
  Pose3 T_from_to;
  // 6x6 for SE(3), 3x3 for planar edges (x, y, yaw). Symmetric positive definite.
  Eigen::MatrixXd information;
};

bool SameContent(const Node& a, const Node& b);
bool SameContent(const Edge& a, const Edge& b);

// Nodes and edges of one graph, with an index from node id to position.
struct PoseGraph {
  std::vector<Node> nodes;
  std::vector<Edge> edges;
  std::unordered_map<uint64_t, size_t> node_index;

  void AddNode(Node node);  // caller guarantees a fresh id
  const Node* FindNode(uint64_t id) const;
  void RebuildIndex();
  bool planar() const;  // true when every node is planar
};

// Checks one edge's own content: finite measurement, information of the right size, symmetric
// and positive definite, no self-edge unless it is a prior. Returns InvalidArgument with a reason.
absl::Status ValidateEdgeContent(const Edge& edge);
// Checks a node's own content: finite pose; a planar node has z = 0 and a rotation about z.
absl::Status ValidateNodeContent(const Node& node);

// Number of connected components (union-find over edges); prior edges anchor their component.
struct ComponentInfo {
  std::vector<int> component_of_node;  // by node position
  int count = 0;
  std::vector<bool> anchored;  // by component: has a prior edge
};
ComponentInfo ConnectedComponents(const PoseGraph& graph);

// Map names: 1-128 characters of [A-Za-z0-9_.-]. Trajectory names: 1-128 printable characters.
absl::Status ValidateMapName(const std::string& name);
absl::Status ValidateTrajectoryName(const std::string& name);

}  // namespace tether::graph
