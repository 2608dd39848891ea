#include "client/pose_watcher.h"

namespace tether::client {

PoseWatcher::PoseWatcher(v1::PoseGraph::Stub& stub, const std::string& map, const std::string& trajectory) {
  v1::WatchPosesRequest request;
  request.set_map(map);
  request.set_trajectory(trajectory);
  reader_ = stub.WatchPoses(&context_, request);
  thread_ = std::thread([this] {
    v1::PoseUpdate update;
    while (reader_->Read(&update)) {
      std::lock_guard<std::mutex> lock(mutex_);
      received_.push_back({std::chrono::steady_clock::now(), update.cause(), update.sequence(), update.map_revision(),
                           update.solved_revision()});
      for (const v1::PoseEntry& p : update.poses()) poses_[p.id()] = p;
      changed_.notify_all();
    }
    const grpc::Status status = reader_->Finish();
    std::lock_guard<std::mutex> lock(mutex_);
    ended_ = status;
    changed_.notify_all();
  });
}

PoseWatcher::~PoseWatcher() {
  context_.TryCancel();
  thread_.join();
}

bool PoseWatcher::WaitForSolved(uint64_t revision, double timeout_s) {
  std::unique_lock<std::mutex> lock(mutex_);
  return changed_.wait_for(lock, std::chrono::duration<double>(timeout_s), [&] {
    return !received_.empty() && received_.back().solved_revision >= revision;
  });
}

std::optional<grpc::Status> PoseWatcher::WaitForEnd(double timeout_s) {
  std::unique_lock<std::mutex> lock(mutex_);
  changed_.wait_for(lock, std::chrono::duration<double>(timeout_s), [&] { return ended_.has_value(); });
  return ended_;
}

std::vector<PoseWatcher::Received> PoseWatcher::received() {
  std::lock_guard<std::mutex> lock(mutex_);
  return received_;
}

std::map<uint64_t, v1::PoseEntry> PoseWatcher::poses() {
  std::lock_guard<std::mutex> lock(mutex_);
  return poses_;
}

}  // namespace tether::client
