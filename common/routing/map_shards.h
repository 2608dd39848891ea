#pragma once
// Maps spread over several servers (and frontends): map NAME lives on shard
// FNV-1a-64(NAME) mod N. Every party computes the same shard from the name alone, so clients
// route without a directory and a service refuses maps that are not its own. The whole map is
// the unit: its trajectories, loop closures and merges need all of it on one server, and
// inter-robot place recognition needs all its keyframes on one frontend. No gRPC here.

#include <cstdint>
#include <string>
#include <string_view>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"

namespace tether::routing {

struct MapShard {
  uint32_t index = 0;
  uint32_t count = 1;  // 1: unsharded, every map is this one's
};

// "K/N" with 0 <= K < N.
absl::StatusOr<MapShard> ParseMapShard(std::string_view text);

// The shard of `map` among `count` (count >= 1); fixed for all builds and platforms.
uint32_t ShardOfMap(std::string_view map, uint32_t count);

// OK when `map` lives on `shard`, else FAILED_PRECONDITION naming the shard it lives on.
absl::Status CheckMapShard(const MapShard& shard, std::string_view map);

// A comma-separated list of addresses, shard 0 first ("a:1,b:2"); InvalidArgument when one is
// empty.
absl::StatusOr<std::vector<std::string>> SplitAddresses(std::string_view addresses);

// The address among `addresses` (as SplitAddresses reads them) that serves `map`.
absl::StatusOr<std::string> AddressForMap(std::string_view addresses, std::string_view map);

}  // namespace tether::routing
