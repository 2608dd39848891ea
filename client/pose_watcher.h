#pragma once
// A WatchPoses subscription read on its own thread: every update as it arrived (with its
// receive time), the newest pose of every node, and how the stream ended. For clients that
// follow a map while doing something else (tether graph stream, tests).

#include <chrono>
#include <condition_variable>
#include <map>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <thread>
#include <vector>

#include <grpcpp/grpcpp.h>

#include "tether/v1/pose_graph.grpc.pb.h"

namespace tether::client {

class PoseWatcher {
 public:
  struct Received {
    std::chrono::steady_clock::time_point at;
    v1::PoseUpdate::Cause cause = v1::PoseUpdate::CAUSE_UNSPECIFIED;
    uint64_t sequence = 0, map_revision = 0, solved_revision = 0;
  };

  PoseWatcher(v1::PoseGraph::Stub& stub, const std::string& map, const std::string& trajectory = "");
  ~PoseWatcher();  // cancels the stream
  PoseWatcher(const PoseWatcher&) = delete;
  PoseWatcher& operator=(const PoseWatcher&) = delete;

  // Waits until an update with solved_revision >= `revision` arrived; false after `timeout_s`.
  bool WaitForSolved(uint64_t revision, double timeout_s);
  // Waits for the stream to end; its status, or nothing after `timeout_s`.
  std::optional<grpc::Status> WaitForEnd(double timeout_s);
  std::vector<Received> received();
  std::map<uint64_t, v1::PoseEntry> poses();  // newest pose of every node seen

 private:
  grpc::ClientContext context_;
  std::unique_ptr<grpc::ClientReader<v1::PoseUpdate>> reader_;
  std::mutex mutex_;
  std::condition_variable changed_;
  std::vector<Received> received_;
  std::map<uint64_t, v1::PoseEntry> poses_;
  std::optional<grpc::Status> ended_;
  std::thread thread_;  // last: starts once everything above exists
};

}  // namespace tether::client
