#pragma once
// tether.v1.PoseGraph on gRPC's callback API. Each handler validates, converts and delegates
// to the MapManager; solves run on the manager's per-map threads, never on gRPC threads.

#include <condition_variable>
#include <cstddef>
#include <mutex>

#include "rpc/auth.h"
#include "server/maps/map_manager.h"
#include "tether/v1/pose_graph.grpc.pb.h"

namespace tether::service {

struct ServiceOptions {
  size_t max_import_bytes = size_t{512} << 20;
  size_t export_chunk_bytes = size_t{1} << 20;
  uint32_t default_page_size = 10000;
  uint32_t max_page_size = 100000;
  // Nodes, edges and edge ids in one write; a bigger one is RESOURCE_EXHAUSTED (split it).
  size_t max_items_per_write = 100000;
};

class PoseGraphService final : public v1::PoseGraph::CallbackService {
 public:
  // `authorizer`: who may do what (null: everyone everything); outlives the service.
  PoseGraphService(maps::MapManager* manager, const ServiceOptions& options = {},
                   const wire::Authorizer* authorizer = nullptr)
      : manager_(manager), options_(options), authorizer_(authorizer ? authorizer : &open_) {}
  ~PoseGraphService() override;  // waits for the merges it started
  grpc::ServerUnaryReactor* MergeMaps(grpc::CallbackServerContext* context,
                                      const v1::MergeMapsRequest* request,
                                      v1::MergeMapsResponse* response) override;

  grpc::ServerUnaryReactor* CreateMap(grpc::CallbackServerContext* context,
                                      const v1::CreateMapRequest* request,
                                      v1::CreateMapResponse* response) override;
  grpc::ServerUnaryReactor* UpdateMapSettings(grpc::CallbackServerContext* context,
                                              const v1::UpdateMapSettingsRequest* request,
                                              v1::MapInfo* response) override;
  grpc::ServerUnaryReactor* GetMap(grpc::CallbackServerContext* context,
                                   const v1::GetMapRequest* request,
                                   v1::MapInfo* response) override;
  grpc::ServerUnaryReactor* ListMaps(grpc::CallbackServerContext* context,
                                     const v1::ListMapsRequest* request,
                                     v1::ListMapsResponse* response) override;
  grpc::ServerUnaryReactor* DeleteMap(grpc::CallbackServerContext* context,
                                      const v1::DeleteMapRequest* request,
                                      v1::DeleteMapResponse* response) override;
  grpc::ServerUnaryReactor* AddTrajectory(grpc::CallbackServerContext* context,
                                          const v1::AddTrajectoryRequest* request,
                                          v1::AddTrajectoryResponse* response) override;
  grpc::ServerUnaryReactor* AddNodes(grpc::CallbackServerContext* context,
                                     const v1::AddNodesRequest* request,
                                     v1::AddNodesResponse* response) override;
  grpc::ServerUnaryReactor* AddEdges(grpc::CallbackServerContext* context,
                                     const v1::AddEdgesRequest* request,
                                     v1::AddEdgesResponse* response) override;
  grpc::ServerBidiReactor<v1::WriteRequest, v1::WriteResponse>* StreamWrites(
      grpc::CallbackServerContext* context) override;
  grpc::ServerUnaryReactor* RemoveEdges(grpc::CallbackServerContext* context,
                                        const v1::RemoveEdgesRequest* request,
                                        v1::RemoveEdgesResponse* response) override;
  grpc::ServerUnaryReactor* Optimize(grpc::CallbackServerContext* context,
                                     const v1::OptimizeRequest* request,
                                     v1::OptimizeResponse* response) override;
  grpc::ServerUnaryReactor* GetPoses(grpc::CallbackServerContext* context,
                                     const v1::GetPosesRequest* request,
                                     v1::GetPosesResponse* response) override;
  grpc::ServerWriteReactor<v1::PoseUpdate>* WatchPoses(grpc::CallbackServerContext* context,
                                                       const v1::WatchPosesRequest* request) override;
  grpc::ServerReadReactor<v1::ImportGraphRequest>* ImportGraph(
      grpc::CallbackServerContext* context, v1::ImportGraphResponse* response) override;
  grpc::ServerWriteReactor<v1::ExportGraphResponse>* ExportGraph(
      grpc::CallbackServerContext* context, const v1::ExportGraphRequest* request) override;

 private:
  maps::MapManager* manager_;
  ServiceOptions options_;
  const wire::Authorizer open_;
  const wire::Authorizer* authorizer_;
  // Merges solve; they run on their own threads, counted so that destruction waits for them.
  std::mutex merges_mutex_;
  std::condition_variable merges_done_;
  int merges_running_ = 0;
};

}  // namespace tether::service
