#include "server/maps/live_estimate.h"

#include <gtest/gtest.h>

#include "common/graph/synthetic_graph.h"
#include "server/solver/optimizer.h"
#include "tests/test_util.h"

namespace tether::maps {
namespace {

graph::Node NodeAt(uint64_t id, const std::string& trajectory, const Pose3& pose) {
  graph::Node n;
  n.id = id;
  n.trajectory = trajectory;
  n.T_map_node = pose;
  return n;
}

graph::Edge Between(uint64_t id, uint64_t from, uint64_t to, const Pose3& T, graph::EdgeKind kind) {
  graph::Edge e;
  e.id = id;
  e.from_id = from;
  e.to_id = to;
  e.kind = kind;
  e.T_from_to = T;
  e.information = Eigen::MatrixXd::Identity(6, 6);
  return e;
}

Pose3 Step(double x, double yaw) { return PoseFromPlanar(x, 0.0, yaw); }

// Appends to the graph and tells the estimate, as a write does.
LiveEstimate::Change Write(graph::PoseGraph* g, LiveEstimate* live, const LiveEstimate::Poses& solved,
                           std::vector<graph::Node> nodes, std::vector<graph::Edge> edges) {
  for (const auto& n : nodes) g->AddNode(n);
  for (const auto& e : edges) g->edges.push_back(e);
  return live->Add(*g, solved, nodes, edges);
}

TEST(LiveEstimate, OdometryComposesExactlyAndOnlyCyclesNeedASolve) {
  graph::PoseGraph g;
  LiveEstimate live;
  LiveEstimate::Poses solved;
  // Submitted poses are deliberately wrong: the odometry edge decides.
  auto c = Write(&g, &live, solved, {NodeAt(1, "a", Pose3::Identity())}, {});
  EXPECT_FALSE(c.needs_solve);
  EXPECT_EQ(c.placed, std::vector<uint64_t>{1});
  Pose3 expected = Pose3::Identity();
  for (uint64_t id = 2; id <= 5; ++id) {
    c = Write(&g, &live, solved, {NodeAt(id, "a", Step(100, 0))},
              {Between(id, id - 1, id, Step(1.0, 0.1), graph::EdgeKind::kOdometry)});
    expected = expected * Step(1.0, 0.1);
    EXPECT_FALSE(c.needs_solve) << "a tree edge is composed, not solved";
    EXPECT_POSE_NEAR(*live.Estimate(g, solved, id), expected, 1e-12, 1e-9);
  }
  // A loop closure, or odometry between two tied nodes, changes the solution elsewhere.
  EXPECT_TRUE(Write(&g, &live, solved, {}, {Between(10, 1, 5, Step(3.9, 0.4), graph::EdgeKind::kLoop)}).needs_solve);
  EXPECT_TRUE(Write(&g, &live, solved, {}, {Between(11, 2, 4, Step(2.0, 0.2), graph::EdgeKind::kOdometry)}).needs_solve);
  // An edge given backwards (new node as `from`) composes through its inverse.
  c = Write(&g, &live, solved, {NodeAt(6, "a", Pose3::Identity())},
            {Between(12, 6, 5, Step(1.0, 0.1).Inverse(), graph::EdgeKind::kOdometry)});
  EXPECT_FALSE(c.needs_solve);
  EXPECT_POSE_NEAR(*live.Estimate(g, solved, 6), expected * Step(1.0, 0.1), 1e-12, 1e-9);
}

TEST(LiveEstimate, NodesAddedDuringASolveFollowItsResult) {
  graph::PoseGraph g;
  LiveEstimate live;
  LiveEstimate::Poses solved;
  Write(&g, &live, solved, {NodeAt(1, "a", Pose3::Identity())}, {});
  Write(&g, &live, solved, {NodeAt(2, "a", Step(1, 0))}, {Between(2, 1, 2, Step(1, 0), graph::EdgeKind::kOdometry)});
  // A solve covers nodes 1-2 and moves node 2; meanwhile node 3 (composed) and node 4 (no edge
  // yet, submitted 1 m past node 3's submitted pose) arrive.
  Write(&g, &live, solved, {NodeAt(3, "a", Step(2, 0))}, {Between(3, 2, 3, Step(1, 0), graph::EdgeKind::kOdometry)});
  Write(&g, &live, solved, {NodeAt(4, "a", Step(3, 0))}, {});
  solved[1] = Pose3::Identity();
  solved[2] = PoseFromPlanar(1.0, 0.5, 0.2);
  const std::vector<uint64_t> moved = live.Recompose(g, solved, {{"a", 2}});
  EXPECT_EQ(moved, (std::vector<uint64_t>{3, 4}));
  EXPECT_EQ(live.composed_count(), 2u);
  const Pose3 node3 = solved[2] * Step(1, 0);
  EXPECT_POSE_NEAR(*live.Estimate(g, solved, 3), node3, 1e-12, 1e-9);
  // Node 4 takes the correction node 3 received: submitted 3 -> 4 is 1 m ahead.
  EXPECT_POSE_NEAR(*live.Estimate(g, solved, 4), node3 * Step(1, 0), 1e-12, 1e-9);
}

TEST(LiveEstimate, ComposedOdometryPlusASolveEqualsTheBatchSolution) {
  // Stream a synthetic graph; solve whenever an edge needs it; the estimate is the batch
  // solution at the end, and between solves each composed node sits where the last solve and
  // its odometry put it.
  graph::SyntheticGraphOptions o;
  o.nodes = 120;
  const graph::SyntheticGraph s = graph::MakeSyntheticGraph(o);
  graph::PoseGraph g;
  LiveEstimate live;
  LiveEstimate::Poses solved;
  std::vector<std::vector<graph::Edge>> edges_at(s.graph.nodes.size());
  for (const auto& e : s.graph.edges) edges_at[std::max(e.from_id, e.to_id)].push_back(e);
  int solves = 0;
  for (size_t i = 0; i < s.graph.nodes.size(); ++i) {
    const auto change = Write(&g, &live, solved, {s.graph.nodes[i]}, edges_at[s.graph.nodes[i].id]);
    if (!change.needs_solve) continue;
    graph::PoseGraph working = g;
    for (auto& n : working.nodes) n.T_map_node = *live.Estimate(g, solved, n.id);
    solver::OptimizerOptions options;
    ASSERT_TRUE(solver::Optimize(&working, options).ok());
    solved.clear();
    for (const auto& n : working.nodes) solved[n.id] = n.T_map_node;
    live.Recompose(g, solved, {{working.nodes.back().trajectory, working.nodes.back().id}});
    ++solves;
  }
  EXPECT_GT(solves, 5);
  graph::PoseGraph batch = s.graph;
  solver::OptimizerOptions options;
  options.initialization = solver::Initialization::kChordal;
  auto batch_summary = solver::Optimize(&batch, options);
  ASSERT_TRUE(batch_summary.ok());
  graph::PoseGraph streamed = g;
  for (auto& n : streamed.nodes) n.T_map_node = *live.Estimate(g, solved, n.id);
  solver::OptimizerOptions evaluate;  // chi2 of the streamed estimate as it stands
  evaluate.initialization = solver::Initialization::kNone;
  evaluate.max_iterations = 1;
  auto streamed_summary = solver::Optimize(&streamed, evaluate);
  ASSERT_TRUE(streamed_summary.ok());
  EXPECT_NEAR(streamed_summary->initial_chi2, batch_summary->final_chi2, 1e-6 * batch_summary->final_chi2);
}

}  // namespace
}  // namespace tether::maps
