#pragma once
// Conversions between tether.v1 messages and the core types, with the validation that belongs
// to the wire format (quaternion norm, matrix sizes, enum values).

#include <grpcpp/support/status.h>

#include "absl/status/statusor.h"
#include "common/graph/pose_graph.h"
#include "rpc/wire.h"
#include "server/maps/map_manager.h"
#include "tether/v1/pose_graph.pb.h"

namespace tether::service {

using wire::FromProto;
using wire::ToGrpcStatus;
using wire::ToProto;


void ToProto(const maps::MapSummary& summary, v1::MapInfo* out);
void ToProto(const maps::PoseRecord& pose, v1::PoseEntry* out);
void ToProto(const maps::TrajectoryAnchor& anchor, v1::TrajectoryAnchor* out);
void ToProto(const maps::PoseUpdate& update, v1::PoseUpdate* out);
// Checks the enum values and fills in the defaults of unset fields.
absl::StatusOr<maps::LiveSettings> FromProto(const v1::LiveRelaxation& live);
void ToProto(const store::OptimizationRecord& record, v1::OptimizeSummary* out);

}  // namespace tether::service
