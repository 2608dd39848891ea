#pragma once
// Pushing a map's changing poses to subscribers (WatchPoses). Each subscriber has a mailbox
// that holds at most one pending update: updates offered while the previous one is still being
// sent merge into it (per node the newest pose wins, revisions and anchors take the newest), so
// a slow reader costs memory bounded by the map's size and never stalls the writers or the
// solver that offer them.

#include <cstdint>
#include <map>
#include <mutex>
#include <optional>
#include <string>
#include <vector>

#include "absl/status/status.h"
#include "common/geometry.h"

namespace tether::maps {

// Where a trajectory's own odometry frame lies in the map: T_map_odom = (latest pose of its
// first node) * (that node's pose as submitted)^-1; identity before any solve.
struct TrajectoryAnchor {
  std::string trajectory;
  Pose3 T_map_odom;
  // The trajectories sharing its frame through the graph (connected without held edges),
  // itself included, sorted.
  std::vector<std::string> linked;
};

struct PoseRecord {
  uint64_t id = 0;
  std::string trajectory;
  int64_t stamp_ns = 0;
  Pose3 T_map_node;
  bool optimized = false;  // false: composed from odometry (or as submitted) since the last solve
};

struct PoseUpdate {
  enum class Cause : int { kComposed = 1, kSolved = 2, kSnapshot = 3 };
  Cause cause = Cause::kComposed;
  uint64_t sequence = 0;         // per map, increasing in the order the changes happened
  uint64_t map_revision = 0;     // every write up to this revision is reflected
  uint64_t solved_revision = 0;  // the revision of the latest solve reflected (0: none)
  std::vector<PoseRecord> poses;  // the poses that changed (every pose in a snapshot)
  // Every trajectory's anchor, in snapshots and after solves (composition moves none).
  std::vector<TrajectoryAnchor> anchors;
};

// What sends updates to one subscriber (the gRPC stream). Its methods are called with the
// mailbox's lock held, one at a time: Send starts sending, and the sink calls
// PoseSubscription::Sent when it is done; End finishes the stream.
class PoseUpdateSink {
 public:
  virtual ~PoseUpdateSink() = default;
  virtual void Send(const PoseUpdate& update) = 0;
  virtual void End(const absl::Status& why) = 0;
};

class PoseSubscription {
 public:
  // `trajectory`: only its poses and anchor (empty: the whole map).
  PoseSubscription(std::string trajectory, PoseUpdateSink* sink)
      : trajectory_(std::move(trajectory)), sink_(sink) {}

  // Thread-safe. Merges `update` into the pending one, or sends it at once when started and idle.
  void Offer(const PoseUpdate& update);
  // The sink is ready: sending begins (with whatever was offered before).
  void Start();
  // The sink finished sending: the pending update, if any, goes next.
  void Sent();
  // The map went away or the server stops: ends the stream after the update being sent.
  void End(const absl::Status& why);
  // The sink is going away: nothing more reaches it.
  void Close();
  bool closed();

 private:
  void SendPendingLocked();

  std::recursive_mutex mutex_;  // a sink may report Sent from within Send
  const std::string trajectory_;
  PoseUpdateSink* sink_;  // null once closed
  bool started_ = false;
  bool sending_ = false;
  std::optional<absl::Status> end_;  // set by End, applied when idle
  // The merged pending update: its header, and per node the newest (sequence, pose).
  std::optional<PoseUpdate> pending_;
  std::map<uint64_t, std::pair<uint64_t, PoseRecord>> pending_poses_;
  uint64_t pending_anchors_sequence_ = 0;
  uint64_t snapshot_sequence_ = 0;  // updates older than the snapshot are already in it
};

}  // namespace tether::maps
