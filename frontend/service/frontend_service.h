#pragma once
// tether.v1.Frontend over the callback API: handlers decode and validate, hand scans to the
// engine's workers and answer from the engine's completion callbacks, so no registration and
// no backend call runs on a gRPC thread.

#include <atomic>
#include <condition_variable>
#include <mutex>

#include "absl/status/statusor.h"
#include "frontend/engine/frontend_engine.h"
#include "frontend/service/scan_decode.h"
#include "rpc/auth.h"
#include "tether/v1/frontend.grpc.pb.h"

namespace tether::frontend {

void EncodeReply(const ScanReply& reply, v1::ScanResult* out);

class FrontendService final : public v1::Frontend::CallbackService {
 public:
  // `authorizer`: who may map into or read which map (null: everyone); outlives the service.
  explicit FrontendService(FrontendEngine* engine, size_t max_points = size_t{4} << 20,
                           size_t max_in_flight_per_stream = 8, const wire::Authorizer* authorizer = nullptr);
  ~FrontendService() override;  // waits for the blocking calls it started

  grpc::ServerUnaryReactor* SubmitScan(grpc::CallbackServerContext* context,
                                       const v1::Scan* request, v1::ScanResult* response) override;
  grpc::ServerBidiReactor<v1::Scan, v1::ScanResult>* StreamScans(
      grpc::CallbackServerContext* context) override;
  grpc::ServerUnaryReactor* Flush(grpc::CallbackServerContext* context,
                                  const v1::FlushRequest* request,
                                  v1::FlushResponse* response) override;
  grpc::ServerUnaryReactor* GetLoopClosures(grpc::CallbackServerContext* context,
                                            const v1::GetLoopClosuresRequest* request,
                                            v1::GetLoopClosuresResponse* response) override;
  grpc::ServerUnaryReactor* GetScanPoses(grpc::CallbackServerContext* context,
                                         const v1::GetScanPosesRequest* request,
                                         v1::GetScanPosesResponse* response) override;
  grpc::ServerWriteReactor<v1::ExportedScan>* ExportScans(
      grpc::CallbackServerContext* context, const v1::ExportScansRequest* request) override;

 private:
  // Runs `body` on its own thread (it may wait on the backend), then finishes the call.
  void RunBlocking(grpc::ServerUnaryReactor* reactor, std::function<absl::Status()> body);
  // Runs `body` on its own thread, counted like RunBlocking's so that destruction waits.
  void RunDetached(std::function<void()> body);

  FrontendEngine* engine_;
  size_t max_points_;
  size_t max_in_flight_per_stream_;
  const wire::Authorizer open_;
  const wire::Authorizer* authorizer_;
  std::mutex blocking_mutex_;
  std::condition_variable blocking_done_;
  int blocking_calls_ = 0;
};

}  // namespace tether::frontend
