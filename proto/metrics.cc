#include "proto/metrics.h"

#include <arpa/inet.h>
#include <netinet/in.h>
#include <poll.h>
#include <sys/socket.h>
#include <unistd.h>

#include <chrono>
#include <cstdio>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "proto/serve.h"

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

// One call: started when the interceptor is made (the call arrived), recorded when its status
// is sent.
class MetricsInterceptor final : public grpc::experimental::Interceptor {
 public:
  MetricsInterceptor(ServiceMetrics* metrics, std::string method)
      : metrics_(metrics), method_(std::move(method)), started_(std::chrono::steady_clock::now()) {}
  void Intercept(grpc::experimental::InterceptorBatchMethods* methods) override {
    if (methods->QueryInterceptionHookPoint(grpc::experimental::InterceptionHookPoints::PRE_SEND_STATUS)) {
      const double seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - started_).count();
      metrics_->Record(method_, CodeName(methods->GetSendStatus().error_code()), seconds);
    }
    methods->Proceed();
  }

 private:
  ServiceMetrics* metrics_;
  std::string method_;
  std::chrono::steady_clock::time_point started_;
};

class MetricsInterceptorFactory final : public grpc::experimental::ServerInterceptorFactoryInterface {
 public:
  explicit MetricsInterceptorFactory(ServiceMetrics* metrics) : metrics_(metrics) {}
  grpc::experimental::Interceptor* CreateServerInterceptor(grpc::experimental::ServerRpcInfo* info) override {
    return new MetricsInterceptor(metrics_, info->method() ? info->method() : "unknown");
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
