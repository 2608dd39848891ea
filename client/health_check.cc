#include "client/health_check.h"

#include <chrono>
#include <cstdint>
#include <future>
#include <vector>

#include <grpcpp/generic/generic_stub.h>

#include "absl/strings/str_cat.h"
#include "client/pose_graph_client.h"

namespace tether::client {
namespace {

// The two health messages are tiny; they are encoded by hand so that no copy of
// grpc/health/v1/health.proto has to be compiled in. HealthCheckRequest { string service = 1; }:
// tag 0x0A, varint length, bytes.
std::string EncodeRequest(const std::string& service) {
  if (service.empty()) return {};
  std::string bytes(1, '\x0A');
  for (uint64_t n = service.size(); ; n >>= 7) {
    if (n < 0x80) {
      bytes.push_back(static_cast<char>(n));
      break;
    }
    bytes.push_back(static_cast<char>((n & 0x7F) | 0x80));
  }
  return bytes + service;
}

// HealthCheckResponse { ServingStatus status = 1; }: tag 0x08 then a small varint; an empty
// message is status 0 (UNKNOWN), as proto3 omits defaults.
absl::StatusOr<ServingStatus> DecodeResponse(const std::string& bytes) {
  if (bytes.empty()) return ServingStatus::kUnknown;
  if (bytes.size() == 2 && bytes[0] == '\x08' && static_cast<uint8_t>(bytes[1]) <= 3)
    return static_cast<ServingStatus>(bytes[1]);
  return absl::DataLossError(absl::StrCat("unexpected health response of ", bytes.size(), " bytes"));
}

}  // namespace

const char* ServingStatusName(ServingStatus status) {
  switch (status) {
    case ServingStatus::kServing: return "SERVING";
    case ServingStatus::kNotServing: return "NOT_SERVING";
    case ServingStatus::kServiceUnknown: return "SERVICE_UNKNOWN";
    case ServingStatus::kUnknown: break;
  }
  return "UNKNOWN";
}

absl::StatusOr<ServingStatus> CheckHealth(const std::shared_ptr<grpc::Channel>& channel,
                                          const std::string& service, double timeout_s) {
  grpc::GenericStub stub(channel);
  grpc::ClientContext context;
  context.set_deadline(std::chrono::system_clock::now() +
                       std::chrono::milliseconds(static_cast<int64_t>(timeout_s * 1000)));
  context.set_wait_for_ready(true);  // a server still starting is waited for, up to the deadline
  const std::string request_bytes = EncodeRequest(service);
  grpc::Slice request_slice(request_bytes);
  grpc::ByteBuffer request(&request_slice, 1), response;
  std::promise<grpc::Status> done;
  stub.UnaryCall(&context, "/grpc.health.v1.Health/Check", grpc::StubOptions(), &request,
                 &response, [&done](grpc::Status status) { done.set_value(std::move(status)); });
  const grpc::Status status = done.get_future().get();
  if (!status.ok()) return FromGrpc(status);
  std::vector<grpc::Slice> slices;
  if (!response.Dump(&slices).ok()) return absl::DataLossError("unreadable health response");
  std::string bytes;
  for (const auto& slice : slices)
    bytes.append(reinterpret_cast<const char*>(slice.begin()), slice.size());
  return DecodeResponse(bytes);
}

}  // namespace tether::client
