#pragma once
// Relaxation of a pose graph with Ceres (sparse normal Cholesky on SuiteSparse), minimising
// g2o's chi2 = sum_k e_k^T Omega_k e_k. Ceres stays out of this header.

#include <cstdint>
#include <string>
#include <vector>

#include "absl/status/statusor.h"
#include "common/graph/pose_graph.h"
#include "server/solver/merge_gate.h"

namespace tether::solver {

enum class Initialization {
  kNone,      // start from the nodes' current poses
  kOdometry,  // compose measurements along a spanning tree
  kChordal,   // rotation synchronisation, then translations
};

// Robust treatment of loop-closure and inter-robot edges (odometry and priors stay quadratic).
enum class RobustMode {
  kNone,
  kHuber,   // Huber loss on each edge's whitened residual norm, threshold sqrt(chi2 threshold)
  kCauchy,  // Cauchy loss with the same scale
  kGnc,     // Graduated Non-Convexity with Geman-McClure (Yang et al., RA-L 2020)
  kPcmGnc,  // pairwise-consistency filter (pairwise_consistency.h), then GNC on what is left
};

struct OptimizerOptions {
  Initialization initialization = Initialization::kNone;
  int max_iterations = 100;
  int num_threads = 2;
  // Relative decrease of the cost below which the solve has converged: Ceres' own default,
  // and the measure g2o's times in ../shared/BASELINES.md stop at. Near the minimum the steps
  // converge quadratically, so what is left is far below it (docs/tuning.md, "Solver").
  double function_tolerance = 1e-6;
  // GNC's steps before the last (mu > 1) stop at this relative decrease: their weights are
  // re-fitted at the next step anyway, and the last converges at function_tolerance.
  double gnc_step_function_tolerance = 1e-4;
  double gradient_tolerance = 1e-12;
  double parameter_tolerance = 1e-12;
  // Levenberg-Marquardt starts with damping 1 / radius. From a chordal start the problem is
  // nearly linear and undamped Gauss-Newton steps are accepted: a large radius cuts the
  // iterations from ~10 to ~4 on the standard benchmarks; rejected steps still shrink it.
  double initial_trust_region_radius = 1e10;
  std::vector<uint64_t> fixed_ids;  // held constant in addition to the gauge choice
  bool keep_solver_report = false;  // fill OptimizeSummary::solver_report (Ceres' full report)
  RobustMode robust = RobustMode::kNone;
  // An edge whose chi2 e^T Omega e exceeds this is an outlier; 0: the 95 % quantile of the
  // chi-squared distribution with the edge's dimension (7.81 for 3, 12.59 for 6).
  double robust_chi2_threshold = 0.0;
  // GNC's last word, at the inliers' optimum: an edge beyond this is an outlier; 0: the 99.9 %
  // quantile (16.27 for 3 dof, 22.46 for 6).
  double outlier_chi2_threshold = 0.0;
  // Inter-robot edges join separate components (robots, merged maps) only through this gate
  // (merge_gate.h): each component is solved alone, the gate judges the links on those
  // solutions, merged components are placed by their links and solved together; held edges
  // stay out. min_links <= 1 turns it off.
  MergeGateOptions merge_gate;
};

struct OptimizeSummary {
  size_t nodes = 0;
  size_t edges = 0;
  int components = 0;
  double initial_chi2 = 0.0;  // at the start of the local solve, after initialisation
  double final_chi2 = 0.0;
  int iterations = 0;
  double init_seconds = 0.0;
  double solve_seconds = 0.0;
  bool converged = false;
  std::string termination;
  std::string solver_report;
  // Robust modes: edges judged outliers at the solution (chi2 above the threshold), and the
  // chi2 of the other edges.
  std::vector<uint64_t> rejected_edge_ids;
  double inlier_chi2 = 0.0;
  int gnc_steps = 0;
  size_t pairwise_rejected = 0;  // kPcmGnc: of rejected_edge_ids, those the filter removed
  // kPcmGnc: of rejected_edge_ids, loop closures the filter could not check that the rest
  // predicts beyond the family-wise bound (kept out of GNC; the rounds may take them back).
  size_t prediction_rejected = 0;
  // kPcmGnc: the variance factor GNC judged the loop closures on: 1 (their stated information)
  // unless the pairwise filter found them far more precise than stated (its bound squared).
  double loop_closure_scale = 1.0;
  // Where a robust solve spends its time (wall clock): the pairwise filter and the prediction
  // of the isolated loop closures (kPcmGnc; before the initialisation, outside init_seconds and
  // solve_seconds), GNC's steps, and the final rounds (each a relaxation of the inliers with
  // the tests at its optimum).
  double filter_seconds = 0.0;
  double prediction_seconds = 0.0;
  double gnc_seconds = 0.0;
  double rounds_seconds = 0.0;
  int rounds = 0;
  // The merge gate: inter-robot edges left out, and each pair of components they join.
  std::vector<uint64_t> held_edge_ids;
  std::vector<ComponentLink> merges;
};

// Every edge names existing nodes of its own dimension (planar edges join planar nodes).
absl::Status ValidateForSolve(const graph::PoseGraph& graph);

// chi2 of the graph at its nodes' current poses, with g2o's error definitions.
double Chi2(const graph::PoseGraph& graph);

// The likelihood-ratio statistic of one edge of a relaxed graph: chi2 of `solved` (at its
// optimum) minus chi2 of the graph without the edge, relaxed from there without robustness.
// For a linear problem it equals the edge's standardised error; for a loop closure that bends
// a weakly constrained region to fit it is much larger.
absl::StatusOr<double> LeaveOneOutChi2Rise(const graph::PoseGraph& solved, uint64_t edge_id,
                                           const OptimizerOptions& options);

// Initialises (per options) and relaxes the graph, writing the result into each node's
// T_map_node. Non-convergence is reported in the summary, not as an error.
absl::StatusOr<OptimizeSummary> Optimize(graph::PoseGraph* graph, const OptimizerOptions& options);

}  // namespace tether::solver
