#include "common/routing/map_shards.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <string>
#include <vector>

namespace tether::routing {
namespace {

using ::testing::HasSubstr;

TEST(MapShards, ParsesKOfNAndRefusesEverythingElse) {
  auto shard = ParseMapShard("2/5");
  ASSERT_TRUE(shard.ok()) << shard.status();
  EXPECT_EQ(shard->index, 2u);
  EXPECT_EQ(shard->count, 5u);
  for (const char* bad : {"", "3", "5/5", "1/0", "-1/3", "a/3", "1/3x", "/3", "1/"}) {
    EXPECT_FALSE(ParseMapShard(bad).ok()) << bad;
  }
}

TEST(MapShards, TheShardOfAMapIsFixedFNV1aOfItsName) {
  // FNV-1a-64("a") = 0xaf63dc4c8601ec8c = 12638187200555641996; every client and service must
  // agree on it, whatever the build.
  EXPECT_EQ(ShardOfMap("a", 1000), 12638187200555641996ull % 1000);
  EXPECT_EQ(ShardOfMap("", 7), 14695981039346656037ull % 7);
  EXPECT_EQ(ShardOfMap("anything", 1), 0u);
}

TEST(MapShards, SimilarNamesSpreadOverTheShards) {
  std::vector<int> per_shard(4, 0);
  for (int k = 0; k < 1000; ++k) ++per_shard[ShardOfMap("robot_" + std::to_string(k), 4)];
  for (int count : per_shard) {
    EXPECT_GT(count, 200);
    EXPECT_LT(count, 300);
  }
}

TEST(MapShards, ACallForAnotherShardsMapNamesTheRightShard) {
  const uint32_t owner = ShardOfMap("fleet", 3);
  EXPECT_TRUE(CheckMapShard({owner, 3}, "fleet").ok());
  const absl::Status elsewhere = CheckMapShard({(owner + 1) % 3, 3}, "fleet");
  EXPECT_EQ(elsewhere.code(), absl::StatusCode::kFailedPrecondition);
  EXPECT_THAT(std::string(elsewhere.message()), HasSubstr("lives on shard " + std::to_string(owner) + " of 3"));
  EXPECT_TRUE(CheckMapShard({}, "fleet").ok());  // unsharded: every map
}

TEST(MapShards, AddressListsRouteByMap) {
  auto one = AddressForMap("h:1", "fleet");
  ASSERT_TRUE(one.ok());
  EXPECT_EQ(*one, "h:1");
  const std::vector<std::string> addresses = {"a:1", "b:2", "c:3"};
  auto routed = AddressForMap("a:1,b:2,c:3", "fleet");
  ASSERT_TRUE(routed.ok());
  EXPECT_EQ(*routed, addresses[ShardOfMap("fleet", 3)]);
  for (const char* bad : {"", "a:1,", ",a:1", "a:1,,b:2"}) EXPECT_FALSE(AddressForMap(bad, "m").ok()) << bad;
}

}  // namespace
}  // namespace tether::routing
