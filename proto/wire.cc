#include "proto/wire.h"

#include <cmath>

#include "absl/strings/str_cat.h"

namespace tether::wire {

grpc::Status ToGrpcStatus(const absl::Status& status) {
  if (status.ok()) return grpc::Status::OK;
  return grpc::Status(static_cast<grpc::StatusCode>(status.code()), std::string(status.message()));
}

absl::Status FromGrpcStatus(const grpc::Status& status) {
  if (status.ok()) return absl::OkStatus();
  return absl::Status(static_cast<absl::StatusCode>(status.error_code()), status.error_message());
}

absl::StatusOr<Pose3> FromProto(const v1::Pose& pose, const char* what) {
  const Eigen::Vector3d t(pose.x(), pose.y(), pose.z());
  const Eigen::Quaterniond q(pose.qw(), pose.qx(), pose.qy(), pose.qz());
  if (!t.allFinite() || !q.coeffs().allFinite()) {
    return absl::InvalidArgumentError(absl::StrCat(what, ": pose is not finite"));
  }
  const double norm = q.norm();
  if (std::abs(norm - 1.0) > 1e-3) {
    return absl::InvalidArgumentError(absl::StrCat(
        what, ": quaternion norm ", norm, " is not 1 (set qw = 1 for no rotation)"));
  }
  return Pose3{q.normalized(), t};
}

void ToProto(const Pose3& pose, v1::Pose* out) {
  out->set_x(pose.translation.x());
  out->set_y(pose.translation.y());
  out->set_z(pose.translation.z());
  out->set_qx(pose.rotation.x());
  out->set_qy(pose.rotation.y());
  out->set_qz(pose.rotation.z());
  out->set_qw(pose.rotation.w());
}

}  // namespace tether::wire
