// API tests: the real tether-server and tether binaries, on loopback ports chosen at run time.

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <atomic>
#include <fstream>
#include <future>
#include <thread>

#include <nlohmann/json.hpp>

#include "client/health_check.h"
#include "client/pose_graph_client.h"
#include "common/graph/g2o_io.h"
#include "tests/api/process.h"
#include "tests/test_util.h"

namespace tether {
namespace {

using ::testing::HasSubstr;

class Server {
 public:
  explicit Server(const std::string& data_dir)
      : process_({TETHER_SERVER_BINARY, "--listen", "127.0.0.1:0", "--data-dir", data_dir}) {
    address_ = process_.WaitForLine("listening on ");
  }
  const std::string& address() const { return address_; }
  testing::ChildProcess& process() { return process_; }
  std::unique_ptr<client::PoseGraphClient> Connect() {
    auto c = client::PoseGraphClient::Connect(address_);
    EXPECT_TRUE(c.ok()) << c.status();
    return c.ok() ? std::move(*c) : nullptr;
  }

 private:
  testing::ChildProcess process_;
  std::string address_;
};

v1::Edge ChainEdge(uint64_t id) {
  v1::Edge e;
  e.set_id(id);
  e.set_from_id(id);
  e.set_to_id(id + 1);
  e.set_kind(v1::EDGE_KIND_ODOMETRY);
  e.mutable_t_from_to()->set_x(1.0);
  e.mutable_t_from_to()->set_qw(1.0);
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 3; ++c) e.mutable_information()->add_values(r == c ? 10.0 : 0.0);
  return e;
}

TEST(ServerApi, ListensOnAFreePortServesHealthAndDrainsOnSigterm) {
  testing::TempDir dir;
  Server server(dir.path() + "/data");
  ASSERT_FALSE(server.address().empty()) << "server did not print its address";
  auto channel = grpc::CreateChannel(server.address(), grpc::InsecureChannelCredentials());
  auto health = client::CheckHealth(channel, "", 10.0);
  ASSERT_TRUE(health.ok()) << health.status();
  EXPECT_EQ(*health, client::ServingStatus::kServing);
  health = client::CheckHealth(channel, "tether.v1.PoseGraph", 10.0);
  ASSERT_TRUE(health.ok()) << health.status();
  EXPECT_EQ(*health, client::ServingStatus::kServing);
  // An unknown service is NOT_FOUND, as the health protocol says.
  health = client::CheckHealth(channel, "no.such.Service", 10.0);
  EXPECT_EQ(health.status().code(), absl::StatusCode::kNotFound) << health.status();
  // `tether health`, the container health check, says the same.
  std::string output;
  EXPECT_EQ(testing::RunCommand(std::string(TETHER_CLI_BINARY) + " --server " + server.address() +
                                    " health", &output), 0) << output;
  EXPECT_THAT(output, HasSubstr("SERVING"));
  EXPECT_NE(testing::RunCommand(std::string(TETHER_CLI_BINARY) + " --server " + server.address() +
                                    " health --service no.such.Service", &output), 0);
  EXPECT_THAT(output, HasSubstr("NOT_FOUND"));

  server.process().Signal(SIGTERM);
  EXPECT_EQ(server.process().Wait(30), 0);
}

TEST(ServerApi, SigkillMidStreamLosesNoAcknowledgedEdgeAndRetriesDuplicateNothing) {
  testing::TempDir dir;
  const std::string data = dir.path() + "/data";
  constexpr uint64_t kNodes = 2001;
  constexpr uint64_t kBatch = 10;
  std::set<uint64_t> acknowledged;
  {
    Server server(data);
    auto client = server.Connect();
    ASSERT_TRUE(client);
    {
      grpc::ClientContext ctx;
      v1::CreateMapRequest req;
      v1::CreateMapResponse resp;
      req.set_name("durable");
      ASSERT_TRUE(client->stub().CreateMap(&ctx, req, &resp).ok());
    }
    {
      grpc::ClientContext ctx;
      v1::AddTrajectoryRequest req;
      v1::AddTrajectoryResponse resp;
      req.set_map("durable");
      req.set_name("robot");
      req.set_planar(true);
      ASSERT_TRUE(client->stub().AddTrajectory(&ctx, req, &resp).ok());
    }
    {
      grpc::ClientContext ctx;
      v1::AddNodesRequest req;
      v1::AddNodesResponse resp;
      req.set_map("durable");
      for (uint64_t i = 0; i < kNodes; ++i) {
        v1::Node* n = req.add_nodes();
        n->set_id(i);
        n->set_trajectory("robot");
        n->mutable_t_map_node()->set_x(static_cast<double>(i));
        n->mutable_t_map_node()->set_qw(1.0);
      }
      ASSERT_TRUE(client->stub().AddNodes(&ctx, req, &resp).ok());
    }
    // Two writers stream batches; the server is killed while they are writing.
    std::mutex mutex;
    std::atomic<bool> stop{false};
    std::atomic<int> acked_batches{0};
    auto writer = [&](uint64_t first_batch) {
      for (uint64_t b = first_batch; !stop && b * kBatch < kNodes - 1; b += 2) {
        grpc::ClientContext ctx;
        ctx.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(10));
        v1::AddEdgesRequest req;
        v1::AddEdgesResponse resp;
        req.set_map("durable");
        for (uint64_t k = 0; k < kBatch && b * kBatch + k < kNodes - 1; ++k) {
          *req.add_edges() = ChainEdge(b * kBatch + k);
        }
        if (!client->stub().AddEdges(&ctx, req, &resp).ok()) return;
        std::lock_guard<std::mutex> lock(mutex);
        for (const auto& e : req.edges()) acknowledged.insert(e.id());
        ++acked_batches;
      }
    };
    std::thread w0(writer, 0), w1(writer, 1);
    while (acked_batches < 40) std::this_thread::sleep_for(std::chrono::milliseconds(1));
    server.process().Signal(SIGKILL);
    EXPECT_EQ(server.process().Wait(), 128 + SIGKILL);
    stop = true;
    w0.join();
    w1.join();
  }
  ASSERT_GE(acknowledged.size(), 40 * kBatch);
  ASSERT_LT(acknowledged.size(), kNodes - 1) << "the kill must come before the stream ends";

