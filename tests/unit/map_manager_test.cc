#include "server/maps/map_manager.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <chrono>
#include <map>
#include <mutex>
#include <set>
#include <thread>

#include "common/graph/g2o_io.h"
#include "common/graph/synthetic_graph.h"
#include "server/solver/optimizer.h"
#include "tests/test_util.h"

namespace tether::maps {
namespace {

using absl::StatusCode;

class MapManagerTest : public ::testing::Test {
 protected:
  void SetUp() override { Reopen(); }
  void Reopen() {
    manager_.reset();
    auto m = MapManager::Open(dir_.path());
    ASSERT_TRUE(m.ok()) << m.status();
    manager_ = std::move(*m);
  }
  void CreateWithTrajectory(const std::string& map, const std::string& trajectory, bool planar) {
    bool created = false;
    ASSERT_TRUE(manager_->CreateMap(map, &created).ok());
    ASSERT_TRUE(manager_->AddTrajectory(map, trajectory, planar).ok());
  }
  uint64_t Revision(const std::string& map) { return manager_->GetMap(map)->revision; }

  // Adds a synthetic graph's nodes and edges as a client would.
  graph::SyntheticGraph AddSynthetic(const std::string& map, int nodes) {
    graph::SyntheticGraphOptions o;
    o.nodes = nodes;
    graph::SyntheticGraph s = graph::MakeSyntheticGraph(o);
    CreateWithTrajectory(map, "synthetic", false);
    EXPECT_TRUE(manager_->AddNodes(map, s.graph.nodes).ok());
    EXPECT_TRUE(manager_->AddEdges(map, s.graph.edges).ok());
    return s;
  }

