#include "common/routing/map_shards.h"

#include <charconv>

#include "absl/strings/str_cat.h"

namespace tether::routing {

absl::StatusOr<MapShard> ParseMapShard(std::string_view text) {
  const size_t slash = text.find('/');
  MapShard shard;
  const auto parse = [](std::string_view part, uint32_t* value) {
    const auto [end, error] = std::from_chars(part.data(), part.data() + part.size(), *value);
    return error == std::errc() && end == part.data() + part.size() && !part.empty();
  };
  if (slash == std::string_view::npos || !parse(text.substr(0, slash), &shard.index) ||
      !parse(text.substr(slash + 1), &shard.count) || shard.count == 0 || shard.index >= shard.count) {
    return absl::InvalidArgumentError(
        absl::StrCat("shard '", std::string(text), "' is not K/N with 0 <= K < N"));
  }
  return shard;
}

uint32_t ShardOfMap(std::string_view map, uint32_t count) {
  // FNV-1a, 64 bit: simple, stable, and spreads short similar names (robot_1, robot_2) well.
  uint64_t hash = 14695981039346656037ull;
  for (const char c : map) {
    hash ^= static_cast<uint8_t>(c);
    hash *= 1099511628211ull;
  }
  return count <= 1 ? 0 : static_cast<uint32_t>(hash % count);
}

absl::Status CheckMapShard(const MapShard& shard, std::string_view map) {
  const uint32_t owner = ShardOfMap(map, shard.count);
  if (owner == shard.index) return absl::OkStatus();
  return absl::FailedPreconditionError(absl::StrCat("map '", std::string(map), "' lives on shard ", owner, " of ",
                                                    shard.count, "; this is shard ", shard.index));
}

absl::StatusOr<std::vector<std::string>> SplitAddresses(std::string_view addresses) {
  std::vector<std::string> out;
  size_t begin = 0;
  while (true) {
    const size_t comma = addresses.find(',', begin);
    const std::string_view one = addresses.substr(begin, comma == std::string_view::npos ? comma : comma - begin);
    if (one.empty()) {
      return absl::InvalidArgumentError(absl::StrCat("empty address in '", std::string(addresses), "'"));
    }
    out.emplace_back(one);
    if (comma == std::string_view::npos) return out;
    begin = comma + 1;
  }
}

absl::StatusOr<std::string> AddressForMap(std::string_view addresses, std::string_view map) {
  auto all = SplitAddresses(addresses);
  if (!all.ok()) return all.status();
  return (*all)[ShardOfMap(map, static_cast<uint32_t>(all->size()))];
}

}  // namespace tether::routing
