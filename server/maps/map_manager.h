#pragma once
// The backend's domain layer: every map's pose graph in memory, written through to the durable
// store, with one solver thread per map. It validates writes (ids, content, references) and
// knows nothing of gRPC; the service converts messages and delegates here.

#include <cstdint>
#include <functional>
#include <map>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <vector>

#include "absl/status/statusor.h"
#include "common/graph/pose_graph.h"
#include "server/maps/pose_watch.h"
#include "server/maps/solve_records.h"
#include "server/solver/optimizer.h"
#include "server/store/sqlite_store.h"

namespace tether::maps {

struct ManagerOptions {
  int solver_threads = 2;
  int default_max_iterations = 100;
  // Live relaxation solves often; their poses reach the store at most this often (and when
  // the map goes idle or the server stops). The graph itself is always durable.
  double live_persist_interval_s = 2.0;
  // Live solves take at most this share of the solver thread's time (see SolverLoop).
  double live_duty_cycle = 0.5;
};

using store::LiveSettings;

struct TrajectorySummary {
  std::string name;
  bool planar = false;
  uint64_t node_count = 0;
};

struct MapSummary {
  std::string name;
  uint64_t revision = 0;
  uint64_t node_count = 0;
  uint64_t edge_count = 0;
  std::vector<TrajectorySummary> trajectories;
  store::OptimizationRecord last_optimization;
  LiveSettings live;
};

struct WriteResult {
  uint64_t revision = 0;
  uint32_t added = 0;
  uint32_t unchanged = 0;  // already present with the same content, or already absent
};

struct PosesPage {
  uint64_t optimized_revision = 0;
  uint64_t map_revision = 0;
  std::vector<PoseRecord> poses;  // ordered by (trajectory, id)
  bool more = false;
  std::vector<TrajectoryAnchor> anchors;  // every trajectory of the map (or the one asked for)
};

struct ImportOptions {
  std::string trajectory;  // empty: "default"
  bool create_map = false;
  bool repair_information = false;
  uint64_t edge_id_offset = 0;
};

struct ImportResult {
  uint64_t revision = 0;
  uint64_t nodes = 0;
  uint64_t edges = 0;
  uint64_t nodes_added = 0;
  uint64_t edges_added = 0;
  uint64_t repaired_information = 0;
  uint64_t duplicate_edges = 0;
  uint64_t nodes_without_vertex = 0;
};

enum class ExportFormat { kG2o, kTum, kKitti, kOpen3d };

struct ExportResult {
  uint64_t revision = 0;  // optimised revision of the poses (0: initial guesses)
  std::string text;
};

struct MergeMapsResult {
  bool merged = false;
  std::string reason;  // the merge gate's verdict on the links between the two maps
  uint64_t revision = 0;  // of the target after the merge
};

using graph::ValidateMapName;
using graph::ValidateTrajectoryName;

class MapManager {
 public:
  using OptimizeCallback = std::function<void(absl::StatusOr<store::OptimizationRecord>)>;

  static absl::StatusOr<std::unique_ptr<MapManager>> Open(const std::string& data_dir,
                                                          const ManagerOptions& options = {});
  ~MapManager();
  MapManager(const MapManager&) = delete;
  MapManager& operator=(const MapManager&) = delete;

  // `live`: the map's live relaxation; a retry that names other settings than the map has is
  // ALREADY_EXISTS (UpdateLiveSettings changes them).
  absl::StatusOr<MapSummary> CreateMap(const std::string& name, bool* created,
                                       const std::optional<LiveSettings>& live = std::nullopt);
  // Live relaxation: after each accepted write, nodes tied by a new odometry edge are composed
  // at once and any edge that needs a solve schedules one in the background (bursts coalesce;
  // the solve starts from the current estimate). Off: solves happen only when asked.
  absl::StatusOr<MapSummary> UpdateLiveSettings(const std::string& map, const LiveSettings& live);
  absl::StatusOr<MapSummary> GetMap(const std::string& name);
  std::vector<MapSummary> ListMaps();
  absl::Status DeleteMap(const std::string& name);

