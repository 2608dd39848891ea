#include "client/pose_graph_client.h"

#include "common/routing/map_shards.h"

#include <chrono>

#include "absl/strings/str_cat.h"
#include "rpc/wire.h"

namespace tether::client {

absl::Status FromGrpc(const grpc::Status& status) { return wire::FromGrpcStatus(status); }

PoseGraphClient::PoseGraphClient(std::shared_ptr<grpc::Channel> channel)
    : channel_(std::move(channel)), stub_(v1::PoseGraph::NewStub(channel_)) {}

std::shared_ptr<grpc::Channel> PoseGraphClient::MakeChannel(const std::string& target) {
  grpc::ChannelArguments args;
  args.SetMaxReceiveMessageSize(64 << 20);
  args.SetMaxSendMessageSize(64 << 20);
  args.SetInt(GRPC_ARG_INITIAL_RECONNECT_BACKOFF_MS, 100);
  args.SetInt(GRPC_ARG_MIN_RECONNECT_BACKOFF_MS, 100);
  args.SetInt(GRPC_ARG_MAX_RECONNECT_BACKOFF_MS, 1000);
  auto credentials = ChannelCredentials(&args);
  return grpc::CreateCustomChannel(target, credentials, args);
}

absl::StatusOr<std::unique_ptr<PoseGraphClient>> PoseGraphClient::Connect(
    const std::string& target, double timeout_s) {
  auto channel = MakeChannel(target);
  const auto deadline =
      std::chrono::system_clock::now() + std::chrono::milliseconds(int64_t(timeout_s * 1000));
  if (!channel->WaitForConnected(deadline)) {
    return absl::UnavailableError(absl::StrCat("cannot connect to ", target));
  }
  return std::make_unique<PoseGraphClient>(std::move(channel));
}

absl::StatusOr<v1::ImportGraphResponse> PoseGraphClient::ImportG2o(
    const v1::ImportOptions& options, const std::string& text, size_t chunk_bytes) {
  grpc::ClientContext context;
  v1::ImportGraphResponse response;
  auto writer = stub_->ImportGraph(&context, &response);
  v1::ImportGraphRequest request;
  *request.mutable_options() = options;
  bool open = writer->Write(request);
  for (size_t offset = 0; open && offset < text.size(); offset += chunk_bytes) {
    request.Clear();
    request.set_chunk(text.substr(offset, chunk_bytes));
    open = writer->Write(request);
  }
  writer->WritesDone();
  const grpc::Status status = writer->Finish();
  if (!status.ok()) return FromGrpc(status);
  return response;
}

absl::StatusOr<std::string> PoseGraphClient::Export(const v1::ExportGraphRequest& request,
                                                    uint64_t* revision) {
  grpc::ClientContext context;
  auto reader = stub_->ExportGraph(&context, request);
  v1::ExportGraphResponse chunk;
  std::string text;
  while (reader->Read(&chunk)) {
    text += chunk.chunk();
    if (revision) *revision = chunk.revision();
  }
  const grpc::Status status = reader->Finish();
  if (!status.ok()) return FromGrpc(status);
  return text;
}

absl::StatusOr<std::vector<v1::PoseEntry>> PoseGraphClient::AllPoses(const std::string& map,
                                                                     const std::string& trajectory,
                                                                     uint64_t* revision,
                                                                     uint32_t page_size,
                                                                     double timeout_s,
                                                                     std::vector<v1::TrajectoryAnchor>* anchors) {
  std::vector<v1::PoseEntry> poses;
  v1::GetPosesRequest request;
  request.set_map(map);
  request.set_trajectory(trajectory);
  request.set_page_size(page_size);
  for (;;) {
    grpc::ClientContext context;
    if (timeout_s > 0) {
      context.set_deadline(std::chrono::system_clock::now() +
                           std::chrono::milliseconds(static_cast<int64_t>(timeout_s * 1e3)));
    }
    v1::GetPosesResponse response;
    const grpc::Status status = stub_->GetPoses(&context, request, &response);
    if (!status.ok()) return FromGrpc(status);
    if (revision) *revision = response.revision();
    for (auto& p : *response.mutable_poses()) poses.push_back(std::move(p));
    if (response.next_page_token().empty()) {
      if (anchors) anchors->assign(response.anchors().begin(), response.anchors().end());
      break;
    }
    request.set_page_token(response.next_page_token());
  }
  return poses;
}

std::string AddressOfMap(const std::string& addresses, const std::string& map) {
  auto address = routing::AddressForMap(addresses, map);
  return address.ok() ? *address : addresses;
}

std::unique_ptr<v1::Frontend::Stub> ConnectFrontend(const std::string& target) {
  auto channel = PoseGraphClient::MakeChannel(target);
  if (!channel->WaitForConnected(std::chrono::system_clock::now() + std::chrono::seconds(5))) {
    return nullptr;
  }
  return v1::Frontend::NewStub(channel);
}

}  // namespace tether::client
