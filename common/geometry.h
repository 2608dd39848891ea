#pragma once
// Rigid-body helpers shared by every component. A pose named T_a_b maps coordinates in frame b
// into frame a: p_a = T_a_b * p_b. Tangent vectors are ordered [translation; rotation].

#include <Eigen/Core>
#include <Eigen/Geometry>

namespace tether {

using Matrix6d = Eigen::Matrix<double, 6, 6>;
using Vector6d = Eigen::Matrix<double, 6, 1>;

// An element of SE(3): rotation as a unit quaternion, translation in metres.
struct Pose3 {
  Eigen::Quaterniond rotation = Eigen::Quaterniond::Identity();
  Eigen::Vector3d translation = Eigen::Vector3d::Zero();

  static Pose3 Identity() { return Pose3{}; }
  Pose3 Inverse() const {
    const Eigen::Quaterniond inv = rotation.conjugate();
    return Pose3{inv, -(inv * translation)};
  }
  Pose3 operator*(const Pose3& other) const {
    return Pose3{(rotation * other.rotation).normalized(), translation + rotation * other.translation};
  }
  Eigen::Vector3d operator*(const Eigen::Vector3d& p) const { return rotation * p + translation; }
  bool operator==(const Pose3& o) const {
    return rotation.coeffs() == o.rotation.coeffs() && translation == o.translation;
  }
  bool operator!=(const Pose3& o) const { return !(*this == o); }
};

// Planar poses live in SE(3) with z = 0 and a rotation about z; these convert to and from
// (x, y, yaw).
Pose3 PoseFromPlanar(double x, double y, double yaw);
Eigen::Vector3d PlanarFromPose(const Pose3& pose);  // (x, y, yaw), yaw in (-pi, pi]

// Wraps an angle into (-pi, pi].
double WrapAngle(double angle_rad);

// g2o's EDGE_SE3:QUAT error of a relative pose: [t; vec(q)] with q chosen so that w >= 0.
Vector6d G2oSe3Error(const Pose3& delta);

// True when every coefficient is finite and the quaternion has (close to) unit norm.
bool IsFinitePose(const Pose3& pose);

// Rotation and translation distance between two poses (for tests and metrics).
double RotationAngleRad(const Eigen::Quaterniond& a, const Eigen::Quaterniond& b);

}  // namespace tether
