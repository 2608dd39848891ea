#include "rpc/metrics.h"

#include <arpa/inet.h>
#include <netinet/in.h>
#include <poll.h>
#include <sys/socket.h>
#include <unistd.h>

#include <atomic>
#include <chrono>
#include <cstdio>
#include <map>

#include <spdlog/spdlog.h>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "rpc/serve.h"

namespace tether::wire {

namespace {

constexpr double kBounds[] = {0.0005, 0.001, 0.0025, 0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1, 2.5, 5, 10};
constexpr size_t kBucketCount = sizeof(kBounds) / sizeof(kBounds[0]);

const char* CodeName(grpc::StatusCode code) {
  switch (code) {
    case grpc::StatusCode::OK: return "OK";
    case grpc::StatusCode::CANCELLED: return "CANCELLED";
    case grpc::StatusCode::INVALID_ARGUMENT: return "INVALID_ARGUMENT";
    case grpc::StatusCode::DEADLINE_EXCEEDED: return "DEADLINE_EXCEEDED";
    case grpc::StatusCode::NOT_FOUND: return "NOT_FOUND";
    case grpc::StatusCode::ALREADY_EXISTS: return "ALREADY_EXISTS";
    case grpc::StatusCode::PERMISSION_DENIED: return "PERMISSION_DENIED";
    case grpc::StatusCode::RESOURCE_EXHAUSTED: return "RESOURCE_EXHAUSTED";
    case grpc::StatusCode::FAILED_PRECONDITION: return "FAILED_PRECONDITION";
    case grpc::StatusCode::ABORTED: return "ABORTED";
    case grpc::StatusCode::UNAVAILABLE: return "UNAVAILABLE";
    case grpc::StatusCode::UNAUTHENTICATED: return "UNAUTHENTICATED";
    case grpc::StatusCode::INTERNAL: return "INTERNAL";
    default: return "OTHER";
  }
}

// A request id a client sent (x-request-id), kept if it is short and printable; else a new one.
std::string RequestId(const std::multimap<grpc::string_ref, grpc::string_ref>* metadata) {
  if (metadata) {
    const auto it = metadata->find("x-request-id");
    if (it != metadata->end() && !it->second.empty() && it->second.size() <= 64) {
      std::string id(it->second.data(), it->second.size());
      bool printable = true;
      for (const char c : id) printable = printable && c > ' ' && c < 127 && c != '"';
      if (printable) return id;
    }
  }
  static std::atomic<uint64_t> counter{0};
  static const uint64_t process_salt =
      static_cast<uint64_t>(std::chrono::steady_clock::now().time_since_epoch().count()) ^
      (static_cast<uint64_t>(::getpid()) << 32);
  return absl::StrFormat("%016x", process_salt * 0x9E3779B97F4A7C15ull + counter.fetch_add(1));
}

// One call: started when the interceptor is made (the call arrived), recorded when its status
// is sent. Each call has a request id (the client's x-request-id, or one made here), returned
// in the initial metadata and named in the call's log line: one structured line per call, at
// debug level when it succeeded, info when the caller's request was refused, warn when the
// service failed it (INTERNAL, UNAVAILABLE, RESOURCE_EXHAUSTED, ...).
class MetricsInterceptor final : public grpc::experimental::Interceptor {
 public:
  MetricsInterceptor(ServiceMetrics* metrics, grpc::experimental::ServerRpcInfo* info)
      : metrics_(metrics),
        info_(info),
        method_(info->method() ? info->method() : "unknown"),
        started_(std::chrono::steady_clock::now()) {}
  void Intercept(grpc::experimental::InterceptorBatchMethods* methods) override {
    using grpc::experimental::InterceptionHookPoints;
    if (methods->QueryInterceptionHookPoint(InterceptionHookPoints::POST_RECV_INITIAL_METADATA)) {
      request_id_ = RequestId(methods->GetRecvInitialMetadata());
    }
    if (methods->QueryInterceptionHookPoint(InterceptionHookPoints::PRE_SEND_INITIAL_METADATA)) {
      if (request_id_.empty()) request_id_ = RequestId(nullptr);
      methods->GetSendInitialMetadata()->emplace("x-request-id", request_id_);
    }
    if (methods->QueryInterceptionHookPoint(InterceptionHookPoints::PRE_SEND_STATUS)) {
      const double seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - started_).count();
      const grpc::Status status = methods->GetSendStatus();
      metrics_->Record(method_, CodeName(status.error_code()), seconds);
      Log(status, seconds);
    }
    methods->Proceed();
  }

