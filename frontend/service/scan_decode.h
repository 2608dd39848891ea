#pragma once
// Wire format to engine request, for tether.v1.Frontend: unpacks (and decompresses) the
// points, drops non-finite records, turns laser ranges into points. Kept apart from the
// service so that it can be fuzzed alone (tests/fuzz).

#include <cstddef>

#include "absl/status/statusor.h"
#include "frontend/engine/frontend_engine.h"
#include "tether/v1/frontend.pb.h"

namespace tether::frontend {

// Errors name the scan. `loop_defaults` fill the loop-closure options a trajectory's first
// scan leaves at zero.
absl::StatusOr<ScanRequest> DecodeScan(const v1::Scan& scan, size_t max_points,
                                       const loops::LoopClosureConfig& loop_defaults);

}  // namespace tether::frontend
