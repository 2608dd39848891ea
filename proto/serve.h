#pragma once
// What both services do around their handlers: stop signals waited for on the main thread,
// a gRPC server with health checking and reflection on a listen address whose port 0 picks a
// free port, reported as "listening on HOST:PORT" on stdout.

#include <csignal>
#include <memory>
#include <string>
#include <vector>

#include <grpcpp/grpcpp.h>

#include "absl/status/statusor.h"

namespace tether::wire {

// Blocks SIGTERM and SIGINT in this thread and every thread it starts later; call it first.
sigset_t BlockStopSignals();
// Waits for one of them; returns its number.
int WaitForStopSignal(const sigset_t& signals);

struct ServeOptions {
  std::string listen;
  int max_message_mb = 64;
};

absl::StatusOr<std::unique_ptr<grpc::Server>> StartServer(
    const ServeOptions& options, const std::vector<grpc::Service*>& services);

}  // namespace tether::wire
