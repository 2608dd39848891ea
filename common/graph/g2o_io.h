#pragma once
// Reader and writer for g2o's text format: VERTEX_SE2, EDGE_SE2, VERTEX_SE3:QUAT,
// EDGE_SE3:QUAT and FIX. Information values are g2o's upper triangle, row by row, in
// [translation; rotation] order; SE3:QUAT quaternions are (qx, qy, qz, qw).

#include <cstdint>
#include <string>
#include <string_view>
#include <vector>

#include "absl/status/statusor.h"
#include "common/graph/pose_graph.h"

namespace tether::graph {

enum class InformationPolicy {
  kRefuse,  // an information matrix that is not positive definite fails the whole read
  kRepair,  // project each such matrix to the nearest positive-definite one and count it
  kKeep,    // keep matrices as they are (callers that replace them, e.g. isotropic weights)
};

struct G2oReadOptions {
  std::string trajectory = "default";
  InformationPolicy information_policy = InformationPolicy::kRefuse;
};

struct G2oReadReport {
  size_t vertices = 0;
  size_t edges = 0;
  size_t nodes_without_vertex = 0;  // ids seen only in edges: no initial guess in the file
  size_t duplicate_edges = 0;       // edges repeating an earlier (from, to) pair; all are kept
  size_t non_positive_definite = 0;
  size_t repaired_information = 0;
  std::vector<std::string> problems;  // first few non-PD matrices, "line N: ..."
};

struct G2oGraph {
  PoseGraph graph;                     // node poses are the file's vertices (identity if absent)
  std::vector<bool> has_initial_pose;  // by node position
  std::vector<uint64_t> fixed_ids;     // FIX lines
  G2oReadReport report;
};

// Parses g2o text. Errors are InvalidArgument naming `source` and the line.
absl::StatusOr<G2oGraph> ReadG2o(std::string_view text, std::string_view source,
                                 const G2oReadOptions& options = {});
absl::StatusOr<G2oGraph> ReadG2oFile(const std::string& path, const G2oReadOptions& options = {});

// Writes nodes (with their T_map_node) and edges in g2o text; planar graphs as SE2.
std::string WriteG2o(const PoseGraph& graph);

// Trajectory formats: TUM "stamp_s x y z qx qy qz qw" and KITTI "r11 r12 r13 tx ... r33 tz",
// one line per node in node order.
std::string WriteTum(const std::vector<Node>& nodes);
std::string WriteKitti(const std::vector<Node>& nodes);

// Open3D's PoseGraph JSON (open3d.io.read_pose_graph): nodes in node order (their index is the
// Open3D node id; "tether_node_ids" lists our ids), pose = T_map_node as a column-major 4x4;
// each edge (from, to, T_from_to) becomes source = to, target = from, transformation =
// T_from_to (Open3D's edge maps source coordinates into the target frame), information
// reordered to Open3D's [rotation; translation], loop and inter-robot edges "uncertain".
// Planar edges pin z, roll and pitch with information 1e6; priors (unary) are left out.
std::string WriteOpen3dPoseGraph(const PoseGraph& graph);

absl::StatusOr<std::string> ReadTextFile(const std::string& path);
absl::Status WriteTextFile(const std::string& path, std::string_view text);

}  // namespace tether::graph
