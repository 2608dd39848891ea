#include "server/solver/factors.h"

#include <cmath>

#include <Eigen/Cholesky>

namespace tether::solver {
namespace {

using Matrix3x3 = Eigen::Matrix3d;

template <typename T>
using Vector3T = Eigen::Matrix<T, 3, 1>;
template <typename T>
using QuaternionT = Eigen::Quaternion<T>;

// Shared by the between and prior functors: e = G2oSe3Error(Z^-1 * T_est), whitened.
template <typename T>
void WhitenedSe3Error(const Eigen::Quaterniond& q_z_inv, const Eigen::Vector3d& t_z,
                      const Eigen::Matrix<double, 6, 6>& sqrt_information,
                      const QuaternionT<T>& q_est, const Vector3T<T>& t_est, T* residual) {
  const QuaternionT<T> q_zinv = q_z_inv.template cast<T>();
  const QuaternionT<T> q_delta = q_zinv * q_est;
  const Vector3T<T> t_delta = q_zinv * (t_est - t_z.template cast<T>());
  Eigen::Matrix<T, 6, 1> e;
  e.template head<3>() = t_delta;
  const T sign = q_delta.w() < T(0) ? T(-1) : T(1);
  e.template tail<3>() = sign * q_delta.vec();
  Eigen::Map<Eigen::Matrix<T, 6, 1>> r(residual);
  r = sqrt_information.template cast<T>() * e;
}

struct Se3BetweenFunctor {
  Se3BetweenFunctor(const Pose3& T_a_b, const Eigen::Matrix<double, 6, 6>& sqrt_information)
      : q_z_inv(T_a_b.rotation.conjugate()),
        t_z(T_a_b.translation),
        sqrt_information(sqrt_information) {}

  template <typename T>
  bool operator()(const T* a, const T* b, T* residual) const {
    const Eigen::Map<const Vector3T<T>> t_a(a), t_b(b);
    const Eigen::Map<const QuaternionT<T>> q_a(a + 3), q_b(b + 3);
    const QuaternionT<T> q_a_inv = q_a.conjugate();
    // Estimated T_a_b = T_map_a^-1 T_map_b.
    const QuaternionT<T> q_ab = q_a_inv * q_b;
    const Vector3T<T> t_ab = q_a_inv * (t_b - t_a);
    WhitenedSe3Error(q_z_inv, t_z, sqrt_information, q_ab, t_ab, residual);
    return true;
  }

  Eigen::Quaterniond q_z_inv;
  Eigen::Vector3d t_z;
  Eigen::Matrix<double, 6, 6> sqrt_information;
  EIGEN_MAKE_ALIGNED_OPERATOR_NEW
};

struct Se3PriorFunctor {
  Se3PriorFunctor(const Pose3& T_map_node, const Eigen::Matrix<double, 6, 6>& sqrt_information)
      : q_z_inv(T_map_node.rotation.conjugate()),
        t_z(T_map_node.translation),
        sqrt_information(sqrt_information) {}

  template <typename T>
  bool operator()(const T* x, T* residual) const {
    const Eigen::Map<const Vector3T<T>> t(x);
    const Eigen::Map<const QuaternionT<T>> q(x + 3);
    WhitenedSe3Error(q_z_inv, t_z, sqrt_information, QuaternionT<T>(q), Vector3T<T>(t), residual);
    return true;
  }

  Eigen::Quaterniond q_z_inv;
  Eigen::Vector3d t_z;
  Eigen::Matrix<double, 6, 6> sqrt_information;
  EIGEN_MAKE_ALIGNED_OPERATOR_NEW
};

Eigen::Matrix2d Rot2(double yaw) {
  const double c = std::cos(yaw), s = std::sin(yaw);
  Eigen::Matrix2d R;
  R << c, -s, s, c;
  return R;
}

// d R(yaw)^T / d yaw
Eigen::Matrix2d Rot2TransposeDerivative(double yaw) {
  const double c = std::cos(yaw), s = std::sin(yaw);
  Eigen::Matrix2d D;
  D << -s, c, -c, -s;
  return D;
}

class Se2BetweenCost final : public ceres::SizedCostFunction<3, 3, 3> {
 public:
  Se2BetweenCost(const Eigen::Vector3d& z, const Eigen::Matrix3d& sqrt_information)
      : z_t_(z.head<2>()), z_yaw_(z[2]), R_z_T_(Rot2(z[2]).transpose()), S_(sqrt_information) {}

