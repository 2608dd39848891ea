#pragma once
// The frontend's core, free of gRPC: per-trajectory keyframe odometry on worker threads (a
// trajectory always goes to the same worker, so its scans are processed in order and its state
// needs no lock), a durable store committed before each scan is acknowledged, and a delivery
// thread that pushes keyframe nodes and odometry edges to the backend with retries and backoff.
//
// Node ids derive from the trajectory and the scan: (24-bit hash of the trajectory) << 40 | the
// scan id of the keyframe; the odometry edge into a keyframe has that keyframe's node id. A
// resent scan, a restarted frontend or a retried delivery therefore writes the same ids.

#include <atomic>
#include <condition_variable>
#include <cstdint>
#include <deque>
#include <functional>
#include <map>
#include <memory>
#include <mutex>
#include <optional>
#include <set>
#include <string>
#include <thread>
#include <unordered_map>
#include <vector>

#include "absl/status/statusor.h"
#include "frontend/engine/backend_sink.h"
#include "frontend/loops/loop_closer.h"
#include "frontend/loops/place_recognition.h"
#include "frontend/odometry/keyframe_odometry.h"
#include "frontend/store/scan_store.h"

namespace tether::frontend {

constexpr uint64_t kMaxScanId = (uint64_t{1} << 40) - 1;
uint64_t NodeIdFor(const std::string& trajectory, uint64_t scan_id);

struct ScanRequest {
  std::string map;
  std::string trajectory;
  uint64_t scan_id = 0;
  int64_t stamp_ns = 0;
  bool planar = false;
  std::vector<Eigen::Vector3d> points_sensor;
  std::vector<float> time_offsets_s;  // empty, or per point: the scan is deskewed
  std::optional<Pose3> T_odom_base;
  Pose3 T_base_sensor;
  // Loop-closure parameters for a new trajectory (the engine's defaults when unset).
  std::optional<loops::LoopClosureConfig> loop_closure;
};

struct ScanReply {
  ScanRecord record;
  bool already_processed = false;
  // Every closure checked for a new keyframe, by proximity or place recognition, as stored.
  std::vector<LoopRecord> loop_candidates;
};

struct ScanPoseEntry {
  uint64_t scan_id = 0;
  int64_t stamp_ns = 0;
  Pose3 T_map_base;
  bool optimized = false;
};

struct ScanPoses {
  uint64_t revision = 0;
  std::vector<ScanPoseEntry> poses;
};

// A scan with its latest pose and its cloud (sensor frame), for reconstruction and maps.
struct ExportedScan {
  std::string trajectory;
  uint64_t scan_id = 0;
  int64_t stamp_ns = 0;
  bool keyframe = false;
  Pose3 T_map_base;
  bool optimized = false;
  Pose3 T_base_sensor;
  bool planar = false;
  bool downsampled = false;  // a keyframe cloud rather than the scan as received
  std::vector<Eigen::Vector3f> points_sensor;
  uint64_t revision = 0;
};

struct FlushResult {
  uint64_t nodes_delivered = 0;
  uint64_t edges_delivered = 0;
  std::optional<BackendOptimizeResult> optimization;
};

struct EngineOptions {
  int workers = 2;
  int registration_threads = 2;
  size_t min_points = 10;  // scans with fewer valid points are rejected
  // Odometry settings for 3D and planar trajectories (voxel, keyframe rule, registration).
  odometry::KeyframeConfig config_3d = odometry::DefaultConfig3d();
  odometry::KeyframeConfig config_planar = odometry::DefaultConfigPlanar();
  loops::LoopClosureConfig loops;
  // Inter-robot (and cross-session) closures: Scan Context over every keyframe of the map,
  // verified by registration from the descriptor's yaw.
  loops::PlaceRecognitionConfig places;
  size_t delivery_batch = 512;
  double retry_initial_s = 0.05;
  double retry_max_s = 2.0;
  // Keep every scan's whole cloud (deskewed, zstd) in the store, for ExportScans(all_scans).
  bool keep_scans = false;
  // Settled loop search: a keyframe's loop search (proximity, drift search and place
  // recognition) waits until the backend has relaxed the map with every loop edge committed
  // before it, so that each search reads the same estimates whenever the solves return: the
  // same scans give the same loop-closure verdicts and the same map, paced or unpaced, on a
  // loaded machine or an idle one. The price is latency: the keyframe after a loop-closing one
  // waits for one delivery and robust solve. Off: the search reads the latest poses the
  // backend has returned (live operation), and the verdicts depend on when solves return.
  bool settled_loop_search = true;
  // A settled search waits at most this long for its solve (the backend down or slow), then
  // reads what there is; such searches are counted (UnsettledSearches) and logged.
  double settle_timeout_s = 60.0;
};

class FrontendEngine {
 public:
  static absl::StatusOr<std::unique_ptr<FrontendEngine>> Open(const std::string& data_dir,
                                                              const EngineOptions& options,
                                                              std::unique_ptr<BackendSink> sink);
  ~FrontendEngine();  // finishes queued scans, then stops; undelivered work stays in the store

