#include "rpc/serve.h"

#include <pthread.h>

#include <cstdio>

#include <grpcpp/ext/proto_server_reflection_plugin.h>
#include <grpcpp/health_check_service_interface.h>
#include <spdlog/spdlog.h>

#include "absl/strings/str_cat.h"
#include "common/io/file_io.h"

namespace tether::wire {

sigset_t BlockStopSignals() {
  sigset_t signals;
  sigemptyset(&signals);
  sigaddset(&signals, SIGTERM);
  sigaddset(&signals, SIGINT);
  pthread_sigmask(SIG_BLOCK, &signals, nullptr);
  return signals;
}

int WaitForStopSignal(const sigset_t& signals) {
  int signal_number = 0;
  sigwait(&signals, &signal_number);
  return signal_number;
}

void AddServerAccessOptions(CLI::App* app, ServeOptions* options, std::string* auth_file) {
  app->add_option("--tls-cert", options->tls_cert_file, "TLS certificate chain (PEM)")->check(CLI::ExistingFile);
  app->add_option("--tls-key", options->tls_key_file, "TLS private key (PEM)")->check(CLI::ExistingFile);
  app->add_option("--tls-client-ca", options->tls_client_ca_file,
                  "verify client certificates against this CA (PEM); their subject becomes an identity")
      ->check(CLI::ExistingFile);
  app->add_flag("--insecure", options->allow_insecure, "allow listening without TLS on a non-loopback address");
  app->add_option("--auth", *auth_file, "access policy (JSON: tokens and per-map grants); needs TLS")
      ->check(CLI::ExistingFile);
  app->add_option("--metrics-listen", options->metrics_listen,
                  "serve Prometheus metrics (GET /metrics) on HOST:PORT (port 0: any free port)");
  app->add_option("--log-level", options->log_level,
                  "debug logs every call (request id, method, code, time, peer); info logs refused "
                  "calls, warn the calls the service failed")
      ->check(CLI::IsMember({"debug", "info", "warn", "error"}));
  app->add_option("--shard", options->shard,
                  "K/N: hold only the maps of shard K of N (by a hash of the map name); calls for "
                  "other maps are FAILED_PRECONDITION");
  app->add_option("--rate-limit", options->rate_limit, "calls per second per client (0: no limit)")
      ->check(CLI::NonNegativeNumber);
  app->add_option("--rate-burst", options->rate_burst, "calls a client may make at once above the rate (default: 2 s of it)")
      ->check(CLI::NonNegativeNumber);
}

absl::StatusOr<std::unique_ptr<Authorizer>> MakeAuthorizer(const ServeOptions& options, const std::string& auth_file) {
  std::shared_ptr<RateLimiter> limiter;
  if (options.rate_limit > 0) {
    limiter = std::make_shared<RateLimiter>(options.rate_limit,
                                            options.rate_burst > 0 ? options.rate_burst : 2 * options.rate_limit);
  }
  routing::MapShard shard;
  if (!options.shard.empty()) {
    auto parsed = routing::ParseMapShard(options.shard);
    if (!parsed.ok()) return parsed.status();
    shard = *parsed;
  }
  if (auth_file.empty()) return std::make_unique<Authorizer>(std::nullopt, limiter, shard);
  if (options.tls_cert_file.empty()) {
    return absl::FailedPreconditionError("--auth needs TLS (--tls-cert and --tls-key): credentials never travel in clear");
  }
  auto policy = auth::AccessPolicy::Load(auth_file);
  if (!policy.ok()) return policy.status();
  return std::make_unique<Authorizer>(std::move(*policy), limiter, shard);
}

absl::StatusOr<std::unique_ptr<MetricsEndpoint>> StartMetricsEndpoint(const ServeOptions& options,
                                                                      const ServiceMetrics* metrics) {
  if (options.metrics_listen.empty()) return std::unique_ptr<MetricsEndpoint>();
  auto endpoint = MetricsEndpoint::Start(options.metrics_listen, options.allow_insecure,
                                         [metrics] { return metrics->Render(); });
  if (!endpoint.ok()) return endpoint.status();
  const std::string host = options.metrics_listen.substr(0, options.metrics_listen.rfind(':'));
  std::printf("metrics on %s:%d\n", host.c_str(), (*endpoint)->port());
  std::fflush(stdout);
  return endpoint;
}

bool IsLoopbackAddress(const std::string& listen) {
  std::string host = listen.substr(0, listen.rfind(':'));
  if (host.size() >= 2 && host.front() == '[' && host.back() == ']') host = host.substr(1, host.size() - 2);
  return host == "localhost" || host == "::1" || host.rfind("127.", 0) == 0;
}

absl::StatusOr<std::unique_ptr<grpc::Server>> StartServer(
    const ServeOptions& options, const std::vector<grpc::Service*>& services) {
  std::shared_ptr<grpc::ServerCredentials> credentials;
  if (options.tls_cert_file.empty() != options.tls_key_file.empty()) {
    return absl::InvalidArgumentError("TLS needs both a certificate and its key");
  }
  if (!options.tls_cert_file.empty()) {
    auto cert = io::ReadFile(options.tls_cert_file);
    if (!cert.ok()) return cert.status();
    auto key = io::ReadFile(options.tls_key_file);
    if (!key.ok()) return key.status();
    grpc::SslServerCredentialsOptions ssl;
    ssl.pem_key_cert_pairs.push_back({*key, *cert});
    if (!options.tls_client_ca_file.empty()) {
      auto ca = io::ReadFile(options.tls_client_ca_file);
      if (!ca.ok()) return ca.status();
      ssl.pem_root_certs = *ca;
      ssl.client_certificate_request = GRPC_SSL_REQUEST_CLIENT_CERTIFICATE_AND_VERIFY;
    }
    credentials = grpc::SslServerCredentials(ssl);
  } else {
    if (!options.tls_client_ca_file.empty()) return absl::InvalidArgumentError("a client CA needs TLS (a certificate and key)");
    if (!IsLoopbackAddress(options.listen) && !options.allow_insecure) {
      return absl::FailedPreconditionError(absl::StrCat(
          "refusing to listen without TLS on ", options.listen,
          ", which is not loopback: give a certificate and key, or allow it explicitly (--insecure)"));
    }
    credentials = grpc::InsecureServerCredentials();
  }
  spdlog::set_level(spdlog::level::from_str(options.log_level));
  grpc::EnableDefaultHealthCheckService(true);
  grpc::reflection::InitProtoReflectionServerBuilderPlugin();
  grpc::ServerBuilder builder;
  int bound_port = 0;
  builder.AddListeningPort(options.listen, credentials, &bound_port);
  builder.SetMaxReceiveMessageSize(options.max_message_mb << 20);
  builder.SetMaxSendMessageSize(options.max_message_mb << 20);
  for (grpc::Service* service : services) builder.RegisterService(service);
  if (options.metrics) {
    std::vector<std::unique_ptr<grpc::experimental::ServerInterceptorFactoryInterface>> interceptors;
    interceptors.push_back(options.metrics->MakeInterceptorFactory());
    builder.experimental().SetInterceptorCreators(std::move(interceptors));
  }
  std::unique_ptr<grpc::Server> server = builder.BuildAndStart();
  if (!server || bound_port == 0) {
    return absl::UnavailableError(absl::StrCat("cannot listen on ", options.listen));
  }
  const std::string host = options.listen.substr(0, options.listen.rfind(':'));
  std::printf("listening on %s:%d\n", host.c_str(), bound_port);
  std::fflush(stdout);
  return server;
}

}  // namespace tether::wire
