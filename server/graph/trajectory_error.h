#pragma once
// Pose errors of an estimate against ground truth, matched by node id, after the rigid motion
// that best aligns the estimate's positions to the truth (Umeyama 1991, without scale).

#include <cstddef>

#include "absl/status/statusor.h"
#include "server/graph/pose_graph.h"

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

}  // namespace tether::graph