 private:
  void Log(const grpc::Status& status, double seconds) const {
    using grpc::StatusCode;
    const StatusCode code = status.error_code();
    const bool service_failure = code == StatusCode::INTERNAL || code == StatusCode::UNAVAILABLE ||
                                 code == StatusCode::RESOURCE_EXHAUSTED || code == StatusCode::DATA_LOSS ||
                                 code == StatusCode::UNKNOWN || code == StatusCode::ABORTED;
    const spdlog::level::level_enum level = code == StatusCode::OK ? spdlog::level::debug
                                            : service_failure       ? spdlog::level::warn
                                                                    : spdlog::level::info;
    if (!spdlog::should_log(level)) return;
    const grpc::ServerContextBase* context = info_->server_context();
    spdlog::log(level, "rpc id={} method={} code={} ms={:.3f} peer={}{}", request_id_, method_,
                CodeName(code), seconds * 1e3, context ? context->peer() : "unknown",
                status.ok() ? "" : absl::StrCat(" message=\"", status.error_message(), "\""));
  }

  ServiceMetrics* metrics_;
  grpc::experimental::ServerRpcInfo* info_;
  std::string method_;
  std::string request_id_;
  std::chrono::steady_clock::time_point started_;
};

class MetricsInterceptorFactory final : public grpc::experimental::ServerInterceptorFactoryInterface {
 public:
  explicit MetricsInterceptorFactory(ServiceMetrics* metrics) : metrics_(metrics) {}
  grpc::experimental::Interceptor* CreateServerInterceptor(grpc::experimental::ServerRpcInfo* info) override {
    return new MetricsInterceptor(metrics_, info);
  }

 private:
  ServiceMetrics* metrics_;
};

}  // namespace

void ServiceMetrics::Record(const std::string& method, const std::string& code, double seconds) {
  std::lock_guard<std::mutex> lock(mutex_);
  ++calls_[{method, code}];
  Histogram& h = latency_[method];
  if (h.buckets.empty()) h.buckets.assign(kBucketCount, 0);
  for (size_t i = 0; i < kBucketCount; ++i) {
    if (seconds <= kBounds[i]) {
      ++h.buckets[i];
      break;
    }
  }
  ++h.count;
  h.sum += seconds;
}

void ServiceMetrics::SetGauges(std::function<std::string()> gauges) {
  std::lock_guard<std::mutex> lock(mutex_);
  gauges_ = std::move(gauges);
}

std::string ServiceMetrics::Render() const {
  std::function<std::string()> gauges;
  std::string out;
  {
    std::lock_guard<std::mutex> lock(mutex_);
    gauges = gauges_;
    out += "# HELP tether_rpc_total RPCs answered, by method and status code.\n# TYPE tether_rpc_total counter\n";
    for (const auto& [key, n] : calls_) {
      absl::StrAppend(&out, "tether_rpc_total{method=\"", key.first, "\",code=\"", key.second, "\"} ", n, "\n");
    }
    out += "# HELP tether_rpc_duration_seconds From a call's arrival to its status.\n"
           "# TYPE tether_rpc_duration_seconds histogram\n";
    for (const auto& [method, h] : latency_) {
      uint64_t cumulative = 0;
      for (size_t i = 0; i < kBucketCount; ++i) {
        cumulative += h.buckets[i];
        absl::StrAppend(&out, "tether_rpc_duration_seconds_bucket{method=\"", method, "\",le=\"",
                        absl::StrFormat("%g", kBounds[i]), "\"} ", cumulative, "\n");
      }
      absl::StrAppend(&out, "tether_rpc_duration_seconds_bucket{method=\"", method, "\",le=\"+Inf\"} ", h.count, "\n");
      absl::StrAppend(&out, "tether_rpc_duration_seconds_sum{method=\"", method, "\"} ", absl::StrFormat("%.6f", h.sum),
                      "\n");
      absl::StrAppend(&out, "tether_rpc_duration_seconds_count{method=\"", method, "\"} ", h.count, "\n");
    }
  }
  if (gauges) out += gauges();
  return out;
}

