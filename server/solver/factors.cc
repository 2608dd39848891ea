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

Eigen::Matrix3d Skew(const Eigen::Vector3d& v) {
  Eigen::Matrix3d S;
  S << 0, -v.z(), v.y(), v.z(), 0, -v.x(), -v.y(), v.x(), 0;
  return S;
}

// Quaternion exponential of a rotation vector: (cos(|phi|/2), sin(|phi|/2) phi / |phi|).
Eigen::Quaterniond QuaternionExp(const Eigen::Vector3d& phi) {
  const double angle = phi.norm();
  if (angle < 1e-10) return Eigen::Quaterniond(1.0, 0.5 * phi.x(), 0.5 * phi.y(), 0.5 * phi.z()).normalized();
  const Eigen::Vector3d axis = phi / angle;
  return Eigen::Quaterniond(Eigen::AngleAxisd(angle, axis));
}

class Se3TangentManifold final : public ceres::Manifold {
 public:
  int AmbientSize() const override { return 7; }
  int TangentSize() const override { return 6; }
  bool Plus(const double* x, const double* delta, double* x_plus_delta) const override {
    Eigen::Map<const Eigen::Vector3d> t(x), dt(delta), dphi(delta + 3);
    Eigen::Map<const Eigen::Quaterniond> q(x + 3);
    Eigen::Map<Eigen::Vector3d> t_out(x_plus_delta);
    Eigen::Map<Eigen::Quaterniond> q_out(x_plus_delta + 3);
    t_out = t + dt;
    q_out = (q * QuaternionExp(dphi)).normalized();
    return true;
  }
  bool PlusJacobian(const double*, double* jacobian) const override {
    Eigen::Map<Eigen::Matrix<double, 7, 6, Eigen::RowMajor>> J(jacobian);
    J.setZero();
    J.topRows<6>().setIdentity();
    return true;
  }
  bool Minus(const double* y, const double* x, double* y_minus_x) const override {
    Eigen::Map<const Eigen::Vector3d> ty(y), tx(x);
    Eigen::Map<const Eigen::Quaterniond> qy(y + 3), qx(x + 3);
    Eigen::Map<Eigen::Vector3d> dt(y_minus_x), dphi(y_minus_x + 3);
    dt = ty - tx;
    Eigen::AngleAxisd aa(qx.conjugate() * qy);
    double angle = aa.angle();
    if (angle > M_PI) angle -= 2.0 * M_PI;
    dphi = angle * aa.axis();
    return true;
  }
  bool MinusJacobian(const double*, double* jacobian) const override {
    Eigen::Map<Eigen::Matrix<double, 6, 7, Eigen::RowMajor>> J(jacobian);
    J.setZero();
    J.leftCols<6>().setIdentity();
    return true;
  }
};

// A measured SE(3) pose Z with the square root of its information, as both analytic costs use.
struct Se3Measurement {
  Se3Measurement(const Pose3& Z, const Matrix6d& sqrt_information)
      : q_z_inv(Z.rotation.conjugate()),
        R_z_T(Z.rotation.conjugate().toRotationMatrix()),
        t_z(Z.translation),
        S(sqrt_information) {}
  Eigen::Quaterniond q_z_inv;
  Eigen::Matrix3d R_z_T;
  Eigen::Vector3d t_z;
  Matrix6d S;
};

// Writes S * De into the tangent columns of a 6x7 ambient Jacobian (see Se3TangentManifold).
void WriteTangentJacobian(double* jacobian, const Matrix6d& S, const Matrix6d& De) {
  Eigen::Map<Eigen::Matrix<double, 6, 7, Eigen::RowMajor>> J(jacobian);
  J.leftCols<6>() = S * De;
  J.col(6).setZero();
}

// EDGE_SE3:QUAT with analytic Jacobians. With E = T_a^-1 T_b and delta = Z^-1 E:
//   t_delta = R_z^T (R_a^T (t_b - t_a) - t_z),  q_delta = q_z^* q_a^* q_b.
// Perturbations t <- t + dt, q <- q Exp(phi) (so R <- R Exp([phi]x)) give
//   d t_delta / d dt_a  = -R_z^T R_a^T        d t_delta / d dt_b = R_z^T R_a^T
//   d t_delta / d phi_a = R_z^T [t_E]x         d t_delta / d phi_b = 0
// and, writing v = vec(q_delta), w = q_delta.w (q Exp(phi) = q (1, phi/2) to first order):
//   d v / d phi_b = 1/2 (w I + [v]x)
//   d v / d phi_a = -1/2 (w I - [v]x) R_z^T   (q_z^* Exp(-phi/2) = Exp(-R_z^T phi/2) q_z^*)
// e's rotation part is sign(w) v.
class Se3BetweenCost final : public ceres::SizedCostFunction<6, 7, 7> {
 public:
  Se3BetweenCost(const Pose3& T_a_b, const Matrix6d& sqrt_information)
      : z_(T_a_b, sqrt_information) {}

