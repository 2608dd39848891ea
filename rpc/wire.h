#pragma once
// Conversions every service shares between tether.v1 messages and the core types, with the
// validation that belongs to the wire format.

#include <grpcpp/support/status.h>

#include <vector>

#include <Eigen/Core>

#include "absl/status/statusor.h"
#include "common/geometry.h"
#include "common/graph/pose_graph.h"
#include "tether/v1/common.pb.h"
#include "tether/v1/frontend.pb.h"
#include "tether/v1/pose_graph.pb.h"

namespace tether::wire {

// absl and gRPC share their status code numbering.
grpc::Status ToGrpcStatus(const absl::Status& status);
absl::Status FromGrpcStatus(const grpc::Status& status);

// Rejects non-finite poses and quaternions whose norm is not within 1e-3 of one.
absl::StatusOr<Pose3> FromProto(const v1::Pose& pose, const char* what);
void ToProto(const Pose3& pose, v1::Pose* out);

// A graph edge as the wire's Edge: kind by value, information row-major (symmetric, so Eigen's
// column-major order is the same).
void ToProto(const graph::Edge& edge, v1::Edge* out);
// The wire's Node and Edge as the core's, with the checks that belong to the wire (a pose
// present and valid, a known kind, 9 or 36 information values); content checks are the
// graph's (ValidateNodeContent, ValidateEdgeContent).
absl::StatusOr<graph::Node> FromProto(const v1::Node& node);
absl::StatusOr<graph::Edge> FromProto(const v1::Edge& edge);

// Points (with per-point seconds when `time_offsets_s` is not empty) as the wire's packed
// little-endian float32 records, zstd-compressed when asked.
absl::Status PackPointCloud(const std::vector<Eigen::Vector3f>& points,
                            const std::vector<float>& time_offsets_s, bool compress,
                            v1::PointCloud* out);

}  // namespace tether::wire
