// libFuzzer harness: write requests as they arrive on the wire (an AddNodesRequest with nodes
// and edges, protobuf bytes), converted and validated as the server does before anything
// reaches its store, and access policies as the services load them.
#include <cstddef>
#include <cstdint>
#include <cstdlib>
#include <string_view>

#include "common/auth/access_policy.h"
#include "common/graph/pose_graph.h"
#include "rpc/wire.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  tether::v1::AddNodesRequest request;
  if (request.ParseFromArray(data, static_cast<int>(size))) {
    (void)tether::graph::ValidateMapName(request.map());
    for (const auto& n : request.nodes()) {
      (void)tether::graph::ValidateTrajectoryName(n.trajectory());
      auto pose = tether::wire::FromProto(n.t_map_node(), "node");
      if (pose.ok() && !pose->translation.allFinite()) std::abort();
    }
    for (const auto& e : request.edges()) {
      auto edge = tether::wire::FromProto(e);
      if (edge.ok()) (void)tether::graph::ValidateEdgeContent(*edge);
    }
  }
  auto policy = tether::auth::AccessPolicy::FromJson(std::string_view(reinterpret_cast<const char*>(data), size));
  if (policy.ok()) (void)policy->Allows("robot", "map", tether::auth::Role::kWrite);
  return 0;
}
