#pragma once
// Initial guesses for a local solver.

#include <cstdint>
#include <vector>

#include "absl/status/status.h"
#include "common/graph/pose_graph.h"

namespace tether::solver {

// Chordal initialisation (Carlone et al., ICRA 2015, "Initialization techniques for 3D SLAM"):
//  1. rotation synchronisation: minimise sum_ij kappa_ij ||R_j - R_i R_ij||_F^2 over
//     unconstrained matrices (a sparse linear least-squares problem), then project each
//     estimate onto SO(3) (SO(2) for planar nodes) by SVD;
//  2. translations: with the rotations fixed, minimise sum_ij tau_ij ||t_j - t_i - R_i t_ij||^2.
// kappa and tau are the isotropic weights of each edge's information matrix. Gauge nodes keep
// their current pose; prior edges tie their component to the map frame.
absl::Status ChordalInitialize(graph::PoseGraph* graph, const std::vector<uint64_t>& fixed_ids);

// Composes measurements along a spanning tree grown from each gauge node, odometry edges first.
absl::Status OdometryInitialize(graph::PoseGraph* graph, const std::vector<uint64_t>& fixed_ids);

}  // namespace tether::solver
