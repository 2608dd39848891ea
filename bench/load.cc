// Load and faults: CLIENTS clients stream writes (a node with its odometry edge each, on
// StreamWrites, up to 32 unacknowledged) into one map of a tether-server this program runs,
// for SECONDS, while the server is SIGKILLed and restarted on the same port KILLS times.
// Clients reconnect with backoff and resend every write not yet acknowledged (writes are
// idempotent by id). At the end every acknowledged node and edge must be in the map. One JSON
// line: clients, seconds, kills survived, writes acknowledged, acknowledgement latency p50 /
// p99 / max (send to acknowledgement, retries included), writes lost. Exit 1 if any was lost.
// Usage: load --server-binary PATH [--clients 8] [--seconds 20] [--kills 2]

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <deque>
#include <filesystem>
#include <mutex>
#include <set>
#include <string>
#include <thread>
#include <vector>

#include <CLI/CLI.hpp>
#include <nlohmann/json.hpp>

#include "client/pose_graph_client.h"
#include "proto/wire.h"
#include "tests/api/process.h"

namespace tether {
namespace {

using Clock = std::chrono::steady_clock;

v1::WriteRequest WriteFor(int client, uint64_t k) {
  v1::WriteRequest w;
  w.set_map("load");
  w.set_sequence(k);
  const uint64_t base = static_cast<uint64_t>(client + 1) * 1'000'000'000ull;
  v1::Node* n = w.add_nodes();
  n->set_id(base + k);
  n->set_trajectory("client_" + std::to_string(client));
  n->set_stamp_ns(static_cast<int64_t>(k) * 1'000'000);
  wire::ToProto(PoseFromPlanar(0.1 * static_cast<double>(k), 0, 0), n->mutable_t_map_node());
  if (k > 0) {
    graph::Edge e;
    e.id = base + k;
    e.from_id = base + k - 1;
    e.to_id = base + k;
    e.kind = graph::EdgeKind::kOdometry;
    e.T_from_to = PoseFromPlanar(0.1, 0, 0);
    e.information = Eigen::MatrixXd::Identity(6, 6);
    wire::ToProto(e, w.add_edges());
  }
  return w;
}

struct ClientResult {
  uint64_t acknowledged = 0;  // writes 0..acknowledged-1, in order
  std::vector<double> latency_ms;
  int reconnects = 0;
};

// One client: writes in order; after a broken stream, resends from the first unacknowledged.
void RunClient(int id, const std::string& address, Clock::time_point until, ClientResult* out) {
  std::deque<std::pair<uint64_t, Clock::time_point>> unacked;  // sequence, first sent
  uint64_t next = 0;
  double backoff_s = 0.05;
  while (Clock::now() < until || !unacked.empty()) {
    auto client = client::PoseGraphClient::Connect(address, 2.0);
    if (!client.ok()) {
      std::this_thread::sleep_for(std::chrono::duration<double>(backoff_s));
      backoff_s = std::min(1.0, 2 * backoff_s);
      continue;
    }
    backoff_s = 0.05;
    grpc::ClientContext ctx;
    auto stream = (*client)->stub().StreamWrites(&ctx);
    std::mutex mutex;
    bool broken = false;
    // Resend what was not acknowledged, then go on; the reader pops acknowledgements.
    std::thread reader([&] {
      v1::WriteResponse r;
      while (stream->Read(&r)) {
        std::lock_guard<std::mutex> lock(mutex);
        if (r.code() != 0) {
          std::fprintf(stderr, "load: client %d write %llu refused: %s\n", id, (unsigned long long)r.sequence(),
                       r.message().c_str());
          std::exit(1);
        }
        while (!unacked.empty() && unacked.front().first <= r.sequence()) {
          if (unacked.front().first == r.sequence()) {
            out->latency_ms.push_back(
                std::chrono::duration<double, std::milli>(Clock::now() - unacked.front().second).count());
            out->acknowledged = r.sequence() + 1;
          }
          unacked.pop_front();
        }
      }
      std::lock_guard<std::mutex> lock(mutex);
      broken = true;
    });
    std::vector<uint64_t> resend;
    {
      std::lock_guard<std::mutex> lock(mutex);
      for (const auto& [seq, at] : unacked) resend.push_back(seq);
    }
    bool ok = true;
    for (uint64_t seq : resend) ok = ok && stream->Write(WriteFor(id, seq));
    while (ok && Clock::now() < until) {
      bool room = false;
      {
        std::lock_guard<std::mutex> lock(mutex);
        if (broken) break;
        room = unacked.size() < 32;
        if (room) unacked.emplace_back(next, Clock::now());
      }
      if (room) {
        ok = stream->Write(WriteFor(id, next));
        ++next;
      } else {
        std::this_thread::sleep_for(std::chrono::microseconds(200));
      }
    }
    if (ok) stream->WritesDone();
    reader.join();
    stream->Finish();
    std::lock_guard<std::mutex> lock(mutex);
    if (!unacked.empty()) ++out->reconnects;
  }
}

}  // namespace
}  // namespace tether

