#pragma once
// Information-matrix checks and transformations used by import and benchmarks.

#include <Eigen/Core>

#include "common/graph/pose_graph.h"

namespace tether::graph {

// Smallest eigenvalue of the symmetric part (negative or zero: not positive definite).
double MinEigenvalue(const Eigen::MatrixXd& information);

// Nearest symmetric positive-definite matrix in the Frobenius norm: the symmetric part with its
// eigenvalues clipped from below at floor = relative_floor * (largest |eigenvalue|)
// (Higham 1988, "Computing a nearest symmetric positive semidefinite matrix").
Eigen::MatrixXd NearestPositiveDefinite(const Eigen::MatrixXd& information,
                                        double relative_floor = 1e-6);

// Replaces each edge's information with SE-Sync's isotropic weights, expressed for g2o's error
// definitions so that chi2 equals the SE-Sync objective F (exact in 3D, first order in 2D):
//   3D: diag(tau I3, 8 kappa I3), tau = 3 / tr(Sigma_t), kappa = 3 / (2 tr(Sigma_R))
//   2D: diag(tau, tau, 2 kappa),  tau = 2 / tr(Sigma_t), kappa = Omega_yaw,yaw
// with Sigma_t = inv(Omega_tt), Sigma_R = inv(Omega_RR) (Rosen et al., IJRR 2019).
void SubstituteIsotropicInformation(PoseGraph* graph);

}  // namespace tether::graph
