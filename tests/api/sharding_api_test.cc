// Maps spread over two tether-servers (--shard 0/2, 1/2) behind one tether-frontend given both
// (--backend A,B): the CLI given both (--server A,B) puts every map on the shard its name
// hashes to, a server refuses another shard's map with FAILED_PRECONDITION naming the right
// one, and scans of two maps on different shards reach their own servers.

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <string>

#include "common/routing/map_shards.h"
#include "tests/api/process.h"
#include "tests/test_util.h"

namespace tether {
namespace {

using ::testing::HasSubstr;

class Sharding : public ::testing::Test {
 protected:
  void SetUp() override {
    for (int k = 0; k < 2; ++k) {
      servers_[k] = std::make_unique<testing::ChildProcess>(std::vector<std::string>{
          TETHER_SERVER_BINARY, "--listen", "127.0.0.1:0", "--data-dir", dir_.path() + "/server" + std::to_string(k),
          "--shard", std::to_string(k) + "/2"});
      addresses_[k] = servers_[k]->WaitForLine("listening on ");
      ASSERT_FALSE(addresses_[k].empty());
    }
    both_ = addresses_[0] + "," + addresses_[1];
  }
  int Cli(const std::string& server, const std::string& args) {
    return testing::RunCommand(std::string(TETHER_CLI_BINARY) + " --server " + server + " " + args, &output_);
  }
  // Two map names on different shards.
  static std::pair<std::string, std::string> MapsOnBothShards() {
    std::string on[2];
    for (int k = 0; on[0].empty() || on[1].empty(); ++k) {
      const std::string name = "fleet_" + std::to_string(k);
      std::string& slot = on[routing::ShardOfMap(name, 2)];
      if (slot.empty()) slot = name;
    }
    return {on[0], on[1]};
  }

  testing::TempDir dir_;
  std::unique_ptr<testing::ChildProcess> servers_[2];
  std::string addresses_[2], both_, output_;
};

TEST_F(Sharding, TheCliPutsEachMapOnItsShardAndAServerRefusesOtherShardsMaps) {
  for (int k = 0; k < 6; ++k) {
    ASSERT_EQ(Cli(both_, "map create m" + std::to_string(k)), 0) << output_;
  }
  for (int k = 0; k < 6; ++k) {
    const std::string map = "m" + std::to_string(k);
    const uint32_t shard = routing::ShardOfMap(map, 2);
    EXPECT_EQ(Cli(addresses_[shard], "map show " + map), 0) << map << ": " << output_;
    EXPECT_NE(Cli(addresses_[1 - shard], "map show " + map), 0) << map;
    EXPECT_THAT(output_, HasSubstr("FAILED_PRECONDITION"));
    EXPECT_THAT(output_, HasSubstr("lives on shard " + std::to_string(shard) + " of 2"));
  }
  // Creating a map on the wrong shard is refused too, and nothing is created.
  const auto [on0, on1] = MapsOnBothShards();
  EXPECT_NE(Cli(addresses_[1], "map create " + on0), 0);
  EXPECT_THAT(output_, HasSubstr("lives on shard 0 of 2"));
  // `map list` over both shards shows every map once.
  ASSERT_EQ(Cli(both_, "map list"), 0) << output_;
  for (int k = 0; k < 6; ++k) EXPECT_THAT(output_, HasSubstr("m" + std::to_string(k) + " revision="));
  EXPECT_THAT(output_, ::testing::Not(HasSubstr(on0 + " ")));
}

TEST_F(Sharding, AFrontendGivenBothServersDeliversEachMapToItsShard) {
  testing::ChildProcess frontend({TETHER_FRONTEND_BINARY, "--listen", "127.0.0.1:0", "--backend", both_,
                                  "--data-dir", dir_.path() + "/frontend"});
  const std::string frontend_address = frontend.WaitForLine("listening on ");
  ASSERT_FALSE(frontend_address.empty());
  ASSERT_EQ(testing::RunCommand(std::string(TETHER_CLI_BINARY) + " simulate --preset office --seed 5 --lidar 2d "
                                    "--max-scans 60 -o " + dir_.path() + "/run", &output_), 0) << output_;
  const auto [on0, on1] = MapsOnBothShards();
  for (const std::string& map : {on0, on1}) {
    ASSERT_EQ(testing::RunCommand(std::string(TETHER_CLI_BINARY) + " replay " + dir_.path() + "/run/robot_0 --frontend " +
                                      frontend_address + " --backend " + both_ + " --map " + map, &output_), 0)
        << map << ": " << output_;
  }
  for (const auto& [map, shard] : {std::pair<std::string, int>{on0, 0}, {on1, 1}}) {
    ASSERT_EQ(Cli(addresses_[shard], "map show " + map), 0) << output_;
    EXPECT_THAT(output_, HasSubstr("trajectory=robot_0(planar,"));
    EXPECT_NE(Cli(addresses_[1 - shard], "map show " + map), 0);
  }
}

}  // namespace
}  // namespace tether
