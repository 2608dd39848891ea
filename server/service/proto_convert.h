#pragma once
// Conversions between tether.v1 messages and the core types, with the validation that belongs
// to the wire format (quaternion norm, matrix sizes, enum values).

#include <grpcpp/support/status.h>

#include "absl/status/statusor.h"
#include "server/graph/pose_graph.h"
#include "server/maps/map_manager.h"
#include "tether/v1/pose_graph.pb.h"

namespace tether::service {

// absl and gRPC share their status code numbering.
grpc::Status ToGrpcStatus(const absl::Status& status);

absl::StatusOr<Pose3> FromProto(const v1::Pose& pose, const char* what);
void ToProto(const Pose3& pose, v1::Pose* out);

absl::StatusOr<graph::Node> FromProto(const v1::Node& node);
absl::StatusOr<graph::Edge> FromProto(const v1::Edge& edge);

void ToProto(const maps::MapSummary& summary, v1::MapInfo* out);
void ToProto(const store::OptimizationRecord& record, v1::OptimizeSummary* out);

}  // namespace tether::service
