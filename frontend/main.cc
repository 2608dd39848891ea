// tether-frontend: scans in, keyframe nodes and odometry edges out to tether-server.
//   tether-frontend --listen 127.0.0.1:50052 --backend 127.0.0.1:50051 --data-dir DIR
// Port 0 picks a free port; the chosen address is printed as "listening on HOST:PORT".
// SIGTERM or SIGINT stops accepting calls, finishes the scans already queued, then exits 0;
// what has not reached the backend yet is delivered by the next start.

#include <cstdio>
#include <memory>
#include <string>

#include <CLI/CLI.hpp>
#include <grpcpp/grpcpp.h>
#include <spdlog/spdlog.h>

#include "client/channel_security.h"
#include "frontend/engine/frontend_engine.h"
#include "frontend/service/backend_client.h"
#include "frontend/service/frontend_service.h"
#include "rpc/serve.h"

namespace {

// The engine's settings as flags: workers, scans kept, place recognition, the loop search.
void AddEngineOptions(CLI::App& app, tether::frontend::EngineOptions& options) {
  app.add_option("--workers", options.workers, "trajectories registered in parallel")
      ->check(CLI::Range(1, 64));
  app.add_option("--registration-threads", options.registration_threads,
                 "threads per registration")
      ->check(CLI::Range(1, 64));
  app.add_flag("--keep-scans", options.keep_scans,
               "keep every scan's whole cloud (zstd) for ExportScans; else only keyframe clouds");
  app.add_flag("!--no-place-recognition", options.places.enabled,
               "no Scan Context search for closures with other trajectories (no inter-robot edges)");
  app.add_option("--place-surface-agreement", options.places.min_surface_agreement,
                 "share of a recognised place's points that must lie on the matched keyframe's surfaces (0: not checked)")
      ->check(CLI::Range(0.0, 1.0));
  auto& loops = options.loops;
  app.add_flag("!--no-loop-closure", loops.enabled, "register keyframes to odometry only");
  app.add_option("--loop-sample", loops.sample_every, "S: candidates are every S-th keyframe")
      ->check(CLI::Range(1, 1000));
  app.add_option("--loop-distance", loops.max_distance_m,
                 "E: largest distance between the estimates of a candidate pair, m")
      ->check(CLI::Range(0.1, 1000.0));
  app.add_option("--loop-overlap", loops.min_view_overlap,
                 "O: smallest estimated view overlap of a candidate pair (0: no filter)")
      ->check(CLI::Range(0.0, 1.0));
  app.add_flag("--planar-submaps-only,!--planar-estimate-registration", loops.planar_submaps_only,
               "planar trajectories: loop closures only from the submap search (correlative "
               "matching at every keyframe; the default), or also from proximity candidates "
               "registered from the estimates' guess");
  app.add_option("--drift-search-every", loops.drift_search_every,
                 "planar trajectories: every n-th keyframe runs the submap search")
      ->check(CLI::Range(1, 1000));
  app.add_option("--submap-matches-verified", loops.submap_matches_verified,
                 "planar submap search: how many of the best-scoring matches are verified")
      ->check(CLI::Range(1, 64));
  app.add_option("--submap-min-score", loops.correlative.min_score,
                 "planar submap search: mean likelihood a correlative match must reach")
      ->check(CLI::Range(0.0, 1.0));
  app.add_option("--submap-min-overlap", loops.drift_min_verified_overlap,
                 "planar submap search: registered overlap the match's refinement must reach")
      ->check(CLI::Range(0.0, 1.0));
  app.add_option("--loop-separation", loops.min_separation_m,
                 "path length between a candidate pair, m")
      ->check(CLI::Range(0.0, 1e6));
  app.add_flag("!--live-loop-search", options.settled_loop_search,
               "loop searches read the backend's latest returned poses instead of waiting for the "
               "relaxation of every loop edge before them: lower latency after a loop closure, but "
               "the verdicts (and the map) then depend on when solves return");
  app.add_option("--settle-timeout", options.settle_timeout_s,
                 "longest a loop search waits for the backend's relaxation, s")
      ->check(CLI::Range(0.1, 3600.0));
}

// Queue depths for the metrics endpoint: scans waiting for or in registration, the outbox to
// the backend, the loop searches that ran on unsettled estimates.
std::string EngineGauges(tether::frontend::FrontendEngine* e) {
  std::string out =
      "# TYPE tether_frontend_scans_in_flight gauge\n# TYPE tether_frontend_backend_reachable gauge\n"
      "# TYPE tether_frontend_outbox gauge\n# TYPE tether_frontend_delivered_total counter\n"
      "# TYPE tether_frontend_unsettled_loop_searches_total counter\n";
  out += "tether_frontend_scans_in_flight " + std::to_string(e->InFlight()) + "\n";
  out += std::string("tether_frontend_backend_reachable ") + (e->BackendReachable() ? "1" : "0") + "\n";
  out += "tether_frontend_unsettled_loop_searches_total " + std::to_string(e->UnsettledSearches()) + "\n";
  if (auto d = e->Deliveries(); d.ok()) {
    out += "tether_frontend_outbox{kind=\"node\"} " + std::to_string(d->nodes_pending) + "\n";
    out += "tether_frontend_outbox{kind=\"edge\"} " + std::to_string(d->edges_pending) + "\n";
    out += "tether_frontend_delivered_total{kind=\"node\"} " + std::to_string(d->nodes_delivered) + "\n";
    out += "tether_frontend_delivered_total{kind=\"edge\"} " + std::to_string(d->edges_delivered) + "\n";
  }
  return out;
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"tether-frontend: scan registration and keyframes for tether-server"};
  std::string listen = "127.0.0.1:50052";
  std::string backend;
  std::string data_dir;
  tether::frontend::EngineOptions options;
  int max_message_mb = 64;
  app.add_option("--listen", listen, "address to listen on (port 0: pick a free port)");
  app.add_option("--backend", backend,
                 "tether-server address HOST:PORT, or the servers of map shards 0..N-1 as A,B,...")
      ->required();
  app.add_option("--data-dir", data_dir, "folder holding the scan and keyframe store")
      ->required();
  AddEngineOptions(app, options);
  app.add_option("--max-message-mb", max_message_mb, "largest gRPC message accepted, MiB")
      ->check(CLI::Range(1, 1024));
  tether::wire::ServeOptions serve;
  std::string auth_file;
  tether::wire::AddServerAccessOptions(&app, &serve, &auth_file);
  tether::client::ChannelSecurity backend_security;  // how this frontend reaches the backend
  tether::client::AddChannelSecurityOptions(&app, &backend_security, "backend-");
  CLI11_PARSE(app, argc, argv);
  serve.listen = listen;
  serve.max_message_mb = max_message_mb;
  auto authorizer = tether::wire::MakeAuthorizer(serve, auth_file);
  if (!authorizer.ok()) {
    std::fprintf(stderr, "tether-frontend: %s\n", std::string(authorizer.status().message()).c_str());
    return 2;
  }
  if (auto s = tether::client::SetChannelSecurity(backend_security); !s.ok()) {
    std::fprintf(stderr, "tether-frontend: %s\n", std::string(s.message()).c_str());
    return 2;
  }
  spdlog::set_pattern("%Y-%m-%dT%H:%M:%S.%e %^%l%$ %v");

