// Load and faults: CLIENTS clients stream writes (a node with its odometry edge each, on
// StreamWrites, up to 32 unacknowledged) into one map of a tether-server this program runs,
// for SECONDS, while the server is SIGKILLed and restarted on the same port KILLS times.
// Clients reconnect with backoff and resend every write not yet acknowledged (writes are
// idempotent by id). At the end every acknowledged node and edge must be in the map.
// With --frontend-binary and --scans RUN/robot_K (a `tether simulate` robot folder), SCAN_CLIENTS
// more clients stream that run's scans as trajectories of their own through a tether-frontend
// in front of the same server (StreamScans, up to 8 unacknowledged), and the frontend is
// SIGKILLed and restarted FRONTEND_KILLS times (between the server's kills). At the end every
// acknowledged scan must be in the frontend's store and every keyframe it was acknowledged
// into must have reached the server.
// One JSON line: clients, seconds, kills survived, writes acknowledged, acknowledgement latency
// p50 / p99 / max (send to acknowledgement, retries included), writes lost; and the same for
// scans. Exit 1 if anything acknowledged was lost.
// Usage: load --server-binary PATH [--clients 8] [--seconds 20] [--kills 2]
//             [--frontend-binary PATH --scans DIR [--scan-clients 4] [--frontend-kills 2]]

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <deque>
#include <filesystem>
#include <limits>
#include <mutex>
#include <set>
#include <string>
#include <thread>
#include <vector>

#include <nlohmann/json.hpp>

#include "bench/flags.h"
#include "client/pose_graph_client.h"
#include "client/scan_packing.h"
#include "rpc/wire.h"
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

// One connection's sending: resends every unacknowledged item (in order), then sends new ones
// while fewer than `window` are unacknowledged, until `until`, until `total` have been sent or
// until the reader marks the stream `broken`. Returns whether the stream still takes writes.
template <typename Index, typename Send>
bool SendWindowed(std::mutex& mutex, std::deque<std::pair<Index, Clock::time_point>>& unacked, const bool& broken,
                  Index& next, Index total, size_t window, Clock::time_point until, Send send,
                  std::chrono::microseconds idle) {
  std::vector<Index> resend;
  {
    std::lock_guard<std::mutex> lock(mutex);
    for (const auto& entry : unacked) resend.push_back(entry.first);
  }
  bool ok = true;
  for (Index k : resend) ok = ok && send(k);
  while (ok && Clock::now() < until && next < total) {
    bool room = false;
    {
      std::lock_guard<std::mutex> lock(mutex);
      if (broken) break;
      room = unacked.size() < window;
      if (room) unacked.emplace_back(next, Clock::now());
    }
    if (room) {
      ok = send(next);
      ++next;
    } else {
      std::this_thread::sleep_for(idle);
    }
  }
  return ok;
}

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
    const bool ok = SendWindowed<uint64_t>(
        mutex, unacked, broken, next, std::numeric_limits<uint64_t>::max(), 32, until,
        [&](uint64_t seq) { return stream->Write(WriteFor(id, seq)); }, std::chrono::microseconds(200));
    if (ok) stream->WritesDone();
    reader.join();
    stream->Finish();
    std::lock_guard<std::mutex> lock(mutex);
    if (!unacked.empty()) ++out->reconnects;
  }
}

struct ScanClientResult {
  std::set<uint64_t> acknowledged;            // scan ids
  std::set<uint64_t> keyframes;               // backend node ids the acknowledged scans belong to
  std::vector<double> latency_ms;
  int reconnects = 0;
};

// Streams `scans` in order as its own trajectory; after a broken stream (the frontend killed),
// reconnects and resends from the first unacknowledged scan (the frontend answers scans it had
// already committed with their stored result). Stops when every scan is acknowledged or at
// `until`, once nothing sent is unacknowledged.
void RunScanClient(int id, const std::string& address, const std::vector<v1::Scan>& scans,
                   Clock::time_point until, ScanClientResult* out) {
  const std::string trajectory = "scans_" + std::to_string(id);
  std::deque<std::pair<size_t, Clock::time_point>> unacked;  // index into scans, first sent
  size_t next = 0;
  double backoff_s = 0.05;
  while ((Clock::now() < until && next < scans.size()) || !unacked.empty()) {
    auto stub = client::ConnectFrontend(address);
    if (!stub) {
      std::this_thread::sleep_for(std::chrono::duration<double>(backoff_s));
      backoff_s = std::min(1.0, 2 * backoff_s);
      continue;
    }
    backoff_s = 0.05;
    grpc::ClientContext ctx;
    auto stream = stub->StreamScans(&ctx);
    std::mutex mutex;
    bool broken = false;
    std::thread reader([&] {
      v1::ScanResult r;
      while (stream->Read(&r)) {
        std::lock_guard<std::mutex> lock(mutex);
        while (!unacked.empty() && scans[unacked.front().first].scan_id() <= r.scan_id()) {
          if (scans[unacked.front().first].scan_id() == r.scan_id()) {
            out->latency_ms.push_back(
                std::chrono::duration<double, std::milli>(Clock::now() - unacked.front().second).count());
            out->acknowledged.insert(r.scan_id());
            out->keyframes.insert(r.keyframe_node_id());
          }
          unacked.pop_front();
        }
      }
      std::lock_guard<std::mutex> lock(mutex);
      broken = true;
    });
    const auto send = [&](size_t k) {
      v1::Scan scan = scans[k];
      scan.set_trajectory(trajectory);
      return stream->Write(scan);
    };
    const bool ok = SendWindowed<size_t>(mutex, unacked, broken, next, scans.size(), 8, until, send,
                                         std::chrono::milliseconds(1));
    if (ok) stream->WritesDone();
    reader.join();
    const grpc::Status status = stream->Finish();
    std::lock_guard<std::mutex> lock(mutex);
    if (!status.ok() && status.error_code() != grpc::StatusCode::UNAVAILABLE &&
        status.error_code() != grpc::StatusCode::CANCELLED) {
      // A refusal, not a fault: resending would be refused again.
      std::fprintf(stderr, "load: scan client %d refused: %s\n", id, status.error_message().c_str());
      std::exit(1);
    }
    if (!unacked.empty()) ++out->reconnects;
  }
}

