#include "common/eval/trajectory_metrics.h"

#include <gtest/gtest.h>

#include "common/graph/synthetic_graph.h"

namespace tether::graph {
namespace {

using eval::CompareToTruth;

TEST(TrajectoryError, RigidlyMovedCopyHasZeroError) {
  SyntheticGraphOptions o;
  o.nodes = 100;
  const SyntheticGraph s = MakeSyntheticGraph(o);
  PoseGraph moved = s.truth;
  const Pose3 motion{Eigen::Quaterniond(Eigen::AngleAxisd(1.0, Eigen::Vector3d(1, 1, 0).normalized())),
                     Eigen::Vector3d(10, -4, 2)};
  for (Node& n : moved.nodes) n.T_map_node = motion * n.T_map_node;
  auto error = CompareToTruth(moved, s.truth);
  ASSERT_TRUE(error.ok());
  EXPECT_EQ(error->matched, 100u);
  EXPECT_LT(error->max_translation_m, 1e-9);
  EXPECT_LT(error->max_rotation_deg, 1e-6);
}

TEST(TrajectoryError, KnownOffsetsGiveKnownFigures) {
  // Four nodes at the corners of a square; the estimate lifts them by +-d in z alternately, so
  // the best rigid alignment is the identity and every node is off by d.
  PoseGraph truth, estimate;
  const double d = 0.1;
  const double xy[4][2] = {{0, 0}, {10, 0}, {10, 10}, {0, 10}};
  for (uint64_t i = 0; i < 4; ++i) {
    Node n;
    n.id = i;
    n.T_map_node.translation = Eigen::Vector3d(xy[i][0], xy[i][1], 0);
    truth.AddNode(n);
    n.T_map_node.translation.z() = (i % 2 ? d : -d);
    estimate.AddNode(n);
  }
  Node extra;
  extra.id = 99;
  estimate.AddNode(extra);
  auto error = CompareToTruth(estimate, truth);
  ASSERT_TRUE(error.ok());
  EXPECT_EQ(error->unmatched, 1u);
  EXPECT_NEAR(error->rmse_translation_m, d, 1e-9);
  EXPECT_NEAR(error->max_translation_m, d, 1e-9);
  EXPECT_NEAR(error->max_rotation_deg, 0.0, 1e-9);
}

}  // namespace
}  // namespace tether::graph
