#include "frontend/engine/frontend_engine.h"

#include <gtest/gtest.h>

#include <filesystem>
#include <future>
#include <map>
#include <unordered_map>
#include <thread>
#include <chrono>

#include "absl/strings/str_cat.h"
#include "common/io/point_cloud_io.h"
#include "common/io/trajectory_io.h"
#include "common/sim/simulator.h"
#include "tests/test_util.h"

namespace tether::frontend {
namespace {

namespace fs = std::filesystem;

// An in-memory backend that can fail on demand, checking idempotency as the real one does.
class FakeBackend final : public BackendSink {
 public:
  absl::Status EnsureTrajectory(const std::string& map, const std::string& trajectory,
                                bool planar) override {
    std::lock_guard<std::mutex> lock(mutex_);
    if (auto s = Fail(); !s.ok()) return s;
    trajectories[{map, trajectory}] = planar;
    return absl::OkStatus();
  }
  absl::Status AddNodes(const std::string& map, const std::vector<graph::Node>& nodes) override {
    std::lock_guard<std::mutex> lock(mutex_);
    if (auto s = Fail(); !s.ok()) return s;
    for (const graph::Node& n : nodes) {
      if (!trajectories.count({map, n.trajectory})) return absl::NotFoundError("no trajectory");
      auto [it, added] = this->nodes.emplace(n.id, n);
      if (!added && it->second.T_map_node != n.T_map_node) {
        return absl::AlreadyExistsError("node id reused with other content");
      }
    }
    return absl::OkStatus();
  }
  absl::Status AddEdges(const std::string& map, const std::vector<graph::Edge>& edges) override {
    std::lock_guard<std::mutex> lock(mutex_);
    if (auto s = Fail(); !s.ok()) return s;
    for (const graph::Edge& e : edges) {
      if (!nodes.count(e.from_id) || !nodes.count(e.to_id)) {
        return absl::FailedPreconditionError("edge before its nodes");
      }
      this->edges.emplace(e.id, e);
    }
    return absl::OkStatus();
  }
  absl::StatusOr<BackendOptimizeResult> Optimize(const std::string& map, bool robust) override {
    std::lock_guard<std::mutex> lock(mutex_);
    if (auto s = Fail(); !s.ok()) return s;
    optimized = true;
    return BackendOptimizeResult{7, 0.0, 1, 0.0, {}};
  }
  // "Optimised" poses: the nodes' initial guesses shifted by `offset`, so that composition
  // with each scan's keyframe-relative pose can be checked.
  absl::StatusOr<BackendPoses> Poses(const std::string& map,
                                     const std::string& trajectory) override {
    std::lock_guard<std::mutex> lock(mutex_);
    if (auto s = Fail(); !s.ok()) return s;
    BackendPoses out;
    out.revision = optimized ? 7 : 0;
    if (!optimized) return out;
    for (const auto& [id, n] : nodes) out.optimized[id] = offset * n.T_map_node;
    return out;
  }

  void FailTransiently(int calls) {
    std::lock_guard<std::mutex> lock(mutex_);
    transient_failures_ = calls;
  }
  void RefuseEverything() {
    std::lock_guard<std::mutex> lock(mutex_);
    refuse_ = true;
  }
  size_t NodeCount() {
    std::lock_guard<std::mutex> lock(mutex_);
    return nodes.size();
  }

  std::mutex mutex_;
  std::map<std::pair<std::string, std::string>, bool> trajectories;
  std::map<uint64_t, graph::Node> nodes;
  std::map<uint64_t, graph::Edge> edges;
  bool optimized = false;
  Pose3 offset = Pose3{Eigen::Quaterniond(Eigen::AngleAxisd(0.1, Eigen::Vector3d::UnitZ())),
                       Eigen::Vector3d(1.0, 2.0, 0.0)};
  int calls_failed = 0;

