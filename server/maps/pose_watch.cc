#include "server/maps/pose_watch.h"

#include <algorithm>

namespace tether::maps {

void PoseSubscription::Offer(const PoseUpdate& update) {
  std::lock_guard<std::recursive_mutex> lock(mutex_);
  if (sink_ == nullptr || end_) return;
  if (update.cause == PoseUpdate::Cause::kSnapshot) {
    snapshot_sequence_ = update.sequence;
  } else if (update.sequence < snapshot_sequence_) {
    return;
  }
  std::vector<const PoseRecord*> poses;
  for (const PoseRecord& p : update.poses) {
    if (trajectory_.empty() || p.trajectory == trajectory_) poses.push_back(&p);
  }
  std::vector<const TrajectoryAnchor*> anchors;
  for (const TrajectoryAnchor& a : update.anchors) {
    if (trajectory_.empty() || a.trajectory == trajectory_) anchors.push_back(&a);
  }
  // A change of other trajectories only is not news to this subscriber.
  if (poses.empty() && anchors.empty() && update.cause != PoseUpdate::Cause::kSnapshot) return;
  if (!pending_) {
    pending_ = PoseUpdate{};
    pending_->cause = update.cause;
  }
  PoseUpdate& p = *pending_;
  p.cause = std::max(p.cause, update.cause);
  p.sequence = std::max(p.sequence, update.sequence);
  p.map_revision = std::max(p.map_revision, update.map_revision);
  p.solved_revision = std::max(p.solved_revision, update.solved_revision);
  for (const PoseRecord* r : poses) {
    auto [it, inserted] = pending_poses_.try_emplace(r->id, update.sequence, *r);
    if (!inserted && it->second.first <= update.sequence) it->second = {update.sequence, *r};
  }
  if (!anchors.empty() && update.sequence >= pending_anchors_sequence_) {
    pending_anchors_sequence_ = update.sequence;
    p.anchors.clear();
    for (const TrajectoryAnchor* a : anchors) p.anchors.push_back(*a);
  }
  if (started_ && !sending_) SendPendingLocked();
}

void PoseSubscription::Start() {
  std::lock_guard<std::recursive_mutex> lock(mutex_);
  started_ = true;
  if (!sending_) SendPendingLocked();
}

void PoseSubscription::SendPendingLocked() {
  if (sink_ == nullptr) return;
  if (!pending_) {
    if (end_) {
      PoseUpdateSink* sink = sink_;
      sink_ = nullptr;  // ended: nothing more is sent
      sink->End(*end_);
    }
    return;
  }
  PoseUpdate update = std::move(*pending_);
  pending_.reset();
  update.poses.reserve(pending_poses_.size());
  for (auto& [id, entry] : pending_poses_) update.poses.push_back(std::move(entry.second));
  pending_poses_.clear();
  pending_anchors_sequence_ = 0;
  sending_ = true;
  sink_->Send(update);
}

void PoseSubscription::Sent() {
  std::lock_guard<std::recursive_mutex> lock(mutex_);
  sending_ = false;
  SendPendingLocked();
}

void PoseSubscription::End(const absl::Status& why) {
  std::lock_guard<std::recursive_mutex> lock(mutex_);
  if (end_) return;
  end_ = why;
  pending_.reset();  // the stream ends: what is not sent yet would be stale
  pending_poses_.clear();
  if (!sending_) SendPendingLocked();
}

void PoseSubscription::Close() {
  std::lock_guard<std::recursive_mutex> lock(mutex_);
  sink_ = nullptr;
}

bool PoseSubscription::closed() {
  std::lock_guard<std::recursive_mutex> lock(mutex_);
  return sink_ == nullptr;
}

}  // namespace tether::maps
