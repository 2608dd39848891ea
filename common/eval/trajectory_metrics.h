#pragma once
// The standard SLAM accuracy metrics on stamped trajectories:
//  - ATE: position errors after the rigid (or similarity) motion that best aligns the estimate
//    to the ground truth (Umeyama 1991), in SE(3) or, for planar runs, SE(2);
//  - RPE, KITTI style: relative pose error over path segments of fixed lengths, translation in
//    percent of the length and rotation in degrees per 100 m (Geiger et al., CVPR 2012);
//  - the Freiburg relations metric (Kuemmerle et al., Autonomous Robots 2009);
//  - the same ATE of pose-graph nodes matched by id, and the NEES of a graph's edges.

#include <cstddef>
#include <cstdint>
#include <string>
#include <unordered_map>
#include <vector>

#include "absl/status/statusor.h"
#include "common/graph/pose_graph.h"
#include "common/io/trajectory_io.h"

namespace tether::eval {

struct Statistics {
  double rmse = 0.0, mean = 0.0, median = 0.0, std_dev = 0.0, max = 0.0;
  double p90 = 0.0;  // 90th percentile (nearest rank)
  size_t count = 0;
};
Statistics Summarize(std::vector<double> values);

// Matching by time needs distinct stamps. Real recordings repeat some (sensor clocks jitter),
// and the poses at one stamp cannot be told apart by time: the first of each is kept, the
// others removed. Returns how many were removed.
size_t KeepFirstPoseAtEachStamp(io::Trajectory* trajectory);

// Pairs (estimate index, ground-truth index) whose stamps are nearest neighbours within
// tolerance_s; estimate poses without a partner are counted.
struct Association {
  std::vector<std::pair<size_t, size_t>> pairs;
  size_t unmatched = 0;
};
Association AssociateByStamp(const io::Trajectory& estimate, const io::Trajectory& truth,
                             double tolerance_s);

struct AlignOptions {
  bool planar = false;      // SE(2) / Sim(2) about z instead of SE(3) / Sim(3)
  bool with_scale = false;  // similarity alignment (monocular-style estimates)
};

struct AteResult {
  Statistics translation_m;
  Statistics rotation_deg;
  Pose3 T_truth_estimate;  // the alignment applied to the estimate
  double scale = 1.0;
  size_t matched = 0;
  size_t unmatched = 0;
};
absl::StatusOr<AteResult> ComputeAte(const io::Trajectory& estimate, const io::Trajectory& truth,
                                     const Association& association, const AlignOptions& options);

struct RpeSegment {
  double length_m = 0.0;
  size_t count = 0;
  double translation_percent = 0.0;  // mean over the segments of this length
  double rotation_deg_per_100m = 0.0;
};
struct RpeResult {
  std::vector<RpeSegment> by_length;
  double translation_percent = 0.0;  // mean over every segment of every length
  double rotation_deg_per_100m = 0.0;
  size_t segments = 0;
};
// Segments start every `stride` matched poses; lengths are measured along the ground truth.
RpeResult ComputeKittiRpe(const io::Trajectory& estimate, const io::Trajectory& truth,
                          const Association& association, const std::vector<double>& lengths_m,
                          size_t stride = 10);

struct RelationsResult {
  Statistics translation_m;
  Statistics rotation_deg;
  size_t matched = 0;
  size_t total = 0;
};
// For each relation, the estimate's poses nearest to t1 and t2 (within tolerance_s) give
// delta = [x y z roll pitch yaw](est^-1(t1) est(t2)) - the same of the truth, angles wrapped;
// the errors are |delta_xyz| in metres and |delta_rpy| in degrees.
RelationsResult ComputeRelationsError(const io::Trajectory& estimate,
                                      const std::vector<io::Relation>& relations,
                                      double tolerance_s = 0.1);

// Pose errors of a pose graph against ground truth, nodes matched by id.
struct TrajectoryError {
  size_t matched = 0;
  size_t unmatched = 0;  // estimate nodes whose id the truth lacks
  double rmse_translation_m = 0.0;
  double max_translation_m = 0.0;
  double rmse_rotation_deg = 0.0;
  double max_rotation_deg = 0.0;
};

// ATE of a pose graph's nodes against the truth's nodes of the same ids (ComputeAte, SE(3)).
absl::StatusOr<TrajectoryError> CompareToTruth(const graph::PoseGraph& estimate, const graph::PoseGraph& truth);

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
EdgeConsistency EdgeNees(const graph::PoseGraph& graph,
                         const std::unordered_map<uint64_t, Pose3>& true_T_map_node);

}  // namespace tether::eval