  Server restarted(data);
  auto client = restarted.Connect();
  ASSERT_TRUE(client);
  auto edges_stored = [&]() -> std::set<uint64_t> {
    v1::ExportGraphRequest req;
    req.set_map("durable");
    req.set_format(v1::EXPORT_FORMAT_G2O);
    auto text = client->Export(req);
    EXPECT_TRUE(text.ok()) << text.status();
    auto parsed = graph::ReadG2o(*text, "export");
    EXPECT_TRUE(parsed.ok()) << parsed.status();
    std::set<uint64_t> ids;
    for (const auto& e : parsed->graph.edges) ids.insert(e.from_id);  // chain: id == from
    EXPECT_EQ(ids.size(), parsed->graph.edges.size()) << "an edge is stored twice";
    return ids;
  };
  const std::set<uint64_t> after_restart = edges_stored();
  for (uint64_t id : acknowledged) {
    EXPECT_TRUE(after_restart.count(id)) << "acknowledged edge " << id << " was lost";
  }
  // The client now retries everything (acknowledged or not): nothing may be duplicated.
  for (uint64_t b = 0; b * kBatch < kNodes - 1; ++b) {
    grpc::ClientContext ctx;
    v1::AddEdgesRequest req;
    v1::AddEdgesResponse resp;
    req.set_map("durable");
    for (uint64_t k = 0; k < kBatch && b * kBatch + k < kNodes - 1; ++k) {
      *req.add_edges() = ChainEdge(b * kBatch + k);
    }
    ASSERT_TRUE(client->stub().AddEdges(&ctx, req, &resp).ok());
  }
  EXPECT_EQ(edges_stored().size(), kNodes - 1);
  grpc::ClientContext ctx;
  v1::GetMapRequest req;
  v1::MapInfo info;
  req.set_name("durable");
  ASSERT_TRUE(client->stub().GetMap(&ctx, req, &info).ok());
  EXPECT_EQ(info.edge_count(), kNodes - 1);
  EXPECT_EQ(info.node_count(), kNodes);
}

