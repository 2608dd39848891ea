// tether-server: the pose-graph backend.
//   tether-server --listen 127.0.0.1:50051 --data-dir DIR
//                 [--tls-cert F --tls-key F [--tls-client-ca F]] [--auth POLICY.json] [--insecure]
// Port 0 picks a free port; the chosen address is printed as "listening on HOST:PORT".
// SIGTERM or SIGINT drains in-flight calls and queued solves, then exits 0.

#include <cstdio>
#include <memory>
#include <string>

#include <CLI/CLI.hpp>
#include <glog/logging.h>
#include <grpcpp/grpcpp.h>
#include <spdlog/spdlog.h>

#include "rpc/serve.h"
#include "server/maps/map_manager.h"
#include "server/service/pose_graph_service.h"

int main(int argc, char** argv) {
  CLI::App app{"tether-server: durable pose-graph backend"};
  std::string listen = "127.0.0.1:50051";
  std::string data_dir;
  int solver_threads = 2;
  int max_message_mb = 64;
  app.add_option("--listen", listen, "address to listen on (port 0: pick a free port)");
  app.add_option("--data-dir", data_dir, "folder holding the durable store")->required();
  app.add_option("--solver-threads", solver_threads, "threads per solve")
      ->check(CLI::Range(1, 64));
  app.add_option("--max-message-mb", max_message_mb, "largest gRPC message accepted, MiB")
      ->check(CLI::Range(1, 1024));
  tether::service::ServiceOptions service_options;
  app.add_option("--max-write-items", service_options.max_items_per_write,
                 "nodes, edges or edge ids one write may hold")
      ->check(CLI::Range(1, 10000000));
  tether::wire::ServeOptions serve;
  std::string auth_file;
  tether::wire::AddServerAccessOptions(&app, &serve, &auth_file);
  CLI11_PARSE(app, argc, argv);
  serve.listen = listen;
  serve.max_message_mb = max_message_mb;
  auto authorizer = tether::wire::MakeAuthorizer(serve, auth_file);
  if (!authorizer.ok()) {
    std::fprintf(stderr, "tether-server: %s\n", std::string(authorizer.status().message()).c_str());
    return 2;
  }

  google::InitGoogleLogging(argv[0]);
  spdlog::set_pattern("%Y-%m-%dT%H:%M:%S.%e %^%l%$ %v");

  const sigset_t stop_signals = tether::wire::BlockStopSignals();

  tether::maps::ManagerOptions manager_options;
  manager_options.solver_threads = solver_threads;
  auto manager = tether::maps::MapManager::Open(data_dir, manager_options);
  if (!manager.ok()) {
    std::fprintf(stderr, "tether-server: %s\n", std::string(manager.status().message()).c_str());
    return 1;
  }
  tether::service::PoseGraphService service(manager->get(), service_options, authorizer->get());

  tether::wire::ServiceMetrics metrics;
  // Per map: graph size, revision, the last solve's time, whether it relaxes itself.
  metrics.SetGauges([m = manager->get()] {
    std::string out =
        "# TYPE tether_map_nodes gauge\n# TYPE tether_map_edges gauge\n# TYPE tether_map_revision gauge\n"
        "# TYPE tether_map_last_solve_seconds gauge\n# TYPE tether_map_live gauge\n";
    for (const tether::maps::MapSummary& s : m->ListMaps()) {
      const std::string label = "{map=\"" + s.name + "\"} ";
      out += "tether_map_nodes" + label + std::to_string(s.node_count) + "\n";
      out += "tether_map_edges" + label + std::to_string(s.edge_count) + "\n";
      out += "tether_map_revision" + label + std::to_string(s.revision) + "\n";
      out += "tether_map_last_solve_seconds" + label + std::to_string(s.last_optimization.seconds) + "\n";
      out += "tether_map_live" + label + (s.live.enabled ? "1" : "0") + "\n";
    }
    return out;
  });
  serve.metrics = &metrics;
  auto server = tether::wire::StartServer(serve, {&service});
  if (!server.ok()) {
    std::fprintf(stderr, "tether-server: %s\n", std::string(server.status().message()).c_str());
    return 1;
  }
  // Health checks by service name (Kubernetes' grpc probe, `tether health --service`) too.
  if (auto* health = (*server)->GetHealthCheckService())
    health->SetServingStatus(tether::v1::PoseGraph::service_full_name(), true);
  auto metrics_endpoint = tether::wire::StartMetricsEndpoint(serve, &metrics);
  if (!metrics_endpoint.ok()) {
    std::fprintf(stderr, "tether-server: %s\n", std::string(metrics_endpoint.status().message()).c_str());
    return 1;
  }
  spdlog::info("serving {} maps from {}", (*manager)->ListMaps().size(), data_dir);

  const int signal_number = tether::wire::WaitForStopSignal(stop_signals);
  spdlog::info("signal {}: draining", signal_number);
  // Health checks answer NOT_SERVING from here on: load balancers stop sending new calls.
  if (auto* health = (*server)->GetHealthCheckService()) health->SetServingStatus(false);
  // Pose streams never end on their own: end them first, so that draining waits only for
  // calls that do.
  (*manager)->EndWatches(absl::UnavailableError("the server is shutting down"));
  (*server)->Shutdown(std::chrono::system_clock::now() + std::chrono::seconds(10));
  (*manager)->Shutdown();
  spdlog::info("stopped");
  return 0;
}
