#include "server/solver/initialization.h"

#include <gtest/gtest.h>

#include "common/graph/synthetic_graph.h"
#include "tests/test_util.h"

namespace tether::solver {
namespace {

using graph::SyntheticGraphOptions;

graph::SyntheticGraph Noiseless(SyntheticGraphOptions::Shape shape, int nodes) {
  SyntheticGraphOptions o;
  o.shape = shape;
  o.nodes = nodes;
  o.translation_sigma_m = 1e-12;
  o.rotation_sigma_rad = 1e-12;
  return graph::MakeSyntheticGraph(o);
}

// Scrambles every node but the first, so that the initialisation has to do all the work.
void Scramble(graph::PoseGraph* g) {
  for (size_t i = 1; i < g->nodes.size(); ++i) {
    g->nodes[i].T_map_node = g->nodes[i].planar ? PoseFromPlanar(7.0, -3.0, 2.0)
                                                : Pose3{Eigen::Quaterniond(0.5, 0.5, 0.5, 0.5),
                                                        Eigen::Vector3d(7, -3, 2)};
  }
}

class ChordalOnNoiselessGraphs
    : public ::testing::TestWithParam<SyntheticGraphOptions::Shape> {};

TEST_P(ChordalOnNoiselessGraphs, RecoversGroundTruth) {
  graph::SyntheticGraph s = Noiseless(GetParam(), 300);
  Scramble(&s.graph);
  ASSERT_TRUE(ChordalInitialize(&s.graph, {}).ok());
  for (size_t i = 0; i < s.graph.nodes.size(); ++i) {
    EXPECT_POSE_NEAR(s.graph.nodes[i].T_map_node, s.truth.nodes[i].T_map_node, 1e-6, 1e-6)
        << "node " << i;
    if (s.graph.nodes[i].planar) {
      EXPECT_EQ(s.graph.nodes[i].T_map_node.translation.z(), 0.0);
    }
  }
}

TEST_P(ChordalOnNoiselessGraphs, OdometryCompositionRecoversGroundTruth) {
  graph::SyntheticGraph s = Noiseless(GetParam(), 300);
  Scramble(&s.graph);
  ASSERT_TRUE(OdometryInitialize(&s.graph, {}).ok());
  for (size_t i = 0; i < s.graph.nodes.size(); ++i) {
    EXPECT_POSE_NEAR(s.graph.nodes[i].T_map_node, s.truth.nodes[i].T_map_node, 1e-6, 1e-6)
        << "node " << i;
  }
}

INSTANTIATE_TEST_SUITE_P(Shapes, ChordalOnNoiselessGraphs,
                         ::testing::Values(SyntheticGraphOptions::Shape::kSphere,
                                           SyntheticGraphOptions::Shape::kManhattan));

TEST(Chordal, NoisyGraphLandsNearTruthAndBeatsOdometry) {
  SyntheticGraphOptions o;
  o.nodes = 600;
  o.translation_sigma_m = 0.05;
  o.rotation_sigma_rad = 0.02;
  graph::SyntheticGraph s = graph::MakeSyntheticGraph(o);
  graph::PoseGraph odometry = s.graph;  // the generator's initial guess is the odometry chain
  ASSERT_TRUE(ChordalInitialize(&s.graph, {}).ok());
  double chordal_error = 0.0, odometry_error = 0.0;
  for (size_t i = 0; i < s.graph.nodes.size(); ++i) {
    chordal_error = std::max(chordal_error, (s.graph.nodes[i].T_map_node.translation -
                                             s.truth.nodes[i].T_map_node.translation).norm());
    odometry_error = std::max(odometry_error, (odometry.nodes[i].T_map_node.translation -
                                               s.truth.nodes[i].T_map_node.translation).norm());
  }
  EXPECT_LT(chordal_error, 0.5);
  EXPECT_LT(chordal_error, odometry_error / 3);
}

TEST(Chordal, DisconnectedComponentsKeepTheirOwnGauge) {
  graph::SyntheticGraph first = Noiseless(SyntheticGraphOptions::Shape::kManhattan, 50);
  graph::SyntheticGraph second = Noiseless(SyntheticGraphOptions::Shape::kManhattan, 50);
  // Shift the second copy's ids and put its gauge node somewhere else.
  graph::PoseGraph g = first.graph;
  const Pose3 offset = PoseFromPlanar(100.0, 50.0, 1.0);
  std::vector<Pose3> truth;
  for (const auto& n : first.truth.nodes) truth.push_back(n.T_map_node);
  for (size_t i = 0; i < second.graph.nodes.size(); ++i) {
    graph::Node n = second.graph.nodes[i];
    n.id += 1000;
    n.T_map_node = i == 0 ? offset : PoseFromPlanar(0, 0, 0);
    g.AddNode(n);
    truth.push_back(offset * second.truth.nodes[i].T_map_node);
  }
  for (graph::Edge e : second.graph.edges) {
    e.id += 1000;
    e.from_id += 1000;
    e.to_id += 1000;
    g.edges.push_back(e);
  }
  ASSERT_TRUE(ChordalInitialize(&g, {}).ok());
  for (size_t i = 0; i < g.nodes.size(); ++i) {
    EXPECT_POSE_NEAR(g.nodes[i].T_map_node, truth[i], 1e-6, 1e-6) << "node " << g.nodes[i].id;
  }
}

TEST(Chordal, PriorTiesTheComponentToTheMapFrame) {
  graph::SyntheticGraph s = Noiseless(SyntheticGraphOptions::Shape::kSphere, 100);
  const Pose3 anchor{Eigen::Quaterniond(Eigen::AngleAxisd(0.3, Eigen::Vector3d::UnitY())),
                     Eigen::Vector3d(5, 6, 7)};
  graph::Edge prior;
  prior.id = 99999;
  prior.kind = graph::EdgeKind::kPrior;
  prior.from_id = prior.to_id = 10;
  prior.T_from_to = anchor * s.truth.nodes[10].T_map_node;
  // As certain as the other measurements: the relaxation weighs terms against each other.
  prior.information = s.graph.edges[0].information;
  s.graph.edges.push_back(prior);
  Scramble(&s.graph);
  ASSERT_TRUE(ChordalInitialize(&s.graph, {}).ok());
  for (size_t i = 0; i < s.graph.nodes.size(); ++i) {
    EXPECT_POSE_NEAR(s.graph.nodes[i].T_map_node, anchor * s.truth.nodes[i].T_map_node, 1e-6,
                     1e-6);
  }
}

}  // namespace
}  // namespace tether::solver