 private:
  absl::Status Fail() {
    if (refuse_) return absl::InvalidArgumentError("refused");
    if (transient_failures_ > 0) {
      --transient_failures_;
      ++calls_failed;
      return absl::UnavailableError("backend down");
    }
    return absl::OkStatus();
  }
  int transient_failures_ = 0;
  bool refuse_ = false;
};

// A short simulated 2D office run as frontend requests.
std::vector<ScanRequest> SimulatedScans(const std::string& dir, int scans) {
  sim::SimulationConfig config;
  config.lidar = sim::Default2dLidar();
  config.max_scans = scans;
  auto run = sim::Simulate(config, dir);
  EXPECT_TRUE(run.ok()) << run.status();
  const fs::path robot = run->robots[0].folder;
  auto wheel = io::LoadTrajectory((robot / "odometry.tum").string());
  auto files = io::ListScans((robot / "scans").string());
  EXPECT_TRUE(wheel.ok() && files.ok());
  std::vector<ScanRequest> out;
  for (size_t k = 0; k < files->size(); ++k) {
    auto cloud = io::ReadPointCloud((*files)[k]);
    EXPECT_TRUE(cloud.ok());
    ScanRequest r;
    r.map = "office";
    r.trajectory = "robot_0";
    r.scan_id = k;
    r.stamp_ns = cloud->stamp_ns;
    r.planar = true;
    for (const auto& p : cloud->points) r.points_sensor.push_back(p.cast<double>());
    r.T_odom_base = (*wheel)[k].T_world_body;
    r.T_base_sensor = config.lidar.T_base_sensor;
    out.push_back(std::move(r));
  }
  return out;
}

absl::StatusOr<ScanReply> SubmitAndWait(FrontendEngine& engine, const ScanRequest& scan) {
  std::promise<absl::StatusOr<ScanReply>> promise;
  auto future = promise.get_future();
  engine.Submit(scan, [&](absl::StatusOr<ScanReply> r) { promise.set_value(std::move(r)); });
  return future.get();
}

EngineOptions FastRetries() {
  EngineOptions options;
  options.retry_initial_s = 0.005;
  options.retry_max_s = 0.02;
  return options;
}

class FrontendEngineTest : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    run_dir_ = new testing::TempDir();
    scans_ = new std::vector<ScanRequest>(SimulatedScans(run_dir_->path(), 60));
  }
  static void TearDownTestSuite() {
    delete scans_;
    delete run_dir_;
  }
  static testing::TempDir* run_dir_;
  static std::vector<ScanRequest>* scans_;
  testing::TempDir data_;
};
testing::TempDir* FrontendEngineTest::run_dir_ = nullptr;
std::vector<ScanRequest>* FrontendEngineTest::scans_ = nullptr;