TEST(Cli, OptimizeWritesGraphAndReport) {
  testing::TempDir dir;
  const std::string tether = TETHER_CLI_BINARY;
  const std::string in = dir.path() + "/in.g2o", out = dir.path() + "/out.g2o",
                    report = dir.path() + "/r.json";
  std::string output;
  ASSERT_EQ(testing::RunCommand(tether + " generate-graph --shape sphere --nodes 300 -o " + in,
                                &output),
            0)
      << output;
  ASSERT_EQ(testing::RunCommand(tether + " optimize " + in + " -o " + out + " --report " + report,
                                &output),
            0)
      << output;
  std::ifstream report_file(report);
  const nlohmann::json r = nlohmann::json::parse(report_file);
  for (const char* key : {"nodes", "edges", "initial_chi2", "final_chi2", "iterations",
                          "solve_seconds", "total_seconds", "converged"}) {
    EXPECT_TRUE(r.contains(key)) << key;
  }
  EXPECT_EQ(r["nodes"], 300);
  EXPECT_TRUE(r["converged"].get<bool>());
  EXPECT_LT(r["final_chi2"].get<double>(), r["initial_chi2"].get<double>());
  auto written = graph::ReadG2oFile(out);
  ASSERT_TRUE(written.ok()) << written.status();
  EXPECT_EQ(written->graph.nodes.size(), 300u);
}

TEST(Cli, RobustOptimizeReportsRejectedEdges) {
  testing::TempDir dir;
  const std::string tether = TETHER_CLI_BINARY;
  const std::string in = dir.path() + "/m.g2o";
  std::string output;
  ASSERT_EQ(testing::RunCommand(tether + " generate-graph --shape manhattan --nodes 300 -o " + in,
                                &output),
            0);
  // One gross false loop closure between nodes 10 and 200.
  std::ofstream(in, std::ios::app) << "EDGE_SE2 10 200 3 -4 2 400 0 0 400 0 10000\n";
  const std::string report = dir.path() + "/r.json";
  for (const std::string mode : {"gnc", "pcm+gnc"}) {
    ASSERT_EQ(testing::RunCommand(tether + " optimize " + in + " --robust " + mode +
                                      " --report " + report,
                                  &output),
              0)
        << output;
    std::ifstream report_file(report);
    const nlohmann::json r = nlohmann::json::parse(report_file);
    bool found = false;
    for (const auto& pair : r["rejected_edges"]) found |= pair[0] == 10 && pair[1] == 200;
    EXPECT_TRUE(found) << mode << ": " << r.dump();
    // The generated graph's information states its noise: judged on the stated scale.
    EXPECT_EQ(r["loop_closure_scale"].get<double>(), 1.0) << mode;
    // Where the time went: the final rounds ran at least once; only pcm+gnc filters.
    EXPECT_GE(r["final_rounds"].get<int>(), 1) << mode;
    for (const char* stage : {"pairwise_filter", "isolated_prediction", "gnc", "final_rounds"}) {
      EXPECT_TRUE(r["seconds_by_stage"].contains(stage)) << mode << ": " << stage;
    }
    if (mode == "gnc") {
      EXPECT_EQ(r["seconds_by_stage"]["pairwise_filter"].get<double>(), 0.0);
    }
  }
}

TEST(Cli, ErrorsAreOneLineWithNonZeroExit) {
  testing::TempDir dir;
  const std::string tether = TETHER_CLI_BINARY;
  std::string output;
  EXPECT_EQ(testing::RunCommand(tether + " optimize " + dir.path() + "/missing.g2o", &output), 1);
  EXPECT_THAT(output, HasSubstr("cannot open"));
  EXPECT_EQ(std::count(output.begin(), output.end(), '\n'), 1) << output;

  const std::string bad = dir.path() + "/bad.g2o";
  std::ofstream(bad) << "VERTEX_SE2 0 0 0 0\nVERTEX_SE2 1 0 0\n";
  EXPECT_EQ(testing::RunCommand(tether + " optimize " + bad, &output), 1);
  EXPECT_THAT(output, HasSubstr("bad.g2o:2:"));

  EXPECT_EQ(testing::RunCommand(tether + " --server 127.0.0.1:1 map list", &output), 1);
  EXPECT_THAT(output, HasSubstr("cannot connect"));
  EXPECT_NE(testing::RunCommand(tether + " optimize", &output), 0);
}