  testing::TempDir dir_;
  std::unique_ptr<MapManager> manager_;
};

graph::Node Node3(uint64_t id, double x) {
  graph::Node n;
  n.id = id;
  n.trajectory = "t";
  n.T_map_node.translation.x() = x;
  return n;
}

graph::Edge Edge3(uint64_t id, uint64_t from, uint64_t to) {
  graph::Edge e;
  e.id = id;
  e.from_id = from;
  e.to_id = to;
  e.T_from_to.translation.x() = 1.0;
  e.information = Eigen::MatrixXd::Identity(6, 6);
  return e;
}

TEST_F(MapManagerTest, CreateIsIdempotentAndNamesAreChecked) {
  bool created = false;
  ASSERT_TRUE(manager_->CreateMap("lab", &created).ok());
  EXPECT_TRUE(created);
  ASSERT_TRUE(manager_->CreateMap("lab", &created).ok());
  EXPECT_FALSE(created);
  EXPECT_EQ(manager_->ListMaps().size(), 1u);
  EXPECT_EQ(manager_->CreateMap("", &created).status().code(), StatusCode::kInvalidArgument);
  EXPECT_EQ(manager_->CreateMap("../etc", &created).status().code(),
            StatusCode::kInvalidArgument);
  EXPECT_EQ(manager_->GetMap("missing").status().code(), StatusCode::kNotFound);
}

TEST_F(MapManagerTest, RetriedWritesChangeNothingAndConflictsAreRefused) {
  CreateWithTrajectory("m", "t", false);
  auto first = manager_->AddNodes("m", {Node3(1, 0.0), Node3(2, 1.0)});
  ASSERT_TRUE(first.ok());
  EXPECT_EQ(first->added, 2u);
  const uint64_t revision = Revision("m");
  auto retry = manager_->AddNodes("m", {Node3(1, 0.0), Node3(2, 1.0)});
  ASSERT_TRUE(retry.ok());
  EXPECT_EQ(retry->added, 0u);
  EXPECT_EQ(retry->unchanged, 2u);
  EXPECT_EQ(Revision("m"), revision);

  auto conflict = manager_->AddNodes("m", {Node3(3, 0.0), Node3(2, 5.0)});
  EXPECT_EQ(conflict.status().code(), StatusCode::kAlreadyExists);
  EXPECT_EQ(manager_->GetMap("m")->node_count, 2u) << "node 3 must not be added either";
  EXPECT_EQ(Revision("m"), revision);

  ASSERT_TRUE(manager_->AddEdges("m", {Edge3(10, 1, 2)}).ok());
  graph::Edge changed = Edge3(10, 1, 2);
  changed.T_from_to.translation.x() = 1.1;
  EXPECT_EQ(manager_->AddEdges("m", {changed}).status().code(), StatusCode::kAlreadyExists);
  EXPECT_TRUE(manager_->AddEdges("m", {Edge3(10, 1, 2)}).ok());
  EXPECT_EQ(manager_->GetMap("m")->edge_count, 1u);
}

TEST_F(MapManagerTest, BadEdgesAreRefusedWithTheirReasonAndNothingChanges) {
  CreateWithTrajectory("m", "t", false);
  ASSERT_TRUE(manager_->AddNodes("m", {Node3(1, 0.0), Node3(2, 1.0)}).ok());
  const uint64_t revision = Revision("m");
  struct Case {
    const char* name;
    graph::Edge edge;
    StatusCode code;
  };
  std::vector<Case> cases;
  graph::Edge nan = Edge3(20, 1, 2);
  nan.T_from_to.translation.y() = std::nan("");
  cases.push_back({"nan measurement", nan, StatusCode::kInvalidArgument});
  graph::Edge inf_info = Edge3(21, 1, 2);
  inf_info.information(3, 3) = INFINITY;
  cases.push_back({"infinite information", inf_info, StatusCode::kInvalidArgument});
  graph::Edge not_pd = Edge3(22, 1, 2);
  not_pd.information(0, 0) = -1.0;
  cases.push_back({"non-PD information", not_pd, StatusCode::kInvalidArgument});
  cases.push_back({"unknown node", Edge3(23, 1, 99), StatusCode::kFailedPrecondition});
  cases.push_back({"self-edge", Edge3(24, 2, 2), StatusCode::kInvalidArgument});
  graph::Edge planar_info = Edge3(25, 1, 2);
  planar_info.information = Eigen::MatrixXd::Identity(3, 3);
  cases.push_back({"planar information between 3D nodes", planar_info,
                   StatusCode::kInvalidArgument});
  for (const Case& c : cases) {
    auto result = manager_->AddEdges("m", {Edge3(30, 1, 2), c.edge});
    EXPECT_EQ(result.status().code(), c.code) << c.name << ": " << result.status();
    EXPECT_FALSE(result.status().message().empty()) << c.name;
  }
  EXPECT_EQ(Revision("m"), revision);
  EXPECT_EQ(manager_->GetMap("m")->edge_count, 0u);
  EXPECT_EQ(manager_->AddNodes("m", {[] {
                                 graph::Node n = Node3(5, 0.0);
                                 n.trajectory = "nope";
                                 return n;
                               }()})
                .status()
                .code(),
            StatusCode::kFailedPrecondition);
}

TEST_F(MapManagerTest, OptimiseEmptyMapIsFailedPrecondition) {
  bool created;
  ASSERT_TRUE(manager_->CreateMap("empty", &created).ok());
  EXPECT_EQ(manager_->OptimizeAndWait("empty", {}).status().code(),
            StatusCode::kFailedPrecondition);
  EXPECT_EQ(manager_->OptimizeAndWait("absent", {}).status().code(), StatusCode::kNotFound);
}

TEST_F(MapManagerTest, OptimisedPosesSurviveRestartExactly) {
  graph::SyntheticGraph s = AddSynthetic("sphere", 300);
  auto record = manager_->OptimizeAndWait("sphere", {});
  ASSERT_TRUE(record.ok()) << record.status();
  EXPECT_TRUE(record->converged);
  EXPECT_EQ(record->initialization, static_cast<int>(InitChoice::kChordal));
  EXPECT_EQ(record->revision, Revision("sphere"));
  auto before = manager_->GetPoses("sphere", "", std::nullopt, 100000);
  ASSERT_TRUE(before.ok());
  Reopen();
  auto after = manager_->GetPoses("sphere", "", std::nullopt, 100000);
  ASSERT_TRUE(after.ok());
  EXPECT_EQ(after->optimized_revision, record->revision);
  ASSERT_EQ(after->poses.size(), before->poses.size());
  for (size_t i = 0; i < after->poses.size(); ++i) {
    EXPECT_TRUE(after->poses[i].optimized);
    EXPECT_TRUE(after->poses[i].T_map_node == before->poses[i].T_map_node);
  }
  EXPECT_EQ(manager_->GetMap("sphere")->last_optimization.final_chi2, record->final_chi2);
  // Optimised poses are closer to the truth than the odometry guess.
  double worst = 0.0;
  for (const PoseRecord& p : after->poses) {
    worst = std::max(worst, (p.T_map_node.translation -
                             s.truth.FindNode(p.id)->T_map_node.translation).norm());
  }
  EXPECT_LT(worst, 0.5);
}

TEST_F(MapManagerTest, MergeVerdictsAndAnchorsSurviveRestart) {
  graph::SyntheticGraphOptions o;
  o.nodes = 200;
  graph::SyntheticGraph s = graph::MakeSyntheticGraph(o);
  Pose3 offset;
  offset.translation = Eigen::Vector3d(10.0, -4.0, 1.0);
  std::vector<uint64_t> links = graph::SplitIntoTwoRobots(&s.graph, offset, "a", "b");
  ASSERT_GE(links.size(), 3u);
  // Two links only: not enough to merge.
  std::vector<graph::Edge> edges;
  for (const graph::Edge& e : s.graph.edges) {
    if (e.kind != graph::EdgeKind::kInterRobot || e.id == links[0] || e.id == links[1]) edges.push_back(e);
  }
  bool created = false;
  ASSERT_TRUE(manager_->CreateMap("fleet", &created).ok());
  ASSERT_TRUE(manager_->AddTrajectory("fleet", "a", false).ok());
  ASSERT_TRUE(manager_->AddTrajectory("fleet", "b", false).ok());
  ASSERT_TRUE(manager_->AddNodes("fleet", s.graph.nodes).ok());
  ASSERT_TRUE(manager_->AddEdges("fleet", edges).ok());
  auto record = manager_->OptimizeAndWait("fleet", {});
  ASSERT_TRUE(record.ok()) << record.status();
  ASSERT_EQ(record->merges.size(), 1u);
  EXPECT_FALSE(record->merges[0].merged);
  EXPECT_EQ(record->held_edge_ids, (std::vector<uint64_t>{links[0], links[1]}));
  Reopen();
  const store::OptimizationRecord stored = manager_->GetMap("fleet")->last_optimization;
  ASSERT_EQ(stored.merges.size(), 1u);
  EXPECT_EQ(stored.merges[0].reason, record->merges[0].reason);
  EXPECT_EQ(stored.merges[0].trajectories_b, std::vector<std::string>{"b"});
  EXPECT_EQ(stored.held_edge_ids, record->held_edge_ids);
  auto page = manager_->GetPoses("fleet", "", std::nullopt, 10);
  ASSERT_TRUE(page.ok());
  ASSERT_EQ(page->anchors.size(), 2u);
  EXPECT_EQ(page->anchors[1].linked, std::vector<std::string>{"b"});  // still its own frame
  // A third consistent link: the robots merge and share one frame.
  ASSERT_TRUE(manager_->AddEdges("fleet", {*std::find_if(s.graph.edges.begin(), s.graph.edges.end(),
                                                          [&](const graph::Edge& e) { return e.id == links[2]; })})
                  .ok());
  record = manager_->OptimizeAndWait("fleet", {});
  ASSERT_TRUE(record.ok()) << record.status();
  EXPECT_TRUE(record->merges[0].merged) << record->merges[0].reason;
  page = manager_->GetPoses("fleet", "", std::nullopt, 10);
  ASSERT_TRUE(page.ok());
  EXPECT_EQ(page->anchors[1].linked, (std::vector<std::string>{"a", "b"}));
}

TEST_F(MapManagerTest, ConcurrentOptimiseRequestsShareOneResult) {
  AddSynthetic("m", 400);
  std::vector<absl::StatusOr<store::OptimizationRecord>> results(6, absl::UnknownError("unset"));
  std::vector<std::thread> callers;
  for (size_t i = 0; i < results.size(); ++i) {
    callers.emplace_back([&, i] { results[i] = manager_->OptimizeAndWait("m", {}); });
  }
  for (auto& t : callers) t.join();
  std::set<double> distinct_seconds;
  for (const auto& r : results) {
    ASSERT_TRUE(r.ok()) << r.status();
    distinct_seconds.insert(r->seconds);
    EXPECT_EQ(r->revision, results[0]->revision);
  }
  // The first solve answers everything queued with it; later ones see an unchanged revision
  // and get the same result back, so one solve ran.
  EXPECT_EQ(distinct_seconds.size(), 1u);
}

TEST_F(MapManagerTest, RemoveEdgesRetractsAndCountsAbsentOnes) {
  CreateWithTrajectory("m", "t", false);
  ASSERT_TRUE(manager_->AddNodes("m", {Node3(1, 0.0), Node3(2, 1.0)}).ok());
  ASSERT_TRUE(manager_->AddEdges("m", {Edge3(1, 1, 2), Edge3(2, 1, 2)}).ok());
  auto removed = manager_->RemoveEdges("m", {2, 77});
  ASSERT_TRUE(removed.ok());
  EXPECT_EQ(removed->added, 1u);
  EXPECT_EQ(removed->unchanged, 1u);
  Reopen();
  EXPECT_EQ(manager_->GetMap("m")->edge_count, 1u);
}

TEST_F(MapManagerTest, DeleteIsDurable) {
  AddSynthetic("gone", 50);
  ASSERT_TRUE(manager_->OptimizeAndWait("gone", {}).ok());
  ASSERT_TRUE(manager_->DeleteMap("gone").ok());
  EXPECT_EQ(manager_->GetMap("gone").status().code(), StatusCode::kNotFound);
  Reopen();
  EXPECT_TRUE(manager_->ListMaps().empty());
}

TEST_F(MapManagerTest, ImportRefusesNonPdUnlessRepairedAndRetriesAreIdempotent) {
  const std::string text =
      "EDGE_SE2 0 1 1 0 0 1 2 0 1 0 1\n"
      "EDGE_SE2 1 2 1 0 0 1 0 0 1 0 1\n"
      "EDGE_SE2 2 0 -2 0 0 1 0 0 1 0 1\n";
  ImportOptions options;
  options.create_map = true;
  auto refused = manager_->ImportG2o("imp", text, options);
  EXPECT_EQ(refused.status().code(), StatusCode::kInvalidArgument);
  EXPECT_NE(std::string(refused.status().message()).find("not positive definite"),
            std::string::npos);
  options.repair_information = true;
  auto imported = manager_->ImportG2o("imp", text, options);
  ASSERT_TRUE(imported.ok()) << imported.status();
  EXPECT_EQ(imported->nodes_added, 3u);
  EXPECT_EQ(imported->edges_added, 3u);
  EXPECT_EQ(imported->repaired_information, 1u);
  EXPECT_EQ(imported->nodes_without_vertex, 3u);
  auto again = manager_->ImportG2o("imp", text, options);
  ASSERT_TRUE(again.ok()) << again.status();
  EXPECT_EQ(again->nodes_added, 0u);
  EXPECT_EQ(again->edges_added, 0u);
  EXPECT_EQ(again->revision, imported->revision);
  auto map = manager_->GetMap("imp");
  ASSERT_TRUE(map.ok());
  ASSERT_EQ(map->trajectories.size(), 1u);
  EXPECT_TRUE(map->trajectories[0].planar);

  EXPECT_EQ(manager_->ImportG2o("imp", "EDGE_SE2 0 1 nope\n", options).status().code(),
            StatusCode::kInvalidArgument);
  ImportOptions no_create;
  EXPECT_EQ(manager_->ImportG2o("absent", text, no_create).status().code(),
            StatusCode::kNotFound);
}

TEST_F(MapManagerTest, ExportAndPagingSeeTheSamePoses) {
  AddSynthetic("m", 120);
  ASSERT_TRUE(manager_->OptimizeAndWait("m", {}).ok());
  auto g2o = manager_->Export("m", ExportFormat::kG2o, "");
  ASSERT_TRUE(g2o.ok());
  auto parsed = graph::ReadG2o(g2o->text, "export");
  ASSERT_TRUE(parsed.ok()) << parsed.status();
  EXPECT_EQ(parsed->graph.nodes.size(), 120u);
  auto tum = manager_->Export("m", ExportFormat::kTum, "");
  ASSERT_TRUE(tum.ok());
  EXPECT_EQ(std::count(tum->text.begin(), tum->text.end(), '\n'), 120);

  std::vector<uint64_t> paged;
  std::optional<std::pair<std::string, uint64_t>> after;
  for (;;) {
    auto page = manager_->GetPoses("m", "", after, 50);
    ASSERT_TRUE(page.ok());
    for (const auto& p : page->poses) paged.push_back(p.id);
    if (!page->more) break;
    after = std::make_pair(page->poses.back().trajectory, page->poses.back().id);
  }
  ASSERT_EQ(paged.size(), 120u);
  for (size_t i = 0; i < paged.size(); ++i) EXPECT_EQ(paged[i], i);
  EXPECT_EQ(manager_->Export("m", ExportFormat::kTum, "nope").status().code(),
            StatusCode::kNotFound);
}


// Records what reaches a WatchPoses subscriber; `acknowledge`: finish each send at once (a fast
// reader) or never (a reader that stalled).
class CollectingSink final : public PoseUpdateSink {
 public:
  explicit CollectingSink(bool acknowledge) : acknowledge_(acknowledge) {}
  void Attach(std::shared_ptr<PoseSubscription> s) {
    subscription_ = std::move(s);
    subscription_->Start();
  }
  void Send(const PoseUpdate& update) override {
    {
      std::lock_guard<std::mutex> lock(mutex_);
      updates_.push_back(update);
      for (const PoseRecord& p : update.poses) latest_[p.id] = p.T_map_node;
    }
    if (acknowledge_ && subscription_) subscription_->Sent();
  }
  void End(const absl::Status&) override {}
  std::vector<PoseUpdate> updates() {
    std::lock_guard<std::mutex> lock(mutex_);
    return updates_;
  }
  std::map<uint64_t, Pose3> latest() {
    std::lock_guard<std::mutex> lock(mutex_);
    return latest_;
  }

