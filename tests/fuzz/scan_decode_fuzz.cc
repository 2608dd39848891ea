// libFuzzer harness: a tether.v1.Scan as it arrives on the wire (protobuf bytes), decoded as
// the frontend does: packed and zstd-compressed points, laser readings, names, options.
#include <cstddef>
#include <cstdint>

#include "frontend/service/scan_decode.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  tether::v1::Scan scan;
  if (!scan.ParseFromArray(data, static_cast<int>(size))) return 0;
  (void)tether::frontend::DecodeScan(scan, size_t{1} << 16, tether::loops::LoopClosureConfig{});
  return 0;
}