  using Done = std::function<void(absl::StatusOr<ScanReply>)>;
  // Queues the scan on its trajectory's worker; `done` runs on that worker once the result is
  // durable (or with the error that refused the scan).
  void Submit(ScanRequest scan, Done done);
  const EngineOptions& options() const { return options_; }
  // Scans queued or being processed, over all workers.
  size_t InFlight() const { return in_flight_.load(); }
  // Keyframes and edges of every map, delivered to the backend or still in the outbox.
  absl::StatusOr<ScanStore::DeliveryCounts> Deliveries();
  // Whether the last delivery attempt reached the backend.
  bool BackendReachable();
  // Settled loop searches that timed out waiting for their solve (see EngineOptions).
  size_t UnsettledSearches() const { return unsettled_searches_.load(); }

  // Waits until the map's keyframes and edges have all reached the backend (or the timeout),
  // then optionally relaxes the map there.
  absl::StatusOr<FlushResult> Flush(const std::string& map, double timeout_s, bool optimize);
  absl::StatusOr<ScanPoses> GetScanPoses(const std::string& map, const std::string& trajectory);

  // Each scan of the trajectory (of every trajectory of the map when empty), in trajectory then
  // scan order: the keyframes with their downsampled clouds, or with `all_scans` every scan
  // with its whole cloud (FailedPrecondition when the scans were not kept). Stops at the
  // first error `emit` returns and returns it.
  absl::Status ExportScans(const std::string& map, const std::string& trajectory, bool all_scans,
                           const std::function<absl::Status(const ExportedScan&)>& emit);

  struct LoopClosures {
    std::vector<LoopRecord> candidates;
    std::set<uint64_t> rejected_by_backend;  // verified loop edges the last relaxation rejected
  };
  absl::StatusOr<LoopClosures> GetLoopClosures(const std::string& map,
                                               const std::string& trajectory);

 private:
  struct Trajectory;
  struct Worker;
  FrontendEngine(const EngineOptions& options, std::unique_ptr<ScanStore> store,
                 std::unique_ptr<BackendSink> sink);
  void WorkerLoop(Worker* worker);
  absl::StatusOr<ScanReply> Process(Worker* worker, const ScanRequest& scan);
  // The new keyframe's loop search (after the backend's estimates settle), into `commit`.
  void SearchLoops(Trajectory* t, const ScanRequest& scan, ScanCommit* commit);
  void IndexPlace(const ScanRequest& scan, const TrajectoryRecord& record, uint64_t node_id,
                  loops::ScanContext descriptor, std::shared_ptr<const std::vector<Eigen::Vector3d>> keyframe_points);
  absl::StatusOr<Trajectory*> FindOrCreateTrajectory(Worker* worker, const ScanRequest& scan);
  void AddLoopKeyframe(Trajectory* t, const graph::Node& node,
                       const std::vector<Eigen::Vector3f>& points);
  // Keyframes of other trajectories that look like this one, verified into inter-robot edges
  // (every match checked is appended to `records`).
  std::vector<graph::Edge> RecognisePlace(const Trajectory& t, const KeyframeRecord& keyframe,
                                          const std::vector<Eigen::Vector3d>& points_base,
                                          const loops::ScanContext& descriptor,
                                          std::vector<LoopRecord>* records);
  struct MapPlaces;
  // The map's place index, loaded from the store on first use (places_mutex_ held).
  absl::StatusOr<MapPlaces*> PlacesOf(const std::string& map);
  void DeliveryLoop();
  absl::Status DeliverOnce(bool* delivered_any);
  // After loop edges reach the backend: relax the map there (robustly) and keep its poses for
  // the next proximity searches.
  absl::Status RefreshOptimizedPoses(const std::string& map);
  // Settled loop search (EngineOptions::settled_loop_search): blocks until the backend's poses
  // of `map` include every loop edge committed so far, or the timeout.
  void WaitForSettledEstimates(const std::string& map);
  // The delivery thread's part: relaxes each map that has loop edges committed since its last
  // solve once everything of it is delivered. `committed`: the counts read before the pending
  // deliveries were.
  void SettleMaps(const std::map<std::string, uint64_t>& committed);
  // Shared, not copied: a keyframe's search reads the map's latest poses without a copy.
  std::shared_ptr<const std::unordered_map<uint64_t, Pose3>> OptimizedPoses(const std::string& map);

  EngineOptions options_;
  std::mutex places_mutex_;
  std::map<std::string, std::unique_ptr<MapPlaces>> places_;
  std::unique_ptr<ScanStore> store_;
  std::unique_ptr<BackendSink> sink_;
  std::vector<std::unique_ptr<Worker>> workers_;
  std::atomic<size_t> in_flight_{0};

  std::mutex delivery_mutex_;
  std::condition_variable delivery_wakeup_;  // new work, or stop
  std::condition_variable delivery_progress_;  // a batch was delivered or failed
  bool stopping_ = false;
  uint64_t work_generation_ = 0;
  absl::Status last_delivery_error_;
  std::map<std::string, absl::Status> permanent_errors_;  // by map
  std::mutex optimized_mutex_;
  std::map<std::string, std::shared_ptr<const std::unordered_map<uint64_t, Pose3>>>
      optimized_;  // by map
  std::map<std::string, std::set<uint64_t>> rejected_;  // by map: from the last relaxation
  // Settled loop search: per map, how many commits carried loop edges, and how many of those
  // the backend's last relaxation includes.
  std::mutex settle_mutex_;
  std::condition_variable settled_;
  std::map<std::string, uint64_t> loop_commits_, solved_loop_commits_;
  std::atomic<size_t> unsettled_searches_{0};
  std::thread delivery_thread_;
};

}  // namespace tether::frontend