// The run's scans packed once, in order (every client sends the same ones).
absl::StatusOr<std::vector<v1::Scan>> LoadScans(const std::string& folder, const std::string& map) {
  auto source = io::ScanSource::Open(folder, io::ScanSourceOptions{});
  if (!source.ok()) return source.status();
  std::vector<v1::Scan> scans;
  for (size_t k = 0; k < (*source)->size(); ++k) {
    auto scan = (*source)->Read(k);
    if (!scan.ok()) return scan.status();
    if (scan->points.size() < 10) continue;  // the frontend would refuse it
    v1::Scan message;
    if (auto s = client::PackScan(**source, k, *scan, /*compress=*/true, &message); !s.ok()) return s;
    message.set_map("load_scans");
    scans.push_back(std::move(message));
  }
  return scans;
}

double Quantile(const std::vector<double>& sorted, double p) {
  return sorted.empty() ? 0.0
                        : sorted[std::min(sorted.size() - 1, static_cast<size_t>(std::ceil(p * sorted.size())) - 1)];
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
  std::string frontend_binary, scans_folder;
  int scan_clients = 4, frontend_kills = 2;
  app.add_option("--frontend-binary", frontend_binary, "tether-frontend to run in front of the server")
      ->check(CLI::ExistingFile);
  app.add_option("--scans", scans_folder, "robot folder of a simulated run (RUN/robot_0)")->check(CLI::ExistingDirectory);
  app.add_option("--scan-clients", scan_clients)->check(CLI::Range(1, 64));
  app.add_option("--frontend-kills", frontend_kills)->check(CLI::Range(0, 100));
  tether::ParseCommandLineOrExit(app, argc, argv);
  if (frontend_binary.empty() != scans_folder.empty()) {
    std::fprintf(stderr, "load: --frontend-binary and --scans go together\n");
    return 2;
  }
  const bool with_frontend = !frontend_binary.empty();
  std::vector<v1::Scan> scans;
  if (with_frontend) {
    auto loaded = LoadScans(scans_folder, "load_scans");
    if (!loaded.ok() || loaded->empty()) {
      std::fprintf(stderr, "load: no scans in %s: %s\n", scans_folder.c_str(),
                   std::string(loaded.status().message()).c_str());
      return 1;
    }
    scans = std::move(*loaded);
  }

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
  const auto start_frontend = [&](const std::string& listen) {
    return std::make_unique<tether::testing::ChildProcess>(std::vector<std::string>{
        frontend_binary, "--listen", listen, "--backend", address, "--data-dir", dir + "/frontend"});
  };
  std::unique_ptr<tether::testing::ChildProcess> frontend;
  std::string frontend_address;
  if (with_frontend) {
    frontend = start_frontend("127.0.0.1:0");
    frontend_address = frontend->WaitForLine("listening on ");
    if (frontend_address.empty()) {
      std::fprintf(stderr, "load: the frontend did not start\n");
      return 1;
    }
  }
  const Clock::time_point began = Clock::now();
  const Clock::time_point until = began + std::chrono::duration_cast<Clock::duration>(std::chrono::duration<double>(seconds));
  std::vector<ClientResult> results(static_cast<size_t>(clients));
  std::vector<std::thread> threads;
  for (int i = 0; i < clients; ++i) threads.emplace_back(RunClient, i, address, until, &results[static_cast<size_t>(i)]);
  std::vector<ScanClientResult> scan_results(with_frontend ? static_cast<size_t>(scan_clients) : 0);
  for (size_t i = 0; i < scan_results.size(); ++i) {
    threads.emplace_back(RunScanClient, static_cast<int>(i), frontend_address, std::cref(scans), until, &scan_results[i]);
  }
  // SIGKILLs at even intervals, each service restarted at once on its port: the server's at
  // k / (kills + 1) of the run, the frontend's halfway between (when both are killed).
  struct Kill {
    double at_s;
    bool frontend;
  };
  std::vector<Kill> schedule;
  for (int k = 1; k <= kills; ++k) schedule.push_back({seconds * k / (kills + 1), false});
  const int fk = with_frontend ? frontend_kills : 0;
  for (int k = 1; k <= fk; ++k) schedule.push_back({seconds * (k - 0.5) / (fk + 0.5), true});
  std::sort(schedule.begin(), schedule.end(), [](const Kill& a, const Kill& b) { return a.at_s < b.at_s; });
  int survived = 0, frontend_survived = 0;
  for (const Kill& kill : schedule) {
    std::this_thread::sleep_until(began + std::chrono::duration_cast<Clock::duration>(std::chrono::duration<double>(kill.at_s)));
    auto& process = kill.frontend ? frontend : server;
    process->Signal(SIGKILL);
    process->Wait(10);
    process = kill.frontend ? start_frontend(frontend_address) : start_server(address);
    if (process->WaitForLine("listening on ").empty()) {
      std::fprintf(stderr, "load: the %s did not restart after a SIGKILL\n", kill.frontend ? "frontend" : "server");
      return 1;
    }
    ++(kill.frontend ? frontend_survived : survived);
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
  int reconnects = 0;
  for (const auto& r : results) reconnects += r.reconnects;
  nlohmann::json line = {{"bench", "load"},         {"clients", clients},
                         {"seconds", held_s},       {"kills_survived", survived},
                         {"writes_acknowledged", acknowledged},
                         {"writes_per_s", static_cast<double>(acknowledged) / held_s},
                         {"ack_latency_ms", {{"p50", Quantile(latency, 0.5)}, {"p99", Quantile(latency, 0.99)},
                                             {"max", latency.empty() ? 0.0 : latency.back()}}},
                         {"reconnects", reconnects}, {"nodes_in_map", info.node_count()},
                         {"edges_in_map", info.edge_count()}, {"writes_lost", lost}};

  if (with_frontend) {
    // Every acknowledged scan is in the frontend's store, and every keyframe node an
    // acknowledged scan belongs to reaches the server once the frontend has delivered.
    auto stub = client::ConnectFrontend(frontend_address);
    if (!stub) return 1;
    {
      grpc::ClientContext flush_ctx;
      v1::FlushRequest flush;
      flush.set_map("load_scans");
      flush.set_timeout_s(120);
      v1::FlushResponse flushed;
      const grpc::Status status = stub->Flush(&flush_ctx, flush, &flushed);
      if (!status.ok()) {
        std::fprintf(stderr, "load: flush failed: %s\n", status.error_message().c_str());
        return 1;
      }
    }
    uint64_t scans_acknowledged = 0, scans_lost = 0, keyframes = 0, keyframes_lost = 0;
    int scan_reconnects = 0;
    std::vector<double> scan_latency;
    for (size_t i = 0; i < scan_results.size(); ++i) {
      const ScanClientResult& r = scan_results[i];
      const std::string trajectory = "scans_" + std::to_string(i);
      scans_acknowledged += r.acknowledged.size();
      scan_reconnects += r.reconnects;
      scan_latency.insert(scan_latency.end(), r.latency_ms.begin(), r.latency_ms.end());
      grpc::ClientContext poses_ctx;
      v1::GetScanPosesRequest request;
      request.set_map("load_scans");
      request.set_trajectory(trajectory);
      v1::GetScanPosesResponse stored;
      if (!r.acknowledged.empty() && !stub->GetScanPoses(&poses_ctx, request, &stored).ok()) return 1;
      std::set<uint64_t> in_store;
      for (const auto& p : stored.poses()) in_store.insert(p.scan_id());
      for (uint64_t id : r.acknowledged) scans_lost += in_store.count(id) ? 0 : 1;
      auto nodes = (*c)->AllPoses("load_scans", trajectory);
      std::set<uint64_t> in_server;
      if (nodes.ok()) {
        for (const auto& p : *nodes) in_server.insert(p.id());
      } else if (!r.keyframes.empty()) {
        return 1;
      }
      keyframes += r.keyframes.size();
      for (uint64_t id : r.keyframes) keyframes_lost += in_server.count(id) ? 0 : 1;
    }
    std::sort(scan_latency.begin(), scan_latency.end());
    line["scan_clients"] = scan_clients;
    line["frontend_kills_survived"] = frontend_survived;
    line["scans_acknowledged"] = scans_acknowledged;
    line["scans_per_s"] = static_cast<double>(scans_acknowledged) / held_s;
    line["scan_ack_latency_ms"] = {{"p50", Quantile(scan_latency, 0.5)}, {"p99", Quantile(scan_latency, 0.99)},
                                   {"max", scan_latency.empty() ? 0.0 : scan_latency.back()}};
    line["scan_reconnects"] = scan_reconnects;
    line["keyframes_acknowledged"] = keyframes;
    line["scans_lost"] = scans_lost;
    line["keyframes_lost"] = keyframes_lost;
    lost += scans_lost + keyframes_lost;
  }
  std::printf("%s\n", line.dump().c_str());
  frontend.reset();
  server.reset();
  std::error_code ec;
  std::filesystem::remove_all(dir, ec);
  return lost == 0 ? 0 : 1;
}