std::unique_ptr<grpc::experimental::ServerInterceptorFactoryInterface> ServiceMetrics::MakeInterceptorFactory() {
  return std::make_unique<MetricsInterceptorFactory>(this);
}

absl::StatusOr<std::unique_ptr<MetricsEndpoint>> MetricsEndpoint::Start(const std::string& listen, bool allow_remote,
                                                                        std::function<std::string()> render) {
  const size_t colon = listen.rfind(':');
  if (colon == std::string::npos) return absl::InvalidArgumentError("metrics: the address must be HOST:PORT");
  const std::string host = listen.substr(0, colon);
  if (!IsLoopbackAddress(listen) && !allow_remote) {
    return absl::FailedPreconditionError(
        absl::StrCat("metrics: refusing to serve on ", listen, ", which is not loopback, without --insecure"));
  }
  sockaddr_in address{};
  address.sin_family = AF_INET;
  address.sin_port = htons(static_cast<uint16_t>(std::stoi(listen.substr(colon + 1))));
  if (inet_pton(AF_INET, host == "localhost" ? "127.0.0.1" : host.c_str(), &address.sin_addr) != 1) {
    return absl::InvalidArgumentError(absl::StrCat("metrics: '", host, "' is not an IPv4 address"));
  }
  std::unique_ptr<MetricsEndpoint> endpoint(new MetricsEndpoint());
  endpoint->render_ = std::move(render);
  endpoint->socket_ = socket(AF_INET, SOCK_STREAM, 0);
  const int yes = 1;
  setsockopt(endpoint->socket_, SOL_SOCKET, SO_REUSEADDR, &yes, sizeof yes);
  if (endpoint->socket_ < 0 || bind(endpoint->socket_, reinterpret_cast<sockaddr*>(&address), sizeof address) != 0 ||
      ::listen(endpoint->socket_, 16) != 0) {
    return absl::UnavailableError(absl::StrCat("metrics: cannot listen on ", listen));
  }
  socklen_t length = sizeof address;
  getsockname(endpoint->socket_, reinterpret_cast<sockaddr*>(&address), &length);
  endpoint->port_ = ntohs(address.sin_port);
  MetricsEndpoint* raw = endpoint.get();
  endpoint->thread_ = std::thread([raw] { raw->Serve(); });
  return endpoint;
}

void MetricsEndpoint::Serve() {
  while (!stopping_) {
    pollfd p{socket_, POLLIN, 0};
    if (poll(&p, 1, 200) <= 0) continue;
    const int client = accept(socket_, nullptr, nullptr);
    if (client < 0) continue;
    // One request per connection; its path is not looked at: everything here is /metrics.
    char request[4096];
    pollfd c{client, POLLIN, 0};
    if (poll(&c, 1, 1000) > 0) (void)read(client, request, sizeof request);
    const std::string body = render_();
    const std::string response =
        absl::StrCat("HTTP/1.0 200 OK\r\nContent-Type: text/plain; version=0.0.4\r\nContent-Length: ", body.size(),
                     "\r\nConnection: close\r\n\r\n", body);
    for (size_t sent = 0; sent < response.size();) {
      const ssize_t n = write(client, response.data() + sent, response.size() - sent);
      if (n <= 0) break;
      sent += static_cast<size_t>(n);
    }
    close(client);
  }
}

MetricsEndpoint::~MetricsEndpoint() {
  stopping_ = true;
  if (thread_.joinable()) thread_.join();
  if (socket_ >= 0) close(socket_);
}

}  // namespace tether::wire
