#include "frontend/service/backend_client.h"

#include <chrono>

#include "absl/strings/str_cat.h"
#include "common/routing/map_shards.h"
#include "rpc/wire.h"

namespace tether::frontend {
namespace {

absl::Status Annotate(const grpc::Status& status, const std::string& target) {
  const absl::Status s = wire::FromGrpcStatus(status);
  if (s.ok()) return s;
  return absl::Status(s.code(), absl::StrCat("backend ", target, ": ", s.message()));
}

}  // namespace

GrpcBackendSink::GrpcBackendSink(const std::string& target, double call_timeout_s)
    : target_(target),
      call_timeout_s_(call_timeout_s),
      client_(client::PoseGraphClient::MakeChannel(target)) {}

void GrpcBackendSink::SetDeadline(grpc::ClientContext* context, double seconds) const {
  context->set_deadline(std::chrono::system_clock::now() +
                        std::chrono::milliseconds(static_cast<int64_t>(seconds * 1e3)));
}

absl::Status GrpcBackendSink::EnsureTrajectory(const std::string& map,
                                               const std::string& trajectory, bool planar) {
  {
    std::lock_guard<std::mutex> lock(mutex_);
    if (ensured_.count({map, trajectory})) return absl::OkStatus();
  }
  {
    grpc::ClientContext context;
    SetDeadline(&context, call_timeout_s_);
    v1::CreateMapRequest request;
    request.set_name(map);
    v1::CreateMapResponse response;
    if (auto s = Annotate(client_.stub().CreateMap(&context, request, &response), target_);
        !s.ok()) {
      return s;
    }
  }
  grpc::ClientContext context;
  SetDeadline(&context, call_timeout_s_);
  v1::AddTrajectoryRequest request;
  request.set_map(map);
  request.set_name(trajectory);
  request.set_planar(planar);
  v1::AddTrajectoryResponse response;
  if (auto s = Annotate(client_.stub().AddTrajectory(&context, request, &response), target_);
      !s.ok()) {
    return s;
  }
  std::lock_guard<std::mutex> lock(mutex_);
  ensured_.insert({map, trajectory});
  return absl::OkStatus();
}

absl::Status GrpcBackendSink::AddNodes(const std::string& map,
                                       const std::vector<graph::Node>& nodes) {
  grpc::ClientContext context;
  SetDeadline(&context, call_timeout_s_);
  v1::AddNodesRequest request;
  request.set_map(map);
  for (const graph::Node& n : nodes) {
    v1::Node* out = request.add_nodes();
    out->set_id(n.id);
    out->set_trajectory(n.trajectory);
    out->set_stamp_ns(n.stamp_ns);
    wire::ToProto(n.T_map_node, out->mutable_t_map_node());
  }
  v1::AddNodesResponse response;
  const absl::Status s = Annotate(client_.stub().AddNodes(&context, request, &response), target_);
  if (s.code() == absl::StatusCode::kNotFound) {
    // The map or trajectory went away (deleted, or a backend with a new data dir).
    std::lock_guard<std::mutex> lock(mutex_);
    ensured_.clear();
  }
  return s;
}

absl::Status GrpcBackendSink::AddEdges(const std::string& map,
                                       const std::vector<graph::Edge>& edges) {
  grpc::ClientContext context;
  SetDeadline(&context, call_timeout_s_);
  v1::AddEdgesRequest request;
  request.set_map(map);
  for (const graph::Edge& e : edges) wire::ToProto(e, request.add_edges());
  v1::AddEdgesResponse response;
  return Annotate(client_.stub().AddEdges(&context, request, &response), target_);
}

absl::StatusOr<BackendOptimizeResult> GrpcBackendSink::Optimize(const std::string& map,
                                                                bool robust) {
  grpc::ClientContext context;
  SetDeadline(&context, 600.0);
  v1::OptimizeRequest request;
  request.set_map(map);
  request.set_robust(robust ? v1::ROBUST_MODE_GNC : v1::ROBUST_MODE_NONE);
  v1::OptimizeResponse response;
  if (auto s = Annotate(client_.stub().Optimize(&context, request, &response), target_); !s.ok()) {
    return s;
  }
  BackendOptimizeResult r;
  r.revision = response.summary().revision();
  r.final_chi2 = response.summary().final_chi2();
  r.iterations = static_cast<int>(response.summary().iterations());
  r.seconds = response.summary().seconds();
  r.rejected_edge_ids.assign(response.summary().rejected_edge_ids().begin(),
                             response.summary().rejected_edge_ids().end());
  return r;
}

absl::StatusOr<BackendPoses> GrpcBackendSink::Poses(const std::string& map,
                                                    const std::string& trajectory) {
  BackendPoses out;
  auto poses = client_.AllPoses(map, trajectory, &out.revision, 0, call_timeout_s_);
  if (!poses.ok()) {
    return absl::Status(poses.status().code(),
                        absl::StrCat("backend ", target_, ": ", poses.status().message()));
  }
  for (const v1::PoseEntry& p : *poses) {
    if (!p.optimized()) continue;
    auto pose = wire::FromProto(p.t_map_node(), "backend pose");
    if (!pose.ok()) return pose.status();
    out.optimized[p.id()] = *pose;
  }
  return out;
}

BackendSink& ShardedBackendSink::For(const std::string& map) {
  return *shards_[routing::ShardOfMap(map, static_cast<uint32_t>(shards_.size()))];
}

absl::StatusOr<std::unique_ptr<BackendSink>> MakeBackendSink(const std::string& addresses) {
  auto split = routing::SplitAddresses(addresses);
  if (!split.ok()) return split.status();
  if (split->size() == 1) return std::unique_ptr<BackendSink>(std::make_unique<GrpcBackendSink>(split->front()));
  std::vector<std::unique_ptr<BackendSink>> shards;
  for (const std::string& address : *split) shards.push_back(std::make_unique<GrpcBackendSink>(address));
  return std::unique_ptr<BackendSink>(std::make_unique<ShardedBackendSink>(std::move(shards)));
}

}  // namespace tether::frontend