  absl::StatusOr<WriteResult> AddTrajectory(const std::string& map, const std::string& name,
                                            bool planar);
  // Node planarity comes from its trajectory; the caller's `planar` field is ignored.
  // `edges` (optional) are written in the same transaction, after the nodes: a new node and
  // the odometry edge that ties it in arrive together.
  absl::StatusOr<WriteResult> AddNodes(const std::string& map, std::vector<graph::Node> nodes,
                                       std::vector<graph::Edge> edges = {});
  // Edge planarity comes from the size of its information matrix (3x3: planar).
  absl::StatusOr<WriteResult> AddEdges(const std::string& map, std::vector<graph::Edge> edges);
  absl::StatusOr<WriteResult> RemoveEdges(const std::string& map,
                                          const std::vector<uint64_t>& edge_ids);
  absl::StatusOr<ImportResult> ImportG2o(const std::string& map, const std::string& text,
                                         const ImportOptions& options);

  // Queues a solve on the map's solver thread; `done` runs there (or at once on an error).
  void Optimize(const std::string& map, const OptimizeOptions& options, OptimizeCallback done);
  absl::StatusOr<store::OptimizationRecord> OptimizeAndWait(const std::string& map,
                                                            const OptimizeOptions& options);

  // Poses after `after` (exclusive, (trajectory, id) order), at most `limit` of them.
  absl::StatusOr<PosesPage> GetPoses(const std::string& map, const std::string& trajectory,
                                     const std::optional<std::pair<std::string, uint64_t>>& after,
                                     size_t limit);
  absl::StatusOr<ExportResult> Export(const std::string& map, ExportFormat format,
                                      const std::string& trajectory);

  // Moves `source` into `target` when `links` (inter-robot edges between the two maps) pass
  // the merge gate: each map solved alone, at least `min_links` mutually consistent links
  // dominating any competing set, neither map bent. Then the source's trajectories, nodes and
  // edges and the links join the target in one write, and the source is deleted. Otherwise
  // FailedPrecondition with the gate's reason, and nothing changes. Node, edge and trajectory
  // names must not clash (a retry of a merge that was written but not finished completes it).
  // The gate solves without holding either map; Aborted when one changed meanwhile.
  absl::StatusOr<MergeMapsResult> MergeMaps(const std::string& target, const std::string& source,
                                            std::vector<graph::Edge> links, int min_links);

  // Subscribes `sink` to the map's pose updates (trajectory: one only; empty: all): a snapshot
  // of every pose first, then each change; nothing is sent before the subscription's Start.
  // The sink must Close the subscription before it goes away. Updates are offered off the
  // map's lock.
  absl::StatusOr<std::shared_ptr<PoseSubscription>> WatchPoses(const std::string& map,
                                                               const std::string& trajectory,
                                                               PoseUpdateSink* sink);
  // Ends every subscription with `why` (the server is going down).
  void EndWatches(const absl::Status& why);

  // Stops the solver threads; queued solves are answered with Unavailable.
  void Shutdown();

 private:
  struct MapState;
  MapManager(std::unique_ptr<store::SqliteStore> store, const ManagerOptions& options);
  absl::StatusOr<std::shared_ptr<MapState>> Find(const std::string& name);
  void SolverLoop(std::shared_ptr<MapState> state);
  void SyncSolverGraph(MapState& state, bool warm);
  absl::StatusOr<store::OptimizationRecord> AdoptSolve(MapState& state, const store::OptimizationRecord& record,
                                                       std::unordered_map<uint64_t, Pose3>* solved,
                                                       const std::unordered_map<std::string, uint64_t>& latest_solved,
                                                       const std::shared_ptr<PoseUpdate>& update, bool live);
  absl::StatusOr<WriteResult> ApplyWrite(MapState& state, store::MapWrite write,
                                         uint32_t unchanged);
  // Offers the map's queued pose updates to its subscribers, in order; call without its lock.
  void Publish(MapState& state);
  class PublishOnExit;

  std::unique_ptr<store::SqliteStore> store_;
  ManagerOptions options_;
  std::mutex maps_mutex_;
  std::map<std::string, std::shared_ptr<MapState>> maps_;
  bool shut_down_ = false;
};

}  // namespace tether::maps