 private:
  const bool acknowledge_;
  std::shared_ptr<PoseSubscription> subscription_;
  std::mutex mutex_;
  std::vector<PoseUpdate> updates_;
  std::map<uint64_t, Pose3> latest_;
};

TEST_F(MapManagerTest, LiveMapsRelaxInTheBackgroundAndPushEveryChange) {
  LiveSettings live;
  live.enabled = true;
  bool created = false;
  ASSERT_TRUE(manager_->CreateMap("live", &created, live).ok());
  ASSERT_TRUE(manager_->AddTrajectory("live", "robot", false).ok());
  CollectingSink fast(true), stalled(false);
  auto fast_sub = manager_->WatchPoses("live", "", &fast);
  ASSERT_TRUE(fast_sub.ok()) << fast_sub.status();
  fast.Attach(*fast_sub);
  auto stalled_sub = manager_->WatchPoses("live", "robot", &stalled);
  ASSERT_TRUE(stalled_sub.ok());
  stalled.Attach(*stalled_sub);
  EXPECT_EQ(manager_->WatchPoses("live", "nobody", &stalled).status().code(), StatusCode::kNotFound);

  graph::SyntheticGraphOptions o;
  o.nodes = 300;
  const graph::SyntheticGraph s = graph::MakeSyntheticGraph(o);
  std::vector<std::vector<graph::Edge>> edges_at(s.graph.nodes.size());
  for (const auto& e : s.graph.edges) edges_at[std::max(e.from_id, e.to_id)].push_back(e);
  uint64_t revision = 0;
  for (const graph::Node& n : s.graph.nodes) {
    graph::Node node = n;
    node.trajectory = "robot";
    auto written = manager_->AddNodes("live", {node}, edges_at[n.id]);
    ASSERT_TRUE(written.ok()) << written.status();
    revision = written->revision;
  }
  // No one asked for a solve: the map relaxes itself up to the last write.
  for (int i = 0; i < 300 && manager_->GetMap("live")->last_optimization.revision != revision; ++i) {
    std::this_thread::sleep_for(std::chrono::milliseconds(100));
  }
  const MapSummary summary = *manager_->GetMap("live");
  ASSERT_EQ(summary.last_optimization.revision, revision);
  graph::PoseGraph batch = s.graph;
  solver::OptimizerOptions options;
  options.initialization = solver::Initialization::kChordal;
  auto batch_summary = solver::Optimize(&batch, options);
  ASSERT_TRUE(batch_summary.ok());
  EXPECT_NEAR(summary.last_optimization.final_chi2, batch_summary->final_chi2, 1e-6 * batch_summary->final_chi2);

  // The fast subscriber saw a snapshot, then changes; applied in order they give every pose.
  const std::vector<PoseUpdate> updates = fast.updates();
  ASSERT_GT(updates.size(), 2u);
  EXPECT_EQ(updates.front().cause, PoseUpdate::Cause::kSnapshot);
  bool composed = false, solved = false;
  for (size_t i = 1; i < updates.size(); ++i) {
    EXPECT_GE(updates[i].sequence, updates[i - 1].sequence);
    composed |= updates[i].cause == PoseUpdate::Cause::kComposed;
    solved |= updates[i].cause == PoseUpdate::Cause::kSolved;
  }
  EXPECT_TRUE(composed && solved);
  EXPECT_EQ(updates.back().solved_revision, revision);
  auto page = manager_->GetPoses("live", "", std::nullopt, 1000);
  ASSERT_TRUE(page.ok());
  const std::map<uint64_t, Pose3> pushed = fast.latest();
  ASSERT_EQ(pushed.size(), page->poses.size());
  for (const PoseRecord& p : page->poses) EXPECT_POSE_NEAR(pushed.at(p.id), p.T_map_node, 1e-9, 1e-7);
  // The stalled one holds its first update only: it never held anyone up.
  EXPECT_EQ(stalled.updates().size(), 1u);
  (*fast_sub)->Close();
  (*stalled_sub)->Close();

  // Settings and the last live solve survive a restart.
  Reopen();
  const MapSummary reopened = *manager_->GetMap("live");
  EXPECT_TRUE(reopened.live.enabled);
  EXPECT_EQ(reopened.last_optimization.revision, revision);
  LiveSettings other = live;
  other.enabled = false;
  EXPECT_EQ(manager_->CreateMap("live", &created, other).status().code(), StatusCode::kAlreadyExists);
  ASSERT_TRUE(manager_->UpdateLiveSettings("live", other).ok());
  EXPECT_FALSE(manager_->GetMap("live")->live.enabled);
}

}  // namespace
}  // namespace tether::maps
