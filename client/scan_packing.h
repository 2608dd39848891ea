#pragma once
// Scans of a ScanSource as tether.v1 messages, for the clients that stream them to a frontend
// (apart from scan_source.h so that the embedded commands read runs without protobuf).

#include <cstdint>

#include "absl/status/status.h"
#include "common/io/scan_source.h"
#include "tether/v1/frontend.pb.h"

namespace tether::client {

// Packs scan `scan_id` of `source` for the wire into `out` (map, trajectory and loop options are
// the caller's): planar laser readings as ranges, everything else as points (zstd-compressed
// when `compress`), with the odometry pose and the sensor extrinsic.
absl::Status PackScan(const io::ScanSource& source, uint64_t scan_id, const io::SourceScan& in, bool compress,
                      v1::Scan* out);

}  // namespace tether::client