TEST(Cli, RemoteImportOptimizeExport) {
  testing::TempDir dir;
  Server server(dir.path() + "/data");
  const std::string tether = std::string(TETHER_CLI_BINARY) + " --server " + server.address();
  const std::string in = dir.path() + "/m.g2o", tum = dir.path() + "/m.tum";
  std::string output;
  ASSERT_EQ(testing::RunCommand(std::string(TETHER_CLI_BINARY) +
                                    " generate-graph --shape manhattan --nodes 400 -o " + in,
                                &output),
            0);
  ASSERT_EQ(testing::RunCommand(tether + " map create city", &output), 0) << output;
  ASSERT_EQ(testing::RunCommand(tether + " graph import city " + in, &output), 0) << output;
  EXPECT_THAT(output, HasSubstr("400 nodes (400 new)"));
  ASSERT_EQ(testing::RunCommand(tether + " graph optimize city", &output), 0) << output;
  EXPECT_THAT(output, HasSubstr("converged"));
  ASSERT_EQ(testing::RunCommand(tether + " graph export city --format tum -o " + tum, &output), 0)
      << output;
  std::ifstream tum_file(tum);
  std::string line;
  int lines = 0;
  while (std::getline(tum_file, line)) ++lines;
  EXPECT_EQ(lines, 400);
  EXPECT_EQ(testing::RunCommand(tether + " map delete nowhere", &output), 1);
  EXPECT_THAT(output, HasSubstr("NOT_FOUND"));
}

TEST(Cli, SimulateThenEvaluateTheOdometry) {
  testing::TempDir dir;
  const std::string tether = TETHER_CLI_BINARY;
  std::string output;
  ASSERT_EQ(testing::RunCommand(tether + " simulate --preset corridor --lidar 2d --max-scans 50 -o " +
                                    dir.path() + "/run",
                                &output),
            0)
      << output;
  EXPECT_THAT(output, HasSubstr("50 scans"));
  const std::string robot = dir.path() + "/run/robot_0";
  ASSERT_EQ(testing::RunCommand(tether + " eval " + robot + "/odometry.tum --truth " + robot +
                                    "/groundtruth.tum --planar --segments 1,2 --json " +
                                    dir.path() + "/e.json --plot " + dir.path() + "/e.png",
                                &output),
            0)
      << output;
  std::ifstream json_file(dir.path() + "/e.json");
  const nlohmann::json e = nlohmann::json::parse(json_file);
  EXPECT_EQ(e["ate"]["matched"], 50);
  EXPECT_GT(e["ate"]["translation_m"]["rmse"].get<double>(), 0.0);
  EXPECT_TRUE(std::ifstream(dir.path() + "/e.png").good());

  EXPECT_EQ(testing::RunCommand(tether + " eval " + dir.path() + "/none.tum --truth x", &output), 1);
  EXPECT_THAT(output, HasSubstr("cannot open"));
  EXPECT_NE(testing::RunCommand(tether + " simulate --preset castle -o " + dir.path(), &output), 0);
}

TEST(Cli, CubicleImportRefusesThenRepairs) {
  REQUIRE_SHARED_DATA(data);
  testing::TempDir dir;
  Server server(dir.path() + "/data");
  const std::string tether = std::string(TETHER_CLI_BINARY) + " --server " + server.address();
  const std::string cubicle = data + "/posegraph/cubicle.g2o";
  std::string output;
  EXPECT_EQ(testing::RunCommand(tether + " graph import cub " + cubicle, &output), 1);
  EXPECT_THAT(output, HasSubstr("5021 of 16869 information matrices are not positive definite"));
  ASSERT_EQ(testing::RunCommand(tether + " graph import cub " + cubicle + " --repair-information",
                                &output),
            0)
      << output;
  EXPECT_THAT(output, HasSubstr("repaired 5021 information matrices"));
}

}  // namespace
}  // namespace tether
