#pragma once
// What both services do around their handlers: stop signals waited for on the main thread,
// a gRPC server with health checking and reflection on a listen address whose port 0 picks a
// free port, reported as "listening on HOST:PORT" on stdout; TLS when given a certificate.

#include <csignal>
#include <memory>
#include <string>
#include <vector>

#include <CLI/CLI.hpp>
#include <grpcpp/grpcpp.h>

#include "absl/status/statusor.h"
#include "rpc/auth.h"
#include "rpc/metrics.h"

namespace tether::wire {

// Blocks SIGTERM and SIGINT in this thread and every thread it starts later; call it first.
sigset_t BlockStopSignals();
// Waits for one of them; returns its number.
int WaitForStopSignal(const sigset_t& signals);

struct ServeOptions {
  std::string listen;
  int max_message_mb = 64;
  // TLS: the server's certificate chain and key (PEM files); with a client CA, client
  // certificates are requested and verified when presented (identity for authorisation).
  std::string tls_cert_file, tls_key_file, tls_client_ca_file;
  // Without TLS the server listens only on loopback unless this is set.
  bool allow_insecure = false;
  // Calls per second per client (0: no limit) and the burst allowed above that rate.
  double rate_limit = 0.0, rate_burst = 0.0;
  // Prometheus metrics: where to serve them (empty: nowhere) and what records the calls.
  std::string metrics_listen;
  ServiceMetrics* metrics = nullptr;
  // "K/N": this service holds the maps of shard K of N (common/routing/map_shards.h).
  std::string shard;
  // debug (a line per call), info, warn or error.
  std::string log_level = "info";
};

// --tls-cert, --tls-key, --tls-client-ca, --insecure, --auth FILE, --rate-limit, --rate-burst,
// --metrics-listen, --shard and --log-level on a service's command line.
void AddServerAccessOptions(CLI::App* app, ServeOptions* options, std::string* auth_file);
// The authoriser the options ask for: open without --auth; with it, the policy file loaded
// (InvalidArgument when it is bad, FailedPrecondition without TLS: tokens never travel in clear);
// with the rate limit when one is set and the map shard when one is given.
absl::StatusOr<std::unique_ptr<Authorizer>> MakeAuthorizer(const ServeOptions& options, const std::string& auth_file);

// The metrics endpoint options.metrics_listen asks for (null when it is empty), serving
// `metrics`; prints "metrics on HOST:PORT" on stdout.
absl::StatusOr<std::unique_ptr<MetricsEndpoint>> StartMetricsEndpoint(const ServeOptions& options,
                                                                      const ServiceMetrics* metrics);

// Whether HOST:PORT names a loopback host (127.x, ::1, localhost).
bool IsLoopbackAddress(const std::string& listen);

absl::StatusOr<std::unique_ptr<grpc::Server>> StartServer(
    const ServeOptions& options, const std::vector<grpc::Service*>& services);

}  // namespace tether::wire