TEST_F(FrontendEngineTest, DeliversEveryKeyframeAndEdgeThroughTransientFailures) {
  auto backend_owner = std::make_unique<FakeBackend>();
  FakeBackend* backend = backend_owner.get();
  backend->FailTransiently(25);  // the backend is down for the first calls
  auto engine = FrontendEngine::Open(data_.path(), FastRetries(), std::move(backend_owner));
  ASSERT_TRUE(engine.ok()) << engine.status();
  std::vector<ScanRecord> records;
  for (const ScanRequest& scan : *scans_) {
    auto reply = SubmitAndWait(**engine, scan);
    ASSERT_TRUE(reply.ok()) << reply.status();
    EXPECT_FALSE(reply->already_processed);
    records.push_back(reply->record);
  }
  auto flushed = (*engine)->Flush("office", 30.0, true);
  ASSERT_TRUE(flushed.ok()) << flushed.status();
  EXPECT_GT(backend->calls_failed, 0);
  EXPECT_TRUE(backend->optimized);
  size_t keyframes = 0;
  for (const ScanRecord& r : records) keyframes += r.new_keyframe ? 1 : 0;
  ASSERT_GE(keyframes, 3u);
  EXPECT_EQ(flushed->nodes_delivered, keyframes);
  EXPECT_EQ(flushed->edges_delivered, keyframes - 1);
  ASSERT_EQ(backend->nodes.size(), keyframes);
  ASSERT_EQ(backend->edges.size(), keyframes - 1);
  for (const ScanRecord& r : records) {
    if (!r.new_keyframe) continue;
    EXPECT_EQ(r.keyframe_id, NodeIdFor("robot_0", r.scan_id));
    ASSERT_TRUE(backend->nodes.count(r.keyframe_id));
    EXPECT_TRUE(backend->nodes.at(r.keyframe_id).planar);
  }
  for (const auto& [id, e] : backend->edges) {
    EXPECT_EQ(id, e.to_id);
    EXPECT_TRUE(graph::ValidateEdgeContent(e).ok()) << graph::ValidateEdgeContent(e);
  }
  // Every scan's pose: the backend's pose of its keyframe composed with the scan's
  // registration to it.
  auto poses = (*engine)->GetScanPoses("office", "robot_0");
  ASSERT_TRUE(poses.ok()) << poses.status();
  ASSERT_EQ(poses->poses.size(), scans_->size());
  for (size_t k = 0; k < records.size(); ++k) {
    EXPECT_TRUE(poses->poses[k].optimized);
    EXPECT_EQ(poses->poses[k].stamp_ns, (*scans_)[k].stamp_ns);
    EXPECT_POSE_NEAR(poses->poses[k].T_map_base, backend->offset * records[k].T_map_base, 1e-9,
                     1e-7);
  }
}

TEST_F(FrontendEngineTest, ResentScansGetTheirStoredResultAndOlderUnknownScansAreRefused) {
  auto engine = FrontendEngine::Open(data_.path(), FastRetries(), std::make_unique<FakeBackend>());
  ASSERT_TRUE(engine.ok());
  for (int k = 0; k < 5; ++k) ASSERT_TRUE(SubmitAndWait(**engine, (*scans_)[k * 2]).ok());
  auto first = SubmitAndWait(**engine, (*scans_)[4]);
  ASSERT_TRUE(first.ok());
  EXPECT_TRUE(first->already_processed);
  auto again = SubmitAndWait(**engine, (*scans_)[6]);
  ASSERT_TRUE(again.ok());
  EXPECT_TRUE(again->already_processed);
  EXPECT_EQ(again->record.scan_id, 6u);
  // Scan 5 was never sent and is older than scan 8: refused, not silently inserted.
  auto late = SubmitAndWait(**engine, (*scans_)[5]);
  EXPECT_EQ(late.status().code(), absl::StatusCode::kFailedPrecondition) << late.status();
}