  const sigset_t stop_signals = tether::wire::BlockStopSignals();

  auto sink = tether::frontend::MakeBackendSink(backend);
  if (!sink.ok()) {
    std::fprintf(stderr, "tether-frontend: --backend: %s\n", std::string(sink.status().message()).c_str());
    return 2;
  }
  auto engine = tether::frontend::FrontendEngine::Open(data_dir, options, std::move(*sink));
  if (!engine.ok()) {
    std::fprintf(stderr, "tether-frontend: %s\n", std::string(engine.status().message()).c_str());
    return 1;
  }
  auto service = std::make_unique<tether::frontend::FrontendService>(engine->get(), size_t{4} << 20, 8,
                                                                     authorizer->get());

  tether::wire::ServiceMetrics metrics;
  // Queue depths: scans waiting for or in registration, and the outbox to the backend.
  metrics.SetGauges([e = engine->get()] { return EngineGauges(e); });
  serve.metrics = &metrics;
  auto server = tether::wire::StartServer(serve, {service.get()});
  if (!server.ok()) {
    std::fprintf(stderr, "tether-frontend: %s\n", std::string(server.status().message()).c_str());
    return 1;
  }
  // Health checks by service name (Kubernetes' grpc probe, `tether health --service`) too.
  if (auto* health = (*server)->GetHealthCheckService())
    health->SetServingStatus(tether::v1::Frontend::service_full_name(), true);
  auto metrics_endpoint = tether::wire::StartMetricsEndpoint(serve, &metrics);
  if (!metrics_endpoint.ok()) {
    std::fprintf(stderr, "tether-frontend: %s\n", std::string(metrics_endpoint.status().message()).c_str());
    return 1;
  }
  spdlog::info("frontend for backend {}, store in {}", backend, data_dir);

  const int signal_number = tether::wire::WaitForStopSignal(stop_signals);
  spdlog::info("signal {}: draining", signal_number);
  // Health checks answer NOT_SERVING from here on: load balancers stop sending new calls.
  if (auto* health = (*server)->GetHealthCheckService()) health->SetServingStatus(false);
  (*server)->Shutdown(std::chrono::system_clock::now() + std::chrono::seconds(10));
  service.reset();
  engine->reset();
  spdlog::info("stopped");
  return 0;
}
