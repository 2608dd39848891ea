#pragma once
// Durable storage of every map in one SQLite database (WAL journal, synchronous=FULL): a write
// returns only after its transaction is committed, so an acknowledged write survives SIGKILL
// and power loss. The store knows nothing of gRPC or of the solver.

#include <cstdint>
#include <functional>
#include <map>
#include <memory>
#include <mutex>
#include <string>
#include <unordered_map>
#include <vector>

#include "absl/status/statusor.h"
#include "common/graph/pose_graph.h"
#include "common/store/sqlite_db.h"

namespace tether::store {

// What one optimisation produced, as kept with its map.
struct OptimizationRecord {
  uint64_t revision = 0;
  double initial_chi2 = 0.0;
  double final_chi2 = 0.0;
  int iterations = 0;
  double seconds = 0.0;
  std::string termination;
  bool converged = false;
  uint64_t nodes = 0;
  uint64_t edges = 0;
  int components = 0;
  int initialization = 0;  // tether.v1.Initialization value actually used
  int robust = 0;          // tether.v1.RobustMode value
  double inlier_chi2 = 0.0;
  std::vector<uint64_t> rejected_edge_ids;  // robust modes: edges judged outliers
  // The merge gate: inter-robot edges held out of the solve, and each pair of groups of
  // trajectories that inter-robot edges join, merged or not and why.
  std::vector<uint64_t> held_edge_ids;
  // The gate's setting for that solve (not stored: after a restart a repeated request solves
  // again rather than trusting a setting it cannot check).
  int min_inter_robot_links = -1;
  struct Merge {
    std::vector<std::string> trajectories_a, trajectories_b;
    uint64_t edges = 0, consistent = 0;
    bool merged = false;
    std::string reason;
  };
  std::vector<Merge> merges;
};

// How the server keeps a map relaxed without being asked (tether.v1.LiveRelaxation).
struct LiveSettings {
  bool enabled = false;
  int robust = 0;         // tether.v1.RobustMode value
  int max_iterations = 0;  // 0: the server's default
  int min_inter_robot_links = 3;
  bool operator==(const LiveSettings& o) const {
    return enabled == o.enabled && robust == o.robust && max_iterations == o.max_iterations &&
           min_inter_robot_links == o.min_inter_robot_links;
  }
};

struct MapRecord {
  std::string name;
  uint64_t revision = 0;
  std::map<std::string, bool> trajectories;  // name -> planar
  graph::PoseGraph graph;                    // nodes carry their initial guesses
  OptimizationRecord last_optimization;      // revision 0: never optimised
  std::unordered_map<uint64_t, Pose3> optimized;  // node id -> T_map_node of that solve
  LiveSettings live;
};

// One atomic change of a map: applied in a single transaction that also sets the revision.
struct MapWrite {
  uint64_t new_revision = 0;
  std::vector<std::pair<std::string, bool>> new_trajectories;  // (name, planar)
  std::vector<graph::Node> new_nodes;
  std::vector<graph::Edge> new_edges;
  std::vector<uint64_t> removed_edge_ids;
};

class SqliteStore {
 public:
  // Opens (creating if needed) DIR/tether.db.
  static absl::StatusOr<std::unique_ptr<SqliteStore>> Open(const std::string& data_dir);
  ~SqliteStore();
  SqliteStore(const SqliteStore&) = delete;
  SqliteStore& operator=(const SqliteStore&) = delete;

  absl::StatusOr<std::vector<MapRecord>> LoadAll();
  absl::Status CreateMap(const std::string& name, const LiveSettings& live = {});
  absl::Status SaveLiveSettings(const std::string& map, const LiveSettings& live);
  absl::Status DeleteMap(const std::string& name);
  absl::Status Apply(const std::string& map, const MapWrite& write);
  absl::Status SaveOptimization(const std::string& map, const OptimizationRecord& record,
                                const std::vector<std::pair<uint64_t, Pose3>>& poses);

 private:
  explicit SqliteStore(std::unique_ptr<sqlite::Database> db) : db_(std::move(db)) {}

  std::mutex mutex_;
  std::unique_ptr<sqlite::Database> db_;
};

}  // namespace tether::store
