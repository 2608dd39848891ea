#pragma once
// The frontend's BackendSink over gRPC: tether.v1.PoseGraph calls with deadlines, on a channel
// that reconnects quickly after the backend restarts.

#include <memory>
#include <mutex>
#include <set>
#include <string>
#include <vector>

#include "client/pose_graph_client.h"
#include "frontend/engine/backend_sink.h"

namespace tether::frontend {

class GrpcBackendSink final : public BackendSink {
 public:
  explicit GrpcBackendSink(const std::string& target, double call_timeout_s = 10.0);

  absl::Status EnsureTrajectory(const std::string& map, const std::string& trajectory,
                                bool planar) override;
  absl::Status AddNodes(const std::string& map, const std::vector<graph::Node>& nodes) override;
  absl::Status AddEdges(const std::string& map, const std::vector<graph::Edge>& edges) override;
  absl::StatusOr<BackendOptimizeResult> Optimize(const std::string& map, bool robust) override;
  absl::StatusOr<BackendPoses> Poses(const std::string& map,
                                     const std::string& trajectory) override;

 private:
  void SetDeadline(grpc::ClientContext* context, double seconds) const;

  std::string target_;
  double call_timeout_s_;
  client::PoseGraphClient client_;
  std::mutex mutex_;
  std::set<std::pair<std::string, std::string>> ensured_;  // (map, trajectory) known to exist
};

// Several backends, each holding the maps of its shard (common/routing/map_shards.h): every
// call goes to the backend of its map, so a frontend feeds a sharded server fleet.
class ShardedBackendSink final : public BackendSink {
 public:
  explicit ShardedBackendSink(std::vector<std::unique_ptr<BackendSink>> shards) : shards_(std::move(shards)) {}

  absl::Status EnsureTrajectory(const std::string& map, const std::string& trajectory,
                                bool planar) override {
    return For(map).EnsureTrajectory(map, trajectory, planar);
  }
  absl::Status AddNodes(const std::string& map, const std::vector<graph::Node>& nodes) override {
    return For(map).AddNodes(map, nodes);
  }
  absl::Status AddEdges(const std::string& map, const std::vector<graph::Edge>& edges) override {
    return For(map).AddEdges(map, edges);
  }
  absl::StatusOr<BackendOptimizeResult> Optimize(const std::string& map, bool robust) override {
    return For(map).Optimize(map, robust);
  }
  absl::StatusOr<BackendPoses> Poses(const std::string& map, const std::string& trajectory) override {
    return For(map).Poses(map, trajectory);
  }

 private:
  BackendSink& For(const std::string& map);
  std::vector<std::unique_ptr<BackendSink>> shards_;
};

// The sink for `addresses`: one backend (HOST:PORT), or shards 0..N-1 as "A,B,...".
absl::StatusOr<std::unique_ptr<BackendSink>> MakeBackendSink(const std::string& addresses);

}  // namespace tether::frontend
