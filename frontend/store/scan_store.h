#pragma once
// The frontend's durable state in DIR/frontend.db (SQLite, WAL, synchronous=FULL): per
// trajectory the odometry state after its last scan, every scan's result, the keyframes with
// their downsampled clouds, and the odometry edges. Keyframes and edges carry a `delivered`
// flag: the outbox of what the backend has not acknowledged yet. One scan's result, its
// keyframe, its edge and the new odometry state are committed in one transaction, so that a
// SIGKILL at any moment leaves either all of a scan or none of it.

#include <cstdint>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <vector>

#include "absl/status/statusor.h"
#include "common/graph/pose_graph.h"
#include "common/store/sqlite_db.h"
#include "frontend/loops/loop_closer.h"
#include "frontend/odometry/keyframe_odometry.h"

namespace tether::frontend {

struct TrajectoryRecord {
  std::string map;
  std::string name;
  bool planar = false;
  Pose3 T_base_sensor;
  int64_t last_scan_id = -1;  // -1: no scan yet
  int64_t last_stamp_ns = 0;
  // The odometry state after the last scan; reference_points come from the keyframe's cloud.
  odometry::OdometryState state;
  loops::LoopClosureConfig loop_closure;
};

// What one registration reported, kept to answer a resent scan with the same result.
struct ScanQuality {
  bool has_registration = false;  // false for a trajectory's first scan
  bool converged = false;
  int iterations = 0;
  double inlier_ratio = 0.0;
  double overlap = 0.0;
  double rmse_m = 0.0;
  double alignability = 0.0;
  bool degenerate = false;
  Eigen::Vector3d degenerate_direction = Eigen::Vector3d::Zero();
  Matrix6d information = Matrix6d::Zero();
  bool accepted = false;
  double seconds = 0.0;
};

struct ScanRecord {
  std::string map;
  std::string trajectory;
  uint64_t scan_id = 0;
  int64_t stamp_ns = 0;
  uint64_t keyframe_id = 0;
  Pose3 T_keyframe_base;
  Pose3 T_map_base;  // the odometry estimate
  bool new_keyframe = false;
  ScanQuality quality;
};

struct KeyframeRecord {
  graph::Node node;  // T_map_node: the odometry estimate at the keyframe
  uint64_t scan_id = 0;
  std::vector<Eigen::Vector3f> points_base;  // downsampled, base frame
};

// A loop-closure candidate and what verification said of it.
struct LoopRecord {
  std::string trajectory;
  uint64_t from_id = 0, to_id = 0;
  bool verified = false;
  std::string reason;
  double distance_m = 0.0, view_overlap = 0.0, registered_overlap = 0.0, rmse_m = 0.0;
  // Recognised places: the share of the query on the candidate's surfaces
  // (registration::SurfaceAgreement); -1 where it was not measured.
  double surface_agreement = -1.0;
  uint64_t edge_id = 0;
};

// Everything one processed scan changes.
struct ScanCommit {
  ScanRecord scan;
  odometry::OdometryState state_after;  // reference_points are not stored here
  std::optional<KeyframeRecord> keyframe;
  std::optional<graph::Edge> edge;
  std::vector<graph::Edge> loop_edges;  // verified loop closures from the new keyframe
  std::vector<LoopRecord> loop_records;  // every candidate checked, verified or not
  // The whole scan (deskewed, base frame) when the frontend keeps scans for export.
  std::optional<std::vector<Eigen::Vector3f>> scan_points_base;
};

struct Pending {
  std::string map;
  std::vector<graph::Node> nodes;
  std::vector<graph::Edge> edges;
};

class ScanStore {
 public:
  static absl::StatusOr<std::unique_ptr<ScanStore>> Open(const std::string& data_dir);

  // With the reference keyframe's cloud filled into state.reference_points.
  absl::StatusOr<std::optional<TrajectoryRecord>> LoadTrajectory(const std::string& map,
                                                                  const std::string& name);
  absl::Status CreateTrajectory(const TrajectoryRecord& record);
  absl::StatusOr<std::optional<ScanRecord>> FindScan(const std::string& map,
                                                     const std::string& trajectory,
                                                     uint64_t scan_id);
  absl::Status Commit(const ScanCommit& commit);

  // Undelivered keyframes and edges, at most `limit` of each, grouped by map (map order).
  absl::StatusOr<std::vector<Pending>> PendingDeliveries(size_t limit);
  absl::Status MarkDelivered(const std::string& map, const std::vector<uint64_t>& node_ids,
                             const std::vector<uint64_t>& edge_ids);
  struct DeliveryCounts {
    uint64_t nodes_pending = 0, edges_pending = 0, nodes_delivered = 0, edges_delivered = 0;
  };
  // Of one map, or of every map when `map` is empty.
  absl::StatusOr<DeliveryCounts> CountDeliveries(const std::string& map);

  // Loop-closure candidates of a trajectory (every trajectory of the map when empty).
  absl::StatusOr<std::vector<LoopRecord>> Loops(const std::string& map,
                                                const std::string& trajectory);

  absl::StatusOr<std::vector<ScanRecord>> Scans(const std::string& map,
                                                const std::string& trajectory);
  // The trajectories of a map (sorted by name), without their odometry state.
  absl::StatusOr<std::vector<TrajectoryRecord>> Trajectories(const std::string& map);
  // A keyframe's downsampled cloud, and a kept scan's whole cloud (nullopt when not kept);
  // base frame.
  absl::StatusOr<std::vector<Eigen::Vector3f>> KeyframeCloud(const std::string& map, uint64_t node_id);
  absl::StatusOr<std::optional<std::vector<Eigen::Vector3f>>> ScanCloud(const std::string& map,
                                                                         const std::string& trajectory,
                                                                         uint64_t scan_id);
  // Keyframe nodes of a trajectory (or of every trajectory when empty), with their clouds
  // when `with_points`.
  absl::StatusOr<std::vector<KeyframeRecord>> Keyframes(const std::string& map,
                                                        const std::string& trajectory,
                                                        bool with_points);

 private:
  explicit ScanStore(std::unique_ptr<sqlite::Database> db) : db_(std::move(db)) {}
  std::mutex mutex_;
  std::unique_ptr<sqlite::Database> db_;
};

}  // namespace tether::frontend