int main(int argc, char** argv) {
  using namespace tether;
  CLI::App app{"Load and faults: concurrent streaming writers while the server is SIGKILLed"};
  std::string server_binary;
  int clients = 8, kills = 2;
  double seconds = 20;
  app.add_option("--server-binary", server_binary, "tether-server to run")->required()->check(CLI::ExistingFile);
  app.add_option("--clients", clients)->check(CLI::Range(1, 256));
  app.add_option("--seconds", seconds)->check(CLI::PositiveNumber);
  app.add_option("--kills", kills)->check(CLI::Range(0, 100));
  CLI11_PARSE(app, argc, argv);

  std::string pattern = (std::filesystem::temp_directory_path() / "tether-load-XXXXXX").string();
  const std::string dir = mkdtemp(pattern.data());
  const auto start_server = [&](const std::string& listen) {
    return std::make_unique<tether::testing::ChildProcess>(
        std::vector<std::string>{server_binary, "--listen", listen, "--data-dir", dir + "/data"});
  };
  auto server = start_server("127.0.0.1:0");
  const std::string address = server->WaitForLine("listening on ");
  if (address.empty()) {
    std::fprintf(stderr, "load: the server did not start\n");
    return 1;
  }
  {
    auto c = client::PoseGraphClient::Connect(address);
    if (!c.ok()) return 1;
    grpc::ClientContext ctx;
    v1::CreateMapRequest create;
    create.set_name("load");
    v1::CreateMapResponse created;
    (*c)->stub().CreateMap(&ctx, create, &created);
    for (int i = 0; i < clients; ++i) {
      grpc::ClientContext t;
      v1::AddTrajectoryRequest request;
      request.set_map("load");
      request.set_name("client_" + std::to_string(i));
      v1::AddTrajectoryResponse response;
      (*c)->stub().AddTrajectory(&t, request, &response);
    }
  }
  const Clock::time_point began = Clock::now();
  const Clock::time_point until = began + std::chrono::duration_cast<Clock::duration>(std::chrono::duration<double>(seconds));
  std::vector<ClientResult> results(static_cast<size_t>(clients));
  std::vector<std::thread> threads;
  for (int i = 0; i < clients; ++i) threads.emplace_back(RunClient, i, address, until, &results[static_cast<size_t>(i)]);
  // SIGKILL at even intervals, restart at once on the same port.
  int survived = 0;
  for (int k = 1; k <= kills; ++k) {
    std::this_thread::sleep_until(began + std::chrono::duration_cast<Clock::duration>(
                                              std::chrono::duration<double>(seconds * k / (kills + 1))));
    server->Signal(SIGKILL);
    server->Wait(10);
    server = start_server(address);
    if (server->WaitForLine("listening on ").empty()) {
      std::fprintf(stderr, "load: the server did not restart after SIGKILL %d\n", k);
      return 1;
    }
    ++survived;
  }
  for (auto& t : threads) t.join();
  const double held_s = std::chrono::duration<double>(Clock::now() - began).count();

  // Every acknowledged write must be in the map.
  auto c = client::PoseGraphClient::Connect(address);
  if (!c.ok()) return 1;
  uint64_t acknowledged = 0, lost = 0;
  std::vector<double> latency;
  for (int i = 0; i < clients; ++i) {
    const ClientResult& r = results[static_cast<size_t>(i)];
    acknowledged += r.acknowledged;
    latency.insert(latency.end(), r.latency_ms.begin(), r.latency_ms.end());
    auto poses = (*c)->AllPoses("load", "client_" + std::to_string(i));
    if (!poses.ok()) return 1;
    std::set<uint64_t> present;
    for (const auto& p : *poses) present.insert(p.id());
    const uint64_t base = static_cast<uint64_t>(i + 1) * 1'000'000'000ull;
    for (uint64_t k = 0; k < r.acknowledged; ++k) lost += present.count(base + k) ? 0 : 1;
  }
  grpc::ClientContext ctx;
  v1::GetMapRequest get;
  get.set_name("load");
  v1::MapInfo info;
  (*c)->stub().GetMap(&ctx, get, &info);
  // Edges: one per acknowledged node but each client's first.
  const uint64_t edges_expected = acknowledged - static_cast<uint64_t>(std::count_if(
                                                     results.begin(), results.end(), [](const ClientResult& r) { return r.acknowledged > 0; }));
  if (info.edge_count() < edges_expected) lost += edges_expected - info.edge_count();
  std::sort(latency.begin(), latency.end());
  const auto q = [&](double p) {
    return latency.empty() ? 0.0 : latency[std::min(latency.size() - 1, static_cast<size_t>(std::ceil(p * latency.size())) - 1)];
  };
  int reconnects = 0;
  for (const auto& r : results) reconnects += r.reconnects;
  const nlohmann::json line = {{"bench", "load"},         {"clients", clients},
                               {"seconds", held_s},       {"kills_survived", survived},
                               {"writes_acknowledged", acknowledged},
                               {"writes_per_s", static_cast<double>(acknowledged) / held_s},
                               {"ack_latency_ms", {{"p50", q(0.5)}, {"p99", q(0.99)}, {"max", latency.empty() ? 0.0 : latency.back()}}},
                               {"reconnects", reconnects}, {"nodes_in_map", info.node_count()},
                               {"edges_in_map", info.edge_count()}, {"writes_lost", lost}};
  std::printf("%s\n", line.dump().c_str());
  server.reset();
  std::error_code ec;
  std::filesystem::remove_all(dir, ec);
  return lost == 0 ? 0 : 1;
}
