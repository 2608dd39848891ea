#pragma once
// grpc.health.v1.Health/Check against any gRPC server: what container health checks, load
// balancers and `tether health` ask. Both tether services answer it (SERVING while they accept
// work, NOT_SERVING once they drain).

#include <memory>
#include <string>

#include <grpcpp/grpcpp.h>

#include "absl/status/statusor.h"

namespace tether::client {

// grpc.health.v1.HealthCheckResponse.ServingStatus.
enum class ServingStatus { kUnknown = 0, kServing = 1, kNotServing = 2, kServiceUnknown = 3 };

const char* ServingStatusName(ServingStatus status);

// Asks `channel` for the status of `service` ("" = the whole server) within `timeout_s`.
// An RPC failure (unreachable, deadline, NOT_FOUND for an unknown service) is the error.
absl::StatusOr<ServingStatus> CheckHealth(const std::shared_ptr<grpc::Channel>& channel,
                                          const std::string& service, double timeout_s);

}  // namespace tether::client
