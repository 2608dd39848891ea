// API test of multi-robot mapping: two robots of a simulated office, each starting in its own
// odometry frame, streamed concurrently by two `tether replay` clients through the real
// tether-frontend into one map of the real tether-server. Place recognition proposes
// inter-robot closures, the backend merges once enough of them agree, and both robots end in
// one frame that matches the world, though one robot joins late and its client stops midway
// and a new client resumes it. (Seed 1's robots share much of their routes; seeds whose robots barely meet stay
// unmerged rather than merge wrongly, see bench/merge_sim.sh.)

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <fstream>
#include <sstream>

#include <nlohmann/json.hpp>

#include "client/pose_graph_client.h"
#include "common/eval/trajectory_metrics.h"
#include "common/io/trajectory_io.h"
#include "tests/api/process.h"
#include "tests/test_util.h"

namespace tether {
namespace {

using ::testing::HasSubstr;

std::string Cli(const std::string& args) { return std::string(TETHER_CLI_BINARY) + " " + args; }

TEST(MergeApi, TwoRobotsStreamingConcurrentlyEndInOneFrameEvenWhenOneJoinsLateAndPausesAndResumes) {
  testing::TempDir dir;
  const std::string run = dir.path() + "/run";
  std::string output;
  ASSERT_EQ(testing::RunCommand(Cli("simulate --preset office --seed 1 --robots 2 --lidar 3d --max-scans 600 -o " + run),
                                &output),
            0)
      << output;
  const testing::Services services = testing::StartServices(dir.path());
  const std::string &backend_address = services.backend_address, &frontend_address = services.frontend_address;
  ASSERT_FALSE(backend_address.empty());
  ASSERT_FALSE(frontend_address.empty());

  // robot_0 maps alone for 150 scans; then robot_1 joins and two streaming clients run at
  // once, one per robot. robot_1's client stops after 250 scans (disconnects). Each new client
  // replays its robot from the start: the frontend answers the scans it already has from its
  // store and goes on with the rest.
  const auto replay = [&](int robot, const std::vector<std::string>& extra) {
    std::vector<std::string> argv = {TETHER_CLI_BINARY, "replay", run + "/robot_" + std::to_string(robot),
                                     "--frontend", frontend_address, "--map", "fleet", "--compress"};
    argv.insert(argv.end(), extra.begin(), extra.end());
    return std::make_unique<testing::ChildProcess>(argv);
  };
  ASSERT_EQ(replay(0, {"--max-scans", "150", "--no-optimize"})->Wait(180), 0);
  auto robot_0 = replay(0, {});
  ASSERT_EQ(replay(1, {"--max-scans", "250", "--no-optimize"})->Wait(180), 0);
  auto robot_1 = replay(1, {"--report", dir.path() + "/robot_1.json"});
  ASSERT_EQ(robot_0->Wait(180), 0);
  ASSERT_EQ(robot_1->Wait(180), 0);
  std::ifstream report_file(dir.path() + "/robot_1.json");
  const nlohmann::json report = nlohmann::json::parse(report_file);
  EXPECT_EQ(report["scans"].get<int>(), 600);

  ASSERT_EQ(testing::RunCommand(Cli("--server " + backend_address + " graph optimize fleet --robust gnc"), &output), 0)
      << output;
  EXPECT_THAT(output, HasSubstr("robot_1 + robot_0: merged")) << output;

  // Every recognised place kept carries its surface agreement, at the bar or above.
  ASSERT_EQ(testing::RunCommand(Cli("loops fleet --frontend " + frontend_address), &output), 0) << output;
  size_t recognised = 0;
  std::istringstream lines(output);
  for (std::string line; std::getline(lines, line);) {
    if (line.find("place recognition") == std::string::npos) continue;
    ++recognised;
    const size_t at = line.find(" on its surfaces");
    ASSERT_NE(at, std::string::npos) << line;
    const double agreement = std::stod(line.substr(line.rfind(' ', at - 1) + 1));
    EXPECT_GE(agreement, 0.8) << line;
  }
  EXPECT_GE(recognised, 3u) << output;

  auto client = client::PoseGraphClient::Connect(backend_address);
  ASSERT_TRUE(client.ok()) << client.status();
  std::vector<v1::TrajectoryAnchor> anchors;
  ASSERT_TRUE((*client)->AllPoses("fleet", "", nullptr, 0, 0.0, &anchors).ok());
  ASSERT_EQ(anchors.size(), 2u);
  for (const auto& a : anchors) EXPECT_EQ(a.linked_size(), 2) << a.trajectory() << " is not in the shared frame";

  // Every scan of both robots against the world, under one rigid alignment.
  io::Trajectory estimate, truth;
  for (int r = 0; r < 2; ++r) {
    const std::string name = "robot_" + std::to_string(r), poses = dir.path() + "/" + name + ".tum";
    ASSERT_EQ(testing::RunCommand(Cli("export fleet --frontend " + frontend_address + " --scan-poses --format tum --trajectory " +
                                      name + " -o " + poses),
                                  &output),
              0)
        << output;
    auto est = io::LoadTrajectory(poses);
    auto gt = io::LoadTrajectory(run + "/" + name + "/groundtruth.tum");
    ASSERT_TRUE(est.ok() && gt.ok());
    // The robots record at the same times: offset the second robot's stamps to keep pairs apart.
    for (auto& p : *est) estimate.push_back({p.stamp_s + 1e5 * r, p.T_world_body});
    for (auto& p : *gt) truth.push_back({p.stamp_s + 1e5 * r, p.T_world_body});
  }
  const eval::Association association = eval::AssociateByStamp(estimate, truth, 1e-3);
  EXPECT_EQ(association.pairs.size(), 1200u);
  auto ate = eval::ComputeAte(estimate, truth, association, {});
  ASSERT_TRUE(ate.ok()) << ate.status();
  EXPECT_LT(ate->translation_m.rmse, 0.1) << "the merged map does not match the world";
}

}  // namespace
}  // namespace tether
