#include "common/geometry.h"

#include <cmath>

namespace tether {

Pose3 PoseFromPlanar(double x, double y, double yaw) {
  return Pose3{Eigen::Quaterniond(Eigen::AngleAxisd(yaw, Eigen::Vector3d::UnitZ())),
               Eigen::Vector3d(x, y, 0.0)};
}

Eigen::Vector3d PlanarFromPose(const Pose3& pose) {
  const Eigen::Matrix3d R = pose.rotation.toRotationMatrix();
  return {pose.translation.x(), pose.translation.y(), std::atan2(R(1, 0), R(0, 0))};
}

double WrapAngle(double angle_rad) {
  double wrapped = std::remainder(angle_rad, 2.0 * M_PI);  // in [-pi, pi]
  if (wrapped <= -M_PI) wrapped += 2.0 * M_PI;
  return wrapped;
}

Vector6d G2oSe3Error(const Pose3& delta) {
  Vector6d error;
  error.head<3>() = delta.translation;
  const double sign = delta.rotation.w() < 0.0 ? -1.0 : 1.0;
  error.tail<3>() = sign * delta.rotation.vec();
  return error;
}

bool IsFinitePose(const Pose3& pose) {
  return pose.rotation.coeffs().allFinite() && pose.translation.allFinite() &&
         std::abs(pose.rotation.norm() - 1.0) < 1e-6;
}

double RotationAngleRad(const Eigen::Quaterniond& a, const Eigen::Quaterniond& b) {
  return a.angularDistance(b);
}

}  // namespace tether