  bool Evaluate(double const* const* parameters, double* residuals,
                double** jacobians) const override {
    const double* a = parameters[0];
    const double* b = parameters[1];
    const Eigen::Vector2d dp(b[0] - a[0], b[1] - a[1]);
    const Eigen::Matrix2d R_a_T = Rot2(a[2]).transpose();
    Eigen::Vector3d e;
    e.head<2>() = R_z_T_ * (R_a_T * dp - z_t_);
    e[2] = WrapAngle(b[2] - a[2] - z_yaw_);
    Eigen::Map<Eigen::Vector3d> r(residuals);
    r = S_ * e;
    if (jacobians) {
      const Eigen::Matrix2d Rz_Ra = R_z_T_ * R_a_T;
      if (jacobians[0]) {
        Eigen::Matrix3d J = Eigen::Matrix3d::Zero();
        J.topLeftCorner<2, 2>() = -Rz_Ra;
        J.block<2, 1>(0, 2) = R_z_T_ * Rot2TransposeDerivative(a[2]) * dp;
        J(2, 2) = -1.0;
        Eigen::Map<Eigen::Matrix<double, 3, 3, Eigen::RowMajor>> J_a(jacobians[0]);
        J_a = S_ * J;
      }
      if (jacobians[1]) {
        Eigen::Matrix3d J = Eigen::Matrix3d::Zero();
        J.topLeftCorner<2, 2>() = Rz_Ra;
        J(2, 2) = 1.0;
        Eigen::Map<Eigen::Matrix<double, 3, 3, Eigen::RowMajor>> J_b(jacobians[1]);
        J_b = S_ * J;
      }
    }
    return true;
  }

 private:
  Eigen::Vector2d z_t_;
  double z_yaw_;
  Eigen::Matrix2d R_z_T_;
  Eigen::Matrix3d S_;
};

class Se2PriorCost final : public ceres::SizedCostFunction<3, 3> {
 public:
  Se2PriorCost(const Eigen::Vector3d& z, const Eigen::Matrix3d& sqrt_information)
      : z_t_(z.head<2>()), z_yaw_(z[2]), R_z_T_(Rot2(z[2]).transpose()), S_(sqrt_information) {}

  bool Evaluate(double const* const* parameters, double* residuals,
                double** jacobians) const override {
    const double* x = parameters[0];
    Eigen::Vector3d e;
    e.head<2>() = R_z_T_ * (Eigen::Vector2d(x[0], x[1]) - z_t_);
    e[2] = WrapAngle(x[2] - z_yaw_);
    Eigen::Map<Eigen::Vector3d> r(residuals);
    r = S_ * e;
    if (jacobians && jacobians[0]) {
      Eigen::Matrix3d J = Eigen::Matrix3d::Zero();
      J.topLeftCorner<2, 2>() = R_z_T_;
      J(2, 2) = 1.0;
      Eigen::Map<Eigen::Matrix<double, 3, 3, Eigen::RowMajor>> J_a(jacobians[0]);
        J_a = S_ * J;
    }
    return true;
  }

 private:
  Eigen::Vector2d z_t_;
  double z_yaw_;
  Eigen::Matrix2d R_z_T_;
  Eigen::Matrix3d S_;
};

}  // namespace

Eigen::MatrixXd SqrtInformation(const Eigen::MatrixXd& information) {
  Eigen::LLT<Eigen::MatrixXd> llt(information);
  return llt.matrixU();  // U = L^T, U^T U = information
}

ceres::Manifold* NewSe3Manifold() {
  return new ceres::ProductManifold<ceres::EuclideanManifold<3>, ceres::EigenQuaternionManifold>();
}

ceres::CostFunction* NewSe3BetweenCost(const Pose3& T_a_b, const Eigen::MatrixXd& information) {
  return new ceres::AutoDiffCostFunction<Se3BetweenFunctor, 6, kSe3BlockSize, kSe3BlockSize>(
      new Se3BetweenFunctor(T_a_b, SqrtInformation(information)));
}

ceres::CostFunction* NewSe3PriorCost(const Pose3& T_map_node, const Eigen::MatrixXd& information) {
  return new ceres::AutoDiffCostFunction<Se3PriorFunctor, 6, kSe3BlockSize>(
      new Se3PriorFunctor(T_map_node, SqrtInformation(information)));
}

ceres::CostFunction* NewSe2BetweenCost(const Eigen::Vector3d& z,
                                       const Eigen::MatrixXd& information) {
  return new Se2BetweenCost(z, SqrtInformation(information));
}

ceres::CostFunction* NewSe2PriorCost(const Eigen::Vector3d& z, const Eigen::MatrixXd& information) {
  return new Se2PriorCost(z, SqrtInformation(information));
}

}  // namespace tether::solver
