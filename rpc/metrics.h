#pragma once
// Prometheus metrics of a service: every RPC counted by method and status code, with a
// latency histogram per method (a gRPC server interceptor records them), plus whatever gauges
// the service adds (graph sizes, solve times), served as text on GET /metrics from a small
// HTTP/1.0 endpoint of its own.

#include <atomic>
#include <functional>
#include <map>
#include <memory>
#include <mutex>
#include <string>
#include <thread>
#include <utility>
#include <vector>

#include <grpcpp/support/server_interceptor.h>

#include "absl/status/statusor.h"

namespace tether::wire {

class ServiceMetrics {
 public:
  void Record(const std::string& method, const std::string& code, double seconds);
  // Extra exposition text (the service's gauges), rendered on every scrape.
  void SetGauges(std::function<std::string()> gauges);
  std::string Render() const;
  std::unique_ptr<grpc::experimental::ServerInterceptorFactoryInterface> MakeInterceptorFactory();

 private:
  struct Histogram {
    std::vector<uint64_t> buckets;  // per upper bound in kBounds, not cumulative
    uint64_t count = 0;
    double sum = 0.0;
  };
  mutable std::mutex mutex_;
  std::map<std::pair<std::string, std::string>, uint64_t> calls_;  // (method, code)
  std::map<std::string, Histogram> latency_;
  std::function<std::string()> gauges_;
};

class MetricsEndpoint {
 public:
  // Listens on HOST:PORT (port 0: a free one); loopback only unless `allow_remote`.
  static absl::StatusOr<std::unique_ptr<MetricsEndpoint>> Start(const std::string& listen, bool allow_remote,
                                                                std::function<std::string()> render);
  ~MetricsEndpoint();
  int port() const { return port_; }

 private:
  MetricsEndpoint() = default;
  void Serve();
  int socket_ = -1;
  int port_ = 0;
  std::atomic<bool> stopping_{false};
  std::function<std::string()> render_;
  std::thread thread_;
};

}  // namespace tether::wire
