#pragma once
// How well the rest of a graph predicts an edge it does not contain: the Mahalanobis distance
// of the edge's error at the current poses, with the poses' own uncertainty added to the
// edge's (the innovation test of a Kalman filter, d2 = r^T (I + J P J^T)^-1 r for the whitened
// error r, its Jacobian J and the covariance P of the two poses). A true loop closure that
// does not fit a drifted optimum is still predicted within the bound when the drift is what
// the graph's uncertainty allows; a false one is not.
//
// This header includes no Ceres.

#include <cstddef>
#include <vector>

#include "absl/status/statusor.h"
#include "common/graph/pose_graph.h"

namespace tether::solver {

// `graph`'s poses are the optimum of the edges whose positions `in_problem` lists;
// `constant_nodes` is that problem's gauge. For each position in `tested` (between edges,
// normally outside the problem), d2 as above. The poses' covariance comes from the sparse
// LDL^T factor of the problem's information matrix, by forward solves along its elimination
// tree for just the node pairs the tested edges join.
absl::StatusOr<std::vector<double>> PredictedEdgeChi2(const graph::PoseGraph& graph,
                                                      const std::vector<size_t>& in_problem,
                                                      const std::vector<size_t>& constant_nodes,
                                                      const std::vector<size_t>& tested, int num_threads);

// Baarda's data snooping for edges inside the problem: w = r^T (I - J P J^T)^-1 r, the error
// standardised by its own residual covariance at the optimum (P: the poses' covariance with
// the edge in). A consistent edge gives w ~ chi2(dims); one the graph had to bend to absorb
// gives a large w even when its own chi2 is small. Edges whose residual covariance is
// (nearly) singular, which no other edge checks (a bridge), get 0.
absl::StatusOr<std::vector<double>> StandardisedEdgeChi2(const graph::PoseGraph& graph,
                                                         const std::vector<size_t>& in_problem,
                                                         const std::vector<size_t>& constant_nodes,
                                                         const std::vector<size_t>& tested, int num_threads);

// Both at once, from one factorisation of the problem's information matrix: the standardised
// errors of `standardised` (edges in the problem) and the prediction of `predicted` (normally
// outside it). Each list's result fails on its own (an empty list gives an empty vector).
struct EdgeTests {
  absl::StatusOr<std::vector<double>> standardised, predicted;
};
EdgeTests StandardisedAndPredictedEdgeChi2(const graph::PoseGraph& graph, const std::vector<size_t>& in_problem,
                                           const std::vector<size_t>& constant_nodes,
                                           const std::vector<size_t>& standardised,
                                           const std::vector<size_t>& predicted, int num_threads);

}  // namespace tether::solver
