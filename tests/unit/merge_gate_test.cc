// The merge gate: robots joined only by inter-robot edges merge when enough of them agree, and
// the merged solution places the second robot as if its frame had been known.
#include <gtest/gtest.h>

#include <random>

#include "common/graph/synthetic_graph.h"
#include "server/solver/merge_gate.h"
#include "server/solver/optimizer.h"

namespace tether::solver {
namespace {

double MaxTranslationError(const graph::PoseGraph& estimate, const graph::PoseGraph& truth) {
  double worst = 0.0;
  for (size_t i = 0; i < estimate.nodes.size(); ++i) {
    worst = std::max(worst, (estimate.nodes[i].T_map_node.translation - truth.nodes[i].T_map_node.translation).norm());
  }
  return worst;
}

Pose3 UnknownFrame() {
  Pose3 T;
  T.translation = Eigen::Vector3d(37.0, -12.0, 4.0);
  T.rotation = Eigen::AngleAxisd(2.1, Eigen::Vector3d(0.3, -0.2, 0.93).normalized());
  return T;
}

struct TwoRobots {
  graph::SyntheticGraph s;
  std::vector<uint64_t> inter;
};

TwoRobots MakeTwoRobots(int keep_links) {
  graph::SyntheticGraphOptions o;
  o.shape = graph::SyntheticGraphOptions::Shape::kSphere;
  o.nodes = 600;
  o.seed = 5;
  TwoRobots r{graph::MakeSyntheticGraph(o), {}};
  r.inter = graph::SplitIntoTwoRobots(&r.s.graph, UnknownFrame(), "a", "b");
  // Keep only the first `keep_links` inter-robot edges.
  std::vector<graph::Edge> edges;
  int kept = 0;
  for (graph::Edge& e : r.s.graph.edges) {
    if (e.kind == graph::EdgeKind::kInterRobot && kept++ >= keep_links) continue;
    edges.push_back(std::move(e));
  }
  r.s.graph.edges = std::move(edges);
  r.inter.resize(std::min<size_t>(r.inter.size(), keep_links));
  return r;
}

TEST(MergeGate, EnoughConsistentLinksMergeAndPlaceTheSecondRobot) {
  TwoRobots r = MakeTwoRobots(20);
  ASSERT_EQ(r.inter.size(), 20u);
  OptimizerOptions options;
  options.initialization = Initialization::kNone;  // a warm start: the gate must re-initialise
  options.robust = RobustMode::kGnc;
  auto summary = Optimize(&r.s.graph, options);
  ASSERT_TRUE(summary.ok()) << summary.status();
  ASSERT_EQ(summary->merges.size(), 1u);
  EXPECT_TRUE(summary->merges[0].merged) << summary->merges[0].reason;
  EXPECT_EQ(summary->merges[0].consistent, 20u);
  EXPECT_TRUE(summary->held_edge_ids.empty());
  EXPECT_EQ(summary->components, 1);
  // Robot b lands in robot a's frame, within the noise of the graph.
  EXPECT_LT(MaxTranslationError(r.s.graph, r.s.truth), 1.0);
}

TEST(MergeGate, OneLinkIsNotEnoughAndChangesNothing) {
  TwoRobots r = MakeTwoRobots(1);
  const graph::PoseGraph before = r.s.graph;
  OptimizerOptions options;
  options.initialization = Initialization::kChordal;
  auto summary = Optimize(&r.s.graph, options);
  ASSERT_TRUE(summary.ok()) << summary.status();
  ASSERT_EQ(summary->merges.size(), 1u);
  EXPECT_FALSE(summary->merges[0].merged);
  EXPECT_NE(summary->merges[0].reason.find("1 mutually consistent inter-robot edge of 3 needed"), std::string::npos)
      << summary->merges[0].reason;
  EXPECT_EQ(summary->held_edge_ids, r.inter);
  EXPECT_EQ(summary->components, 2);
  // Robot b stays in its own frame: its first node keeps its pose.
  for (size_t i = 0; i < before.nodes.size(); ++i) {
    if (before.nodes[i].trajectory == "b") {
      EXPECT_LT((r.s.graph.nodes[i].T_map_node.translation - before.nodes[i].T_map_node.translation).norm(), 1e-9);
      break;
    }
  }
}

TEST(MergeGate, FalseLinksAreHeldAndTheConsistentOnesMerge) {
  TwoRobots r = MakeTwoRobots(6);
  // Four false inter-robot edges between the robots, as certain as the true ones.
  std::mt19937_64 rng(9);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  std::vector<uint64_t> a_nodes, b_nodes;
  for (const auto& n : r.s.graph.nodes) (n.trajectory == "a" ? a_nodes : b_nodes).push_back(n.id);
  std::vector<uint64_t> false_ids;
  for (int k = 0; k < 4; ++k) {
    graph::Edge e = r.s.graph.edges.front();
    e.id = 1'000'000 + k;
    e.kind = graph::EdgeKind::kInterRobot;
    e.from_id = a_nodes[static_cast<size_t>((0.5 + 0.5 * u(rng)) * (a_nodes.size() - 1))];
    e.to_id = b_nodes[static_cast<size_t>((0.5 + 0.5 * u(rng)) * (b_nodes.size() - 1))];
    e.T_from_to = Pose3{Eigen::Quaterniond(u(rng), u(rng), u(rng), u(rng)).normalized(),
                        Eigen::Vector3d(5 * u(rng), 5 * u(rng), 5 * u(rng))};
    false_ids.push_back(e.id);
    r.s.graph.edges.push_back(e);
  }
  const MergeGateResult gate = GateInterRobotEdges(r.s.graph, {});
  ASSERT_EQ(gate.links.size(), 1u);
  EXPECT_TRUE(gate.links[0].merged);
  EXPECT_EQ(gate.links[0].consistent, 6u);
  EXPECT_EQ(gate.held_edge_ids, false_ids);
  EXPECT_EQ(gate.merging_edge_ids, r.inter);

  OptimizerOptions options;
  options.initialization = Initialization::kChordal;
  options.robust = RobustMode::kGnc;
  auto summary = Optimize(&r.s.graph, options);
  ASSERT_TRUE(summary.ok()) << summary.status();
  EXPECT_LT(MaxTranslationError(r.s.graph, r.s.truth), 1.0);
}

TEST(MergeGate, OnlyFalseLinksNeverMerge) {
  TwoRobots r = MakeTwoRobots(0);
  std::mt19937_64 rng(11);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  std::vector<uint64_t> a_nodes, b_nodes;
  for (const auto& n : r.s.graph.nodes) (n.trajectory == "a" ? a_nodes : b_nodes).push_back(n.id);
  for (int k = 0; k < 8; ++k) {
    graph::Edge e = r.s.graph.edges.front();
    e.id = 2'000'000 + k;
    e.kind = graph::EdgeKind::kInterRobot;
    e.from_id = a_nodes[static_cast<size_t>((0.5 + 0.5 * u(rng)) * (a_nodes.size() - 1))];
    e.to_id = b_nodes[static_cast<size_t>((0.5 + 0.5 * u(rng)) * (b_nodes.size() - 1))];
    e.T_from_to = Pose3{Eigen::Quaterniond(u(rng), u(rng), u(rng), u(rng)).normalized(),
                        Eigen::Vector3d(5 * u(rng), 5 * u(rng), 5 * u(rng))};
    r.s.graph.edges.push_back(e);
  }
  const MergeGateResult gate = GateInterRobotEdges(r.s.graph, {});
  ASSERT_EQ(gate.links.size(), 1u);
  EXPECT_FALSE(gate.links[0].merged) << gate.links[0].reason;
  EXPECT_EQ(gate.held_edge_ids.size(), 8u);
}

}  // namespace
}  // namespace tether::solver
