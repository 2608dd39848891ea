#pragma once
// zstd frames for point clouds on the wire and in the stores. Frames carry their content size,
// which the decoder checks against what the caller expects before it allocates.

#include <cstddef>
#include <string>
#include <string_view>

#include "absl/status/statusor.h"

namespace tether::io {

absl::StatusOr<std::string> ZstdCompress(std::string_view raw, int level = 1);
// InvalidArgument unless `packed` is one zstd frame of exactly `expected_bytes`.
absl::StatusOr<std::string> ZstdDecompress(std::string_view packed, size_t expected_bytes);

}  // namespace tether::io
