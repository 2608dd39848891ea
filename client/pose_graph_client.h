#pragma once
// C++ client library for tether.v1.PoseGraph: the unary calls through stub(), plus the
// streaming and paging helpers every client needs.

#include <memory>
#include <string>
#include <vector>

#include <grpcpp/grpcpp.h>

#include "absl/status/statusor.h"
#include "tether/v1/frontend.grpc.pb.h"
#include "tether/v1/pose_graph.grpc.pb.h"

namespace tether::client {

absl::Status FromGrpc(const grpc::Status& status);

// The credentials SetChannelSecurity (channel_security.h) chose: insecure by default, else TLS
// with the optional client certificate and bearer token; may set the TLS name override.
std::shared_ptr<grpc::ChannelCredentials> ChannelCredentials(grpc::ChannelArguments* args);

class PoseGraphClient {
 public:
  explicit PoseGraphClient(std::shared_ptr<grpc::Channel> channel);
  // A channel to HOST:PORT (TLS and credentials as SetChannelSecurity chose) that reconnects
  // within a second after its server restarts (gRPC's default backoff grows to two minutes).
  static std::shared_ptr<grpc::Channel> MakeChannel(const std::string& target);
  // Connects to HOST:PORT and waits up to `timeout_s` for the channel.
  static absl::StatusOr<std::unique_ptr<PoseGraphClient>> Connect(const std::string& target,
                                                                  double timeout_s = 5.0);

  v1::PoseGraph::Stub& stub() { return *stub_; }

  // Streams g2o text in chunks of `chunk_bytes`.
  absl::StatusOr<v1::ImportGraphResponse> ImportG2o(const v1::ImportOptions& options,
                                                    const std::string& text,
                                                    size_t chunk_bytes = size_t{1} << 20);
  // Collects an export stream; `revision` receives the revision of the exported poses.
  absl::StatusOr<std::string> Export(const v1::ExportGraphRequest& request,
                                     uint64_t* revision = nullptr);
  // Follows page tokens until the last page; each page call gets `timeout_s` (0: no deadline).
  // `anchors` receives every trajectory's T_map_odom (from the last page).
  absl::StatusOr<std::vector<v1::PoseEntry>> AllPoses(
      const std::string& map, const std::string& trajectory = "", uint64_t* revision = nullptr,
      uint32_t page_size = 0, double timeout_s = 0.0,
      std::vector<v1::TrajectoryAnchor>* anchors = nullptr);

 private:
  std::shared_ptr<grpc::Channel> channel_;
  std::unique_ptr<v1::PoseGraph::Stub> stub_;
};

// The address serving `map` among `addresses`: one HOST:PORT, or the servers (or frontends) of
// map shards 0..N-1 as "A,B,..." (common/routing/map_shards.h). A malformed list comes back as
// it is, for the connection to fail on.
std::string AddressOfMap(const std::string& addresses, const std::string& map);

// A stub for the tether-frontend at `target`, or null when it does not answer within 5 s.
std::unique_ptr<v1::Frontend::Stub> ConnectFrontend(const std::string& target);

}  // namespace tether::client
