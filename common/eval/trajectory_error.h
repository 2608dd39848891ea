#pragma once
// Pose errors of an estimate against ground truth, matched by node id, after the rigid motion
// that best aligns the estimate's positions to the truth (Umeyama 1991, without scale).

#include <cstddef>
#include <cstdint>
#include <unordered_map>

#include "absl/status/statusor.h"
#include "common/graph/pose_graph.h"

namespace tether::graph {

struct TrajectoryError {
  size_t matched = 0;
  size_t unmatched = 0;  // estimate nodes whose id the truth lacks
  double rmse_translation_m = 0.0;
  double max_translation_m = 0.0;
  double rmse_rotation_deg = 0.0;
  double max_rotation_deg = 0.0;
};

absl::StatusOr<TrajectoryError> CompareToTruth(const PoseGraph& estimate, const PoseGraph& truth);

// Consistency of the edges' information matrices with their actual errors: the normalised
// estimation error squared e^T Omega e of each edge, e the g2o error of its measurement against
// the true relative pose (EDGE_SE3:QUAT [t; vec(q)], EDGE_SE2 [t; yaw]). For calibrated
// information and Gaussian errors it follows chi2 with dof = 6 (3 for planar edges): a mean
// near dof means honest matrices, far above means overconfident ones.
struct EdgeConsistency {
  size_t edges = 0;
  int dof = 0;
  double mean_nees = 0.0;
  double median_nees = 0.0;
  double fraction_within_95 = 0.0;  // edges whose NEES is below the chi2(dof) 95 % quantile
};

// Edges whose endpoints both have a true pose (by node id) count; the others are skipped.
EdgeConsistency EdgeNees(const PoseGraph& graph,
                         const std::unordered_map<uint64_t, Pose3>& true_T_map_node);

}  // namespace tether::graph
