#pragma once
// What the frontend needs of the backend, as an interface so that the engine stays free of
// gRPC (the service implements it with a tether.v1.PoseGraph client; tests with fakes).
// Every call is idempotent: the engine retries any call whose error is transient.

#include <cstdint>
#include <string>
#include <unordered_map>
#include <vector>

#include "absl/status/statusor.h"
#include "common/graph/pose_graph.h"

namespace tether::frontend {

struct BackendOptimizeResult {
  uint64_t revision = 0;
  double final_chi2 = 0.0;
  int iterations = 0;
  double seconds = 0.0;
  std::vector<uint64_t> rejected_edge_ids;
};

struct BackendPoses {
  uint64_t revision = 0;  // of the optimised poses (0: never optimised)
  std::unordered_map<uint64_t, Pose3> optimized;  // node id -> latest optimised pose
};

class BackendSink {
 public:
  virtual ~BackendSink() = default;
  // Creates the map and the trajectory unless they exist.
  virtual absl::Status EnsureTrajectory(const std::string& map, const std::string& trajectory,
                                        bool planar) = 0;
  virtual absl::Status AddNodes(const std::string& map, const std::vector<graph::Node>& nodes) = 0;
  virtual absl::Status AddEdges(const std::string& map, const std::vector<graph::Edge>& edges) = 0;
  // `robust`: relax loop-closure edges with GNC, rejecting those that do not fit.
  virtual absl::StatusOr<BackendOptimizeResult> Optimize(const std::string& map, bool robust) = 0;
  // Every trajectory's when `trajectory` is empty.
  virtual absl::StatusOr<BackendPoses> Poses(const std::string& map,
                                             const std::string& trajectory) = 0;
};

// Unavailable, deadline, aborted, resource exhausted, internal and unknown errors are worth
// retrying; the others (invalid argument, already exists, ...) repeat forever.
bool IsTransient(const absl::Status& status);

}  // namespace tether::frontend