TEST_F(FrontendEngineTest, RefusesInconsistentScansWithAReasonAndKeepsTheTrajectory) {
  auto engine = FrontendEngine::Open(data_.path(), FastRetries(), std::make_unique<FakeBackend>());
  ASSERT_TRUE(engine.ok());
  ASSERT_TRUE(SubmitAndWait(**engine, (*scans_)[0]).ok());

  ScanRequest three_d = (*scans_)[1];
  three_d.planar = false;
  EXPECT_EQ(SubmitAndWait(**engine, three_d).status().code(),
            absl::StatusCode::kFailedPrecondition);
  ScanRequest moved_sensor = (*scans_)[1];
  moved_sensor.T_base_sensor.translation.x() += 0.1;
  EXPECT_EQ(SubmitAndWait(**engine, moved_sensor).status().code(),
            absl::StatusCode::kInvalidArgument);
  ScanRequest empty = (*scans_)[1];
  empty.points_sensor.resize(3);
  auto refused = SubmitAndWait(**engine, empty);
  EXPECT_EQ(refused.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_NE(refused.status().message().find("valid points"), std::string::npos);
  ScanRequest huge_id = (*scans_)[1];
  huge_id.scan_id = kMaxScanId + 1;
  EXPECT_EQ(SubmitAndWait(**engine, huge_id).status().code(), absl::StatusCode::kInvalidArgument);
  // None of that changed the trajectory: the real next scan still goes through.
  auto next = SubmitAndWait(**engine, (*scans_)[1]);
  ASSERT_TRUE(next.ok()) << next.status();
  EXPECT_FALSE(next->already_processed);
}

// Real logs' stamps jitter: the Intel log's step back 631 times, by up to 0.9 s, while its
// odometry runs in file order. Such scans are processed in scan_id order with their own stamps,
// and planar scans (no per-point times) register exactly as with clean stamps.
TEST_F(FrontendEngineTest, ScansWhoseStampsStepBackOrRepeatAreProcessedWithTheirOwnStamps) {
  std::vector<ScanRequest> jittered = *scans_;
  size_t stepping_back = 0, repeated = 0;
  for (size_t k = 2; k < jittered.size(); ++k) {
    if (k % 3 == 0) {
      jittered[k].stamp_ns = jittered[k - 1].stamp_ns - 150'000'000;  // 0.15 s before
      ++stepping_back;
    } else if (k % 7 == 0) {
      jittered[k].stamp_ns = jittered[k - 1].stamp_ns;
      ++repeated;
    }
  }
  ASSERT_GT(stepping_back, 10u);
  ASSERT_GT(repeated, 2u);

  auto clean = FrontendEngine::Open(data_.path(), FastRetries(), std::make_unique<FakeBackend>());
  ASSERT_TRUE(clean.ok()) << clean.status();
  testing::TempDir other;
  auto engine = FrontendEngine::Open(other.path(), FastRetries(), std::make_unique<FakeBackend>());
  ASSERT_TRUE(engine.ok()) << engine.status();
  for (size_t k = 0; k < jittered.size(); ++k) {
    auto reference = SubmitAndWait(**clean, (*scans_)[k]);
    auto reply = SubmitAndWait(**engine, jittered[k]);
    ASSERT_TRUE(reference.ok()) << reference.status();
    ASSERT_TRUE(reply.ok()) << "scan " << k << ": " << reply.status();
    EXPECT_FALSE(reply->already_processed);
    EXPECT_EQ(reply->record.stamp_ns, jittered[k].stamp_ns);
    EXPECT_POSE_NEAR(reply->record.T_map_base, reference->record.T_map_base, 1e-9, 1e-7);
  }
  ASSERT_TRUE((*engine)->Flush("office", 30.0, true).ok());
  auto poses = (*engine)->GetScanPoses("office", "robot_0");
  ASSERT_TRUE(poses.ok()) << poses.status();
  ASSERT_EQ(poses->poses.size(), jittered.size());
  for (size_t k = 0; k < jittered.size(); ++k) {
    EXPECT_EQ(poses->poses[k].stamp_ns, jittered[k].stamp_ns) << "scan " << k;
  }
}

TEST_F(FrontendEngineTest, ARestartedFrontendContinuesExactlyWhereItStopped) {
  // Reference: one engine over the whole run.
  std::vector<Pose3> reference;
  {
    testing::TempDir other;
    auto engine = FrontendEngine::Open(other.path(), FastRetries(), std::make_unique<FakeBackend>());
    ASSERT_TRUE(engine.ok());
    for (const ScanRequest& scan : *scans_) {
      auto reply = SubmitAndWait(**engine, scan);
      ASSERT_TRUE(reply.ok());
      reference.push_back(reply->record.T_map_base);
    }
  }
  // The same run with the frontend stopped after 25 scans and opened again on its data dir
  // (while the backend refuses everything: nothing is delivered before the restart).
  const size_t half = 25;
  {
    auto backend = std::make_unique<FakeBackend>();
    backend->FailTransiently(1 << 30);
    auto engine = FrontendEngine::Open(data_.path(), FastRetries(), std::move(backend));
    ASSERT_TRUE(engine.ok());
    for (size_t k = 0; k < half; ++k) ASSERT_TRUE(SubmitAndWait(**engine, (*scans_)[k]).ok());
  }
  auto backend_owner = std::make_unique<FakeBackend>();
  FakeBackend* backend = backend_owner.get();
  auto engine = FrontendEngine::Open(data_.path(), FastRetries(), std::move(backend_owner));
  ASSERT_TRUE(engine.ok());
  for (size_t k = half; k < scans_->size(); ++k) {
    auto reply = SubmitAndWait(**engine, (*scans_)[k]);
    ASSERT_TRUE(reply.ok()) << reply.status();
    // The restored reference keyframe comes from the store's float32 cloud: ~1e-7 m of
    // quantisation, nothing more.
    EXPECT_POSE_NEAR(reply->record.T_map_base, reference[k], 1e-5, 1e-4) << "scan " << k;
  }
  // What the first instance could not deliver, the second one does.
  ASSERT_TRUE((*engine)->Flush("office", 30.0, false).ok());
  auto poses = (*engine)->GetScanPoses("office", "robot_0");
  ASSERT_TRUE(poses.ok());
  EXPECT_EQ(poses->poses.size(), scans_->size());
  EXPECT_EQ(backend->edges.size() + 1, backend->nodes.size());
}

TEST_F(FrontendEngineTest, FlushReportsABackendThatRefusesTheData) {
  auto backend = std::make_unique<FakeBackend>();
  backend->RefuseEverything();
  auto engine = FrontendEngine::Open(data_.path(), FastRetries(), std::move(backend));
  ASSERT_TRUE(engine.ok());
  for (int k = 0; k < 15; ++k) ASSERT_TRUE(SubmitAndWait(**engine, (*scans_)[k]).ok());
  auto flushed = (*engine)->Flush("office", 10.0, false);
  EXPECT_EQ(flushed.status().code(), absl::StatusCode::kFailedPrecondition) << flushed.status();
  EXPECT_NE(flushed.status().message().find("refused"), std::string::npos);
}

// A backend whose relaxation takes `solve_delay` and whose "optimised" poses depend on what it
// holds when it relaxes: each node's position scaled about the origin by a factor growing with
// the loop edges it has. A loop search that reads whichever solve has returned sees other
// distances, overlaps and guesses depending on the delay.
class SlowDistortingBackend final : public BackendSink {
 public:
  explicit SlowDistortingBackend(std::chrono::milliseconds solve_delay) : delay_(solve_delay) {}
  absl::Status EnsureTrajectory(const std::string&, const std::string&, bool) override {
    return absl::OkStatus();
  }
  absl::Status AddNodes(const std::string&, const std::vector<graph::Node>& nodes) override {
    std::lock_guard<std::mutex> lock(mutex_);
    for (const graph::Node& n : nodes) nodes_[n.id] = n;
    return absl::OkStatus();
  }
  absl::Status AddEdges(const std::string&, const std::vector<graph::Edge>& edges) override {
    std::lock_guard<std::mutex> lock(mutex_);
    for (const graph::Edge& e : edges) loops_ += e.kind == graph::EdgeKind::kLoop ? 1 : 0;
    return absl::OkStatus();
  }
  absl::StatusOr<BackendOptimizeResult> Optimize(const std::string&, bool) override {
    std::this_thread::sleep_for(delay_);
    std::lock_guard<std::mutex> lock(mutex_);
    solved_.clear();
    const double scale = 1.0 + 0.002 * static_cast<double>(loops_);
    for (const auto& [id, n] : nodes_) {
      solved_[id] = Pose3{n.T_map_node.rotation, scale * n.T_map_node.translation};
    }
    ++solves;
    return BackendOptimizeResult{static_cast<uint64_t>(solves), 0.0, 1, 0.0, {}};
  }
  absl::StatusOr<BackendPoses> Poses(const std::string&, const std::string&) override {
    std::lock_guard<std::mutex> lock(mutex_);
    BackendPoses out;
    out.revision = static_cast<uint64_t>(solves);
    out.optimized = solved_;
    return out;
  }
  int solves = 0;

 private:
  std::chrono::milliseconds delay_;
  std::mutex mutex_;
  std::map<uint64_t, graph::Node> nodes_;
  std::unordered_map<uint64_t, Pose3> solved_;
  size_t loops_ = 0;
};

// Every loop-closure verdict of a replay, in order, and every scan's pose.
struct ReplayOutcome {
  std::vector<std::string> verdicts;
  std::vector<Pose3> poses;
};

ReplayOutcome ReplayWithSolveDelay(const std::vector<ScanRequest>& scans, const std::string& dir,
                                   int delay_ms, bool settled) {
  EngineOptions options = FastRetries();
  options.settled_loop_search = settled;
  auto engine = FrontendEngine::Open(
      dir, options, std::make_unique<SlowDistortingBackend>(std::chrono::milliseconds(delay_ms)));
  EXPECT_TRUE(engine.ok()) << engine.status();
  ReplayOutcome out;
  for (const ScanRequest& scan : scans) {
    auto reply = SubmitAndWait(**engine, scan);
    EXPECT_TRUE(reply.ok()) << reply.status();
    if (!reply.ok()) return out;
    for (const LoopRecord& l : reply->loop_candidates) {
      out.verdicts.push_back(absl::StrCat(l.from_id, "->", l.to_id, l.verified ? " kept" : " refused: ",
                                          l.reason));
    }
    out.poses.push_back(reply->record.T_map_base);
  }
  EXPECT_EQ((*engine)->UnsettledSearches(), 0u);
  return out;
}

// The same scans give the same loop-closure verdicts and poses whether the backend's solves
// return at once or late: each settled search reads the relaxation of everything committed
// before it, not whichever solve happened to be back.
TEST(SettledLoopSearch, TheVerdictsDoNotDependOnWhenTheBackendsSolvesReturn) {
  testing::TempDir run;
  const std::vector<ScanRequest> scans = SimulatedScans(run.path(), 420);
  testing::TempDir fast_dir, slow_dir;
  const ReplayOutcome fast = ReplayWithSolveDelay(scans, fast_dir.path(), 0, true);
  const ReplayOutcome slow = ReplayWithSolveDelay(scans, slow_dir.path(), 40, true);
  size_t kept = 0;
  for (const std::string& v : fast.verdicts) kept += v.find(" kept") != std::string::npos ? 1 : 0;
  ASSERT_GE(kept, 5u) << "the run must close loops for the check to mean anything";
  ASSERT_EQ(fast.verdicts.size(), slow.verdicts.size());
  for (size_t k = 0; k < fast.verdicts.size(); ++k) {
    ASSERT_EQ(slow.verdicts[k], fast.verdicts[k]) << "loop-closure verdict " << k;
  }
  ASSERT_EQ(fast.poses.size(), slow.poses.size());
  for (size_t k = 0; k < fast.poses.size(); ++k) {
    EXPECT_POSE_NEAR(slow.poses[k], fast.poses[k], 1e-9, 1e-7) << "scan " << k;
  }
}

TEST(NodeIds, DeriveFromTrajectoryAndScan) {
  EXPECT_EQ(NodeIdFor("a", 5) & kMaxScanId, 5u);
  EXPECT_EQ(NodeIdFor("a", 5), NodeIdFor("a", 5));
  EXPECT_NE(NodeIdFor("a", 5), NodeIdFor("b", 5));
  EXPECT_NE(NodeIdFor("robot_0", 5), NodeIdFor("robot_1", 5));
}

}  // namespace
}  // namespace tether::frontend
