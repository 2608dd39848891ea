// API test of live relaxation: a graph streamed node by node into the real tether-server over
// gRPC, a map the server relaxes on its own, and subscribers that watch it happen.

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <arpa/inet.h>
#include <netinet/in.h>
#include <sys/socket.h>
#include <unistd.h>

#include <chrono>
#include <map>
#include <mutex>
#include <thread>

#include "client/pose_graph_client.h"
#include "client/pose_watcher.h"
#include "common/graph/synthetic_graph.h"
#include "rpc/wire.h"
#include "server/solver/optimizer.h"
#include "tests/api/process.h"
#include "tests/test_util.h"

namespace tether {
namespace {

using ::testing::HasSubstr;

std::string Cli(const std::string& server, const std::string& args) {
  return std::string(TETHER_CLI_BINARY) + " --server " + server + " " + args;
}

TEST(LiveApi, AStreamedGraphIsRelaxedWithoutAskingAndSubscribersSeeEveryChange) {
  testing::TempDir dir;
  testing::ChildProcess server({TETHER_SERVER_BINARY, "--listen", "127.0.0.1:0", "--data-dir", dir.path() + "/data"});
  const std::string address = server.WaitForLine("listening on ");
  ASSERT_FALSE(address.empty());
  std::string output;
  ASSERT_EQ(testing::RunCommand(Cli(address, "map create live --live"), &output), 0) << output;
  ASSERT_EQ(testing::RunCommand(Cli(address, "map show live"), &output), 0) << output;
  EXPECT_THAT(output, HasSubstr("live=ROBUST_MODE_NONE"));
  // Bad settings and unknown maps are refused with their reason.
  EXPECT_NE(testing::RunCommand(Cli(address, "graph watch nowhere --updates 1"), &output), 0);
  EXPECT_THAT(output, HasSubstr("not found"));

  auto client = client::PoseGraphClient::Connect(address);
  ASSERT_TRUE(client.ok()) << client.status();
  v1::PoseGraph::Stub& stub = (*client)->stub();
  {
    grpc::ClientContext ctx;
    v1::AddTrajectoryRequest request;
    request.set_map("live");
    request.set_name("robot");
    v1::AddTrajectoryResponse response;
    ASSERT_TRUE(stub.AddTrajectory(&ctx, request, &response).ok());
  }
  {
    grpc::ClientContext ctx;
    v1::UpdateMapSettingsRequest request;
    request.set_map("live");
    request.mutable_settings()->mutable_live()->set_robust(static_cast<v1::RobustMode>(99));
    v1::MapInfo response;
    const grpc::Status st = stub.UpdateMapSettings(&ctx, request, &response);
    EXPECT_EQ(st.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
    EXPECT_THAT(st.error_message(), HasSubstr("unknown robust mode"));
  }
  client::PoseWatcher subscriber(stub, "live");

  graph::SyntheticGraphOptions o;
  o.nodes = 400;
  const graph::SyntheticGraph s = graph::MakeSyntheticGraph(o);
  std::vector<std::vector<const graph::Edge*>> edges_at(s.graph.nodes.size());
  for (const auto& e : s.graph.edges) edges_at[std::max(e.from_id, e.to_id)].push_back(&e);
  uint64_t revision = 0;
  for (const graph::Node& n : s.graph.nodes) {
    v1::AddNodesRequest request;
    request.set_map("live");
    v1::Node* node = request.add_nodes();
    node->set_id(n.id);
    node->set_trajectory("robot");
    node->set_stamp_ns(static_cast<int64_t>(n.id) * 1000);
    wire::ToProto(n.T_map_node, node->mutable_t_map_node());
    for (const graph::Edge* e : edges_at[n.id]) wire::ToProto(*e, request.add_edges());
    grpc::ClientContext ctx;
    v1::AddNodesResponse response;
    const grpc::Status st = stub.AddNodes(&ctx, request, &response);
    ASSERT_TRUE(st.ok()) << st.error_message();
    EXPECT_EQ(response.added(), 1u + edges_at[n.id].size());
    revision = response.revision();
  }
  ASSERT_TRUE(subscriber.WaitForSolved(revision, 60)) << "no solve reached the subscriber";

  // The server's live solution is the batch optimum of the whole graph.
  graph::PoseGraph batch = s.graph;
  solver::OptimizerOptions options;
  options.initialization = solver::Initialization::kChordal;
  auto batch_summary = solver::Optimize(&batch, options);
  ASSERT_TRUE(batch_summary.ok());
  v1::MapInfo info;
  {
    grpc::ClientContext ctx;
    v1::GetMapRequest request;
    request.set_name("live");
    ASSERT_TRUE(stub.GetMap(&ctx, request, &info).ok());
  }
  EXPECT_EQ(info.optimized_revision(), revision);
  EXPECT_NEAR(info.last_optimization().final_chi2(), batch_summary->final_chi2, 1e-6 * batch_summary->final_chi2);

  // What the subscriber pieced together from its updates is what GetPoses says.
  const std::vector<client::PoseWatcher::Received> updates = subscriber.received();
  ASSERT_FALSE(updates.empty());
  EXPECT_EQ(updates.front().cause, v1::PoseUpdate::CAUSE_SNAPSHOT);
  int composed = 0, solved = 0;
  for (const auto& u : updates) {
    composed += u.cause == v1::PoseUpdate::CAUSE_COMPOSED;
    solved += u.cause == v1::PoseUpdate::CAUSE_SOLVED;
  }
  EXPECT_GT(composed, 0);
  EXPECT_GT(solved, 0);
  auto all = (*client)->AllPoses("live");
  ASSERT_TRUE(all.ok()) << all.status();
  const auto pushed = subscriber.poses();
  ASSERT_EQ(pushed.size(), all->size());
  for (const v1::PoseEntry& p : *all) {
    auto expected = wire::FromProto(p.t_map_node(), "pose");
    auto got = wire::FromProto(pushed.at(p.id()).t_map_node(), "pose");
    ASSERT_TRUE(expected.ok() && got.ok());
    EXPECT_POSE_NEAR(*got, *expected, 1e-9, 1e-7);
    EXPECT_TRUE(p.optimized());
  }

  // The CLI's watcher: the snapshot first.
  ASSERT_EQ(testing::RunCommand(Cli(address, "graph watch live --updates 1"), &output), 0) << output;
  EXPECT_THAT(output, HasSubstr("snapshot revision=" + std::to_string(revision)));

  // SIGTERM ends open pose streams with UNAVAILABLE and the server exits promptly, keeping
  // its live solve.
  const auto stop_started = std::chrono::steady_clock::now();
  server.Signal(SIGTERM);
  const std::optional<grpc::Status> end = subscriber.WaitForEnd(10);
  ASSERT_TRUE(end.has_value()) << "the pose stream did not end";
  EXPECT_EQ(end->error_code(), grpc::StatusCode::UNAVAILABLE) << end->error_message();
  EXPECT_EQ(server.Wait(30), 0);
  EXPECT_LT(std::chrono::duration<double>(std::chrono::steady_clock::now() - stop_started).count(), 8.0);
  testing::ChildProcess restarted({TETHER_SERVER_BINARY, "--listen", "127.0.0.1:0", "--data-dir", dir.path() + "/data"});
  const std::string again = restarted.WaitForLine("listening on ");
  ASSERT_EQ(testing::RunCommand(Cli(again, "map show live"), &output), 0) << output;
  EXPECT_THAT(output, HasSubstr("optimized_revision=" + std::to_string(revision)));
  EXPECT_THAT(output, HasSubstr("live="));
}


TEST(LiveApi, StreamedWritesAreAppliedInOrderAndARefusedOneDoesNotEndTheStream) {
  testing::TempDir dir;
  testing::ChildProcess server({TETHER_SERVER_BINARY, "--listen", "127.0.0.1:0", "--data-dir", dir.path() + "/data"});
  const std::string address = server.WaitForLine("listening on ");
  ASSERT_FALSE(address.empty());
  std::string output;
  ASSERT_EQ(testing::RunCommand(Cli(address, "map create m"), &output), 0) << output;
  auto client = client::PoseGraphClient::Connect(address);
  ASSERT_TRUE(client.ok()) << client.status();
  {
    grpc::ClientContext ctx;
    v1::AddTrajectoryRequest request;
    request.set_map("m");
    request.set_name("robot");
    v1::AddTrajectoryResponse response;
    ASSERT_TRUE((*client)->stub().AddTrajectory(&ctx, request, &response).ok());
  }
  graph::SyntheticGraphOptions o;
  o.nodes = 50;
  const graph::SyntheticGraph s = graph::MakeSyntheticGraph(o);
  grpc::ClientContext ctx;
  auto stream = (*client)->stub().StreamWrites(&ctx);
  // Writes 0..49 each add a node with its odometry edge; write 50 names a node that does not
  // exist; write 51 repeats write 10 (a retry: nothing changes); all are sent before any
  // acknowledgement is read.
  std::vector<v1::WriteRequest> writes;
  for (const graph::Node& n : s.graph.nodes) {
    v1::WriteRequest w;
    w.set_map("m");
    w.set_sequence(writes.size());
    v1::Node* node = w.add_nodes();
    node->set_id(n.id);
    node->set_trajectory("robot");
    wire::ToProto(n.T_map_node, node->mutable_t_map_node());
    for (const graph::Edge& e : s.graph.edges) {
      if (e.kind == graph::EdgeKind::kOdometry && e.to_id == n.id) wire::ToProto(e, w.add_edges());
    }
    writes.push_back(w);
  }
  v1::WriteRequest bad;
  bad.set_map("m");
  bad.set_sequence(writes.size());
  graph::Edge dangling = s.graph.edges.front();
  dangling.id = 999999;
  dangling.to_id = 12345;
  wire::ToProto(dangling, bad.add_edges());
  writes.push_back(bad);
  v1::WriteRequest retry = writes[10];
  retry.set_sequence(writes.size());
  writes.push_back(retry);
  for (const auto& w : writes) ASSERT_TRUE(stream->Write(w));
  stream->WritesDone();
  std::vector<v1::WriteResponse> responses;
  v1::WriteResponse r;
  while (stream->Read(&r)) responses.push_back(r);
  ASSERT_TRUE(stream->Finish().ok());
  ASSERT_EQ(responses.size(), writes.size());
  for (size_t i = 0; i < responses.size(); ++i) EXPECT_EQ(responses[i].sequence(), i) << "out of order";
  for (size_t i = 1; i < 50; ++i) {
    EXPECT_EQ(responses[i].code(), 0) << responses[i].message();
    EXPECT_EQ(responses[i].revision(), responses[i - 1].revision() + 1);
  }
  EXPECT_EQ(responses[50].code(), static_cast<int>(grpc::StatusCode::FAILED_PRECONDITION));
  EXPECT_THAT(responses[50].message(), HasSubstr("node 12345 does not exist"));
  EXPECT_EQ(responses[51].code(), 0);
  EXPECT_EQ(responses[51].added(), 0u);
  EXPECT_EQ(responses[51].revision(), responses[49].revision()) << "a retry changes nothing";
  ASSERT_EQ(testing::RunCommand(Cli(address, "map show m"), &output), 0) << output;
  EXPECT_THAT(output, HasSubstr("nodes=50 edges=49"));
}


// GET /metrics from the server's metrics endpoint, raw HTTP/1.0 over a socket.
std::string Scrape(int port) {
  const int fd = socket(AF_INET, SOCK_STREAM, 0);
  sockaddr_in address{};
  address.sin_family = AF_INET;
  address.sin_port = htons(static_cast<uint16_t>(port));
  inet_pton(AF_INET, "127.0.0.1", &address.sin_addr);
  if (connect(fd, reinterpret_cast<sockaddr*>(&address), sizeof address) != 0) {
    close(fd);
    return "";
  }
  const std::string request = "GET /metrics HTTP/1.0\r\n\r\n";
  (void)write(fd, request.data(), request.size());
  std::string response;
  char chunk[4096];
  ssize_t n;
  while ((n = read(fd, chunk, sizeof chunk)) > 0) response.append(chunk, static_cast<size_t>(n));
  close(fd);
  return response;
}

// Where a service started with --metrics-listen answers: its gRPC address and its metrics port
// (empty and 0 when it did not say).
struct Endpoints {
  std::string address;
  int metrics_port = 0;
};
Endpoints EndpointsOf(testing::ChildProcess& service) {
  Endpoints e;
  e.address = service.WaitForLine("listening on ");
  const std::string metrics = e.address.empty() ? "" : service.WaitForLine("metrics on ");
  if (!metrics.empty()) e.metrics_port = std::stoi(metrics.substr(metrics.rfind(':') + 1));
  return e;
}

TEST(LiveApi, TheServerServesPrometheusMetricsOfItsCallsAndMaps) {
  testing::TempDir dir;
  testing::ChildProcess server({TETHER_SERVER_BINARY, "--listen", "127.0.0.1:0", "--data-dir", dir.path() + "/data",
                                "--metrics-listen", "127.0.0.1:0"});
  const auto [address, port] = EndpointsOf(server);
  ASSERT_NE(port, 0);
  std::string output;
  ASSERT_EQ(testing::RunCommand(Cli(address, "map create lab --live"), &output), 0) << output;
  ASSERT_EQ(testing::RunCommand(Cli(address, "map create lab --live"), &output), 0) << output;
  EXPECT_NE(testing::RunCommand(Cli(address, "map show nowhere"), &output), 0);
  const std::string scraped = Scrape(port);
  for (const char* expected : {"HTTP/1.0 200 OK",
                                "tether_rpc_total{method=\"/tether.v1.PoseGraph/CreateMap\",code=\"OK\"} 2",
                                "tether_rpc_total{method=\"/tether.v1.PoseGraph/GetMap\",code=\"NOT_FOUND\"} 1",
                                "tether_rpc_duration_seconds_count{method=\"/tether.v1.PoseGraph/CreateMap\"} 2",
                                "tether_map_nodes{map=\"lab\"} 0", "tether_map_live{map=\"lab\"} 1"}) {
    EXPECT_THAT(scraped, HasSubstr(expected));
  }
  // Off loopback it needs --insecure, like the API.
  testing::ChildProcess refused({TETHER_SERVER_BINARY, "--listen", "127.0.0.1:0", "--data-dir", dir.path() + "/data2",
                                 "--metrics-listen", "0.0.0.0:0"});
  EXPECT_EQ(refused.Wait(20), 1);
}

TEST(LiveApi, EveryCallHasARequestIdInItsReplyAndInTheServersLogLine) {
  testing::TempDir dir;
  testing::ChildProcess server({TETHER_SERVER_BINARY, "--listen", "127.0.0.1:0", "--data-dir", dir.path() + "/data",
                                "--log-level", "debug"});
  const std::string address = server.WaitForLine("listening on ");
  ASSERT_FALSE(address.empty());
  auto client = client::PoseGraphClient::Connect(address);
  ASSERT_TRUE(client.ok()) << client.status();
  // The client's id is kept ...
  grpc::ClientContext traced;
  traced.AddMetadata("x-request-id", "trace-42");
  v1::GetMapRequest request;
  request.set_name("nowhere");
  v1::MapInfo info;
  EXPECT_EQ((*client)->stub().GetMap(&traced, request, &info).error_code(), grpc::StatusCode::NOT_FOUND);
  const auto& replied = traced.GetServerInitialMetadata();
  ASSERT_EQ(replied.count("x-request-id"), 1u);
  EXPECT_EQ(std::string(replied.find("x-request-id")->second.data(), replied.find("x-request-id")->second.size()),
            "trace-42");
  const std::string line = server.WaitForLineContaining("rpc id=trace-42 ");
  EXPECT_THAT(line, HasSubstr("method=/tether.v1.PoseGraph/GetMap code=NOT_FOUND"));
  EXPECT_THAT(line, HasSubstr("message=\"map 'nowhere' not found\""));
  // ... and a call without one gets a fresh one, different for the next call.
  std::string ids[2];
  for (std::string& id : ids) {
    grpc::ClientContext plain;
    v1::ListMapsResponse maps;
    ASSERT_TRUE((*client)->stub().ListMaps(&plain, {}, &maps).ok());
    const auto it = plain.GetServerInitialMetadata().find("x-request-id");
    ASSERT_NE(it, plain.GetServerInitialMetadata().end());
    id.assign(it->second.data(), it->second.size());
    EXPECT_THAT(server.WaitForLineContaining("rpc id=" + id + " "), HasSubstr("method=/tether.v1.PoseGraph/ListMaps code=OK"));
  }
  EXPECT_NE(ids[0], ids[1]);
}

TEST(LiveApi, TheFrontendServesItsQueueDepthsAsMetrics) {
  testing::TempDir dir;
  testing::ChildProcess backend({TETHER_SERVER_BINARY, "--listen", "127.0.0.1:0", "--data-dir", dir.path() + "/data"});
  const std::string backend_address = backend.WaitForLine("listening on ");
  ASSERT_FALSE(backend_address.empty());
  testing::ChildProcess frontend({TETHER_FRONTEND_BINARY, "--listen", "127.0.0.1:0", "--backend", backend_address,
                                  "--data-dir", dir.path() + "/frontend", "--metrics-listen", "127.0.0.1:0"});
  const auto [address, port] = EndpointsOf(frontend);
  ASSERT_NE(port, 0);
  std::string output;
  ASSERT_EQ(testing::RunCommand(std::string(TETHER_CLI_BINARY) + " simulate --preset office --seed 6 --lidar 2d "
                                    "--max-scans 40 -o " + dir.path() + "/run", &output), 0) << output;
  ASSERT_EQ(testing::RunCommand(std::string(TETHER_CLI_BINARY) + " replay " + dir.path() + "/run/robot_0 --frontend " +
                                    address + " --backend " + backend_address + " --map lab", &output), 0) << output;
  // The replay flushed: nothing queued, nothing in the outbox, every keyframe delivered.
  const std::string scraped = Scrape(port);
  for (const char* expected : {"tether_frontend_scans_in_flight 0\n", "tether_frontend_backend_reachable 1\n",
                                "tether_frontend_outbox{kind=\"node\"} 0\n", "tether_frontend_outbox{kind=\"edge\"} 0\n",
                                "tether_rpc_total{method=\"/tether.v1.Frontend/StreamScans\",code=\"OK\"} 1"}) {
    EXPECT_THAT(scraped, HasSubstr(expected));
  }
  const size_t at = scraped.find("tether_frontend_delivered_total{kind=\"node\"} ");
  ASSERT_NE(at, std::string::npos);
  EXPECT_GT(std::stoi(scraped.substr(at + std::string("tether_frontend_delivered_total{kind=\"node\"} ").size())), 0);
}

}  // namespace
}  // namespace tether
