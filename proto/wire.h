#pragma once
// Conversions every service shares between tether.v1 messages and the core types, with the
// validation that belongs to the wire format.

#include <grpcpp/support/status.h>

#include "absl/status/statusor.h"
#include "common/geometry.h"
#include "tether/v1/common.pb.h"

namespace tether::wire {

// absl and gRPC share their status code numbering.
grpc::Status ToGrpcStatus(const absl::Status& status);
absl::Status FromGrpcStatus(const grpc::Status& status);

// Rejects non-finite poses and quaternions whose norm is not within 1e-3 of one.
absl::StatusOr<Pose3> FromProto(const v1::Pose& pose, const char* what);
void ToProto(const Pose3& pose, v1::Pose* out);

}  // namespace tether::wire