  bool Evaluate(double const* const* parameters, double* residuals,
                double** jacobians) const override {
    Eigen::Map<const Eigen::Vector3d> t_a(parameters[0]), t_b(parameters[1]);
    Eigen::Map<const Eigen::Quaterniond> q_a(parameters[0] + 3), q_b(parameters[1] + 3);
    const Eigen::Matrix3d R_a_T = q_a.conjugate().toRotationMatrix();
    const Eigen::Vector3d t_E = R_a_T * (t_b - t_a);
    const Eigen::Quaterniond q_delta = z_.q_z_inv * (q_a.conjugate() * q_b);
    const double sign = q_delta.w() < 0.0 ? -1.0 : 1.0;
    Vector6d e;
    e.head<3>() = z_.R_z_T * (t_E - z_.t_z);
    e.tail<3>() = sign * q_delta.vec();
    Eigen::Map<Vector6d> r(residuals);
    r = z_.S * e;
    if (!jacobians) return true;
    const Eigen::Matrix3d Rz_Ra = z_.R_z_T * R_a_T;
    const Eigen::Vector3d v = q_delta.vec();
    const double w = q_delta.w();
    if (jacobians[0]) {
      Matrix6d De = Matrix6d::Zero();
      De.topLeftCorner<3, 3>() = -Rz_Ra;
      De.topRightCorner<3, 3>() = z_.R_z_T * Skew(t_E);
      De.bottomRightCorner<3, 3>() =
          (-0.5 * sign) * (w * Eigen::Matrix3d::Identity() - Skew(v)) * z_.R_z_T;
      WriteTangentJacobian(jacobians[0], z_.S, De);
    }
    if (jacobians[1]) {
      Matrix6d De = Matrix6d::Zero();
      De.topLeftCorner<3, 3>() = Rz_Ra;
      De.bottomRightCorner<3, 3>() = (0.5 * sign) * (w * Eigen::Matrix3d::Identity() + Skew(v));
      WriteTangentJacobian(jacobians[1], z_.S, De);
    }
    return true;
  }

 private:
  Se3Measurement z_;
};

// Prior: delta = Z^-1 X, t_delta = R_z^T (t - t_z), q_delta = q_z^* q;
//   d t_delta / d dt = R_z^T,  d v / d phi = 1/2 (w I + [v]x).
class Se3PriorCost final : public ceres::SizedCostFunction<6, 7> {
 public:
  Se3PriorCost(const Pose3& T_map_node, const Matrix6d& sqrt_information)
      : z_(T_map_node, sqrt_information) {}

  bool Evaluate(double const* const* parameters, double* residuals,
                double** jacobians) const override {
    Eigen::Map<const Eigen::Vector3d> t(parameters[0]);
    Eigen::Map<const Eigen::Quaterniond> q(parameters[0] + 3);
    const Eigen::Quaterniond q_delta = z_.q_z_inv * q;
    const double sign = q_delta.w() < 0.0 ? -1.0 : 1.0;
    Vector6d e;
    e.head<3>() = z_.R_z_T * (t - z_.t_z);
    e.tail<3>() = sign * q_delta.vec();
    Eigen::Map<Vector6d> r(residuals);
    r = z_.S * e;
    if (jacobians && jacobians[0]) {
      Matrix6d De = Matrix6d::Zero();
      De.topLeftCorner<3, 3>() = z_.R_z_T;
      De.bottomRightCorner<3, 3>() =
          (0.5 * sign) * (q_delta.w() * Eigen::Matrix3d::Identity() + Skew(q_delta.vec()));
      WriteTangentJacobian(jacobians[0], z_.S, De);
    }
    return true;
  }

 private:
  Se3Measurement z_;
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

ceres::Manifold* NewSe3TangentManifold() { return new Se3TangentManifold(); }

ceres::CostFunction* NewSe3BetweenCost(const Pose3& T_a_b, const Eigen::MatrixXd& information) {
  return new Se3BetweenCost(T_a_b, SqrtInformation(information));
}

ceres::CostFunction* NewSe3BetweenCostAutoDiff(const Pose3& T_a_b,
                                               const Eigen::MatrixXd& information) {
  return new ceres::AutoDiffCostFunction<Se3BetweenFunctor, 6, kSe3BlockSize, kSe3BlockSize>(
      new Se3BetweenFunctor(T_a_b, SqrtInformation(information)));
}

ceres::CostFunction* NewSe3PriorCost(const Pose3& T_map_node, const Eigen::MatrixXd& information) {
  return new Se3PriorCost(T_map_node, SqrtInformation(information));
}

ceres::CostFunction* NewSe2BetweenCost(const Eigen::Vector3d& z,
                                       const Eigen::MatrixXd& information) {
  return new Se2BetweenCost(z, SqrtInformation(information));
}

ceres::CostFunction* NewSe2PriorCost(const Eigen::Vector3d& z, const Eigen::MatrixXd& information) {
  return new Se2PriorCost(z, SqrtInformation(information));
}

}  // namespace tether::solver
