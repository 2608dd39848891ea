#pragma once
// Ceres cost functions with g2o's error definitions, so that 2 * (Ceres cost) equals g2o's
// chi2 = sum_k e_k^T Omega_k e_k. Each residual is whitened as r = S e with S^T S = Omega
// (S = L^T for the Cholesky factor Omega = L L^T).
//
// This header includes Ceres: include it only from solver sources.

#include <ceres/ceres.h>

#include <Eigen/Core>

#include "common/geometry.h"

namespace tether::solver {

// Upper-triangular S with S^T S = information.
Eigen::MatrixXd SqrtInformation(const Eigen::MatrixXd& information);

// 3D parameter block: [tx, ty, tz, qx, qy, qz, qw] (translation, then Eigen's quaternion order).
constexpr int kSe3BlockSize = 7;
// Planar parameter block: [x, y, yaw].
constexpr int kSe2BlockSize = 3;

ceres::Manifold* NewSe3Manifold();

// EDGE_SE3:QUAT between blocks a and b, measurement Z = T_a_b:
//   delta = Z^-1 (T_map_a^-1 T_map_b),  e = [t(delta); sign(w) vec(q(delta))]
// The quaternion sign is taken so that w >= 0, as g2o does.
ceres::CostFunction* NewSe3BetweenCost(const Pose3& T_a_b, const Eigen::MatrixXd& information);

// Prior on one SE(3) block, measurement Z = T_map_node: delta = Z^-1 T_map_node.
ceres::CostFunction* NewSe3PriorCost(const Pose3& T_map_node, const Eigen::MatrixXd& information);

// EDGE_SE2 between blocks a and b, measurement z = (x, y, yaw) of T_a_b:
//   e_t = R(z_yaw)^T (R(yaw_a)^T (p_b - p_a) - z_t),  e_yaw = wrap(yaw_b - yaw_a - z_yaw)
// with analytic Jacobians.
ceres::CostFunction* NewSe2BetweenCost(const Eigen::Vector3d& z, const Eigen::MatrixXd& information);

// Prior on one planar block: e_t = R(z_yaw)^T (p - z_t), e_yaw = wrap(yaw - z_yaw).
ceres::CostFunction* NewSe2PriorCost(const Eigen::Vector3d& z, const Eigen::MatrixXd& information);

}  // namespace tether::solver
