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

// SE(3) manifold on a 7-parameter block, tangent [dt; dphi] (6):
//   Plus(x, d) = (t + dt, q * Exp(dphi)),  Minus(y, x) = (t_y - t_x, Log(q_x^-1 q_y)).
// The analytic SE(3) costs below give their Jacobian directly in this tangent space, stored in
// the first 6 columns of the 6x7 "ambient" Jacobian; PlusJacobian is therefore [I6; 0], so
// Ceres' product J_ambient * PlusJacobian is exactly that tangent Jacobian. (Use this manifold
// only with those costs: it is not the derivative of Plus with respect to the ambient block.)
ceres::Manifold* NewSe3TangentManifold();

// EDGE_SE3:QUAT between blocks a and b, measurement Z = T_a_b:
//   delta = Z^-1 (T_map_a^-1 T_map_b),  e = [t(delta); sign(w) vec(q(delta))]
// The quaternion sign is taken so that w >= 0, as g2o does. Analytic Jacobians with respect
// to NewSe3TangentManifold's tangent (derivation in factors.cc).
ceres::CostFunction* NewSe3BetweenCost(const Pose3& T_a_b, const Eigen::MatrixXd& information);

// The same error by automatic differentiation, with Jacobians with respect to the ambient
// block (for tests, and with ceres::ProductManifold<EuclideanManifold<3>,
// EigenQuaternionManifold>).
ceres::CostFunction* NewSe3BetweenCostAutoDiff(const Pose3& T_a_b,
                                               const Eigen::MatrixXd& information);

// Prior on one SE(3) block, measurement Z = T_map_node: delta = Z^-1 T_map_node. Analytic,
// in NewSe3TangentManifold's tangent.
ceres::CostFunction* NewSe3PriorCost(const Pose3& T_map_node, const Eigen::MatrixXd& information);

// EDGE_SE2 between blocks a and b, measurement z = (x, y, yaw) of T_a_b:
//   e_t = R(z_yaw)^T (R(yaw_a)^T (p_b - p_a) - z_t),  e_yaw = wrap(yaw_b - yaw_a - z_yaw)
// with analytic Jacobians.
ceres::CostFunction* NewSe2BetweenCost(const Eigen::Vector3d& z, const Eigen::MatrixXd& information);

// Prior on one planar block: e_t = R(z_yaw)^T (p - z_t), e_yaw = wrap(yaw - z_yaw).
ceres::CostFunction* NewSe2PriorCost(const Eigen::Vector3d& z, const Eigen::MatrixXd& information);

}  // namespace tether::solver
