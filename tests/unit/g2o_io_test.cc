#include "common/graph/g2o_io.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include "tests/test_util.h"

namespace tether::graph {
namespace {

using ::testing::HasSubstr;

constexpr const char* kIdentity3 =
    " 1 0 0 0 0 0 1 0 0 0 0 1 0 0 0 1 0 0 1 0 1";  // 21 upper-triangle values of I6

TEST(G2oRead, Se2WithVerticesAndEdges) {
  const std::string text =
      "VERTEX_SE2 0 0 0 0\n"
      "VERTEX_SE2 1 1.0 0.5 0.1\n"
      "EDGE_SE2 0 1 1.0 0.5 0.1 10 1 0 20 0 30\n";
  auto g = ReadG2o(text, "test");
  ASSERT_TRUE(g.ok()) << g.status();
  ASSERT_EQ(g->graph.nodes.size(), 2u);
  ASSERT_EQ(g->graph.edges.size(), 1u);
  EXPECT_TRUE(g->graph.nodes[1].planar);
  EXPECT_NEAR(PlanarFromPose(g->graph.nodes[1].T_map_node)[2], 0.1, 1e-12);
  const Edge& e = g->graph.edges[0];
  EXPECT_EQ(e.kind, EdgeKind::kOdometry);
  EXPECT_EQ(e.information(0, 1), 1.0);
  EXPECT_EQ(e.information(1, 0), 1.0);
  EXPECT_EQ(e.information(1, 1), 20.0);
  EXPECT_EQ(e.information(2, 2), 30.0);
  EXPECT_EQ(g->report.nodes_without_vertex, 0u);
}

TEST(G2oRead, EdgesOnlyBlankLinesCommentsAndDuplicates) {
  const std::string text =
      "# a comment\n"
      "EDGE_SE2 0 1 1 0 0 1 0 0 1 0 1\n"
      "\n"
      "EDGE_SE2 1 2 1 0 0 1 0 0 1 0 1\r\n"
      "EDGE_SE2 2 0 -2 0 0 1 0 0 1 0 1\n"
      "EDGE_SE2 2 0 -2 0 0 1 0 0 1 0 1\n"
      "\n";
  auto g = ReadG2o(text, "test");
  ASSERT_TRUE(g.ok()) << g.status();
  EXPECT_EQ(g->graph.nodes.size(), 3u);
  EXPECT_EQ(g->graph.edges.size(), 4u) << "a duplicated edge is a second measurement";
  EXPECT_EQ(g->report.duplicate_edges, 1u);
  EXPECT_EQ(g->report.nodes_without_vertex, 3u);
  EXPECT_EQ(g->graph.edges[2].kind, EdgeKind::kLoop);
}

TEST(G2oRead, EdgesToTheNextTwoNodesInIdOrderAreOdometryTheRestLoops) {
  // Ids step by ten, as Tether's own exports do: kinds follow the order of the ids, not their
  // values. A frontend registering against the keyframe before the previous one writes 0 -> 20.
  const std::string text =
      "EDGE_SE2 0 10 1 0 0 1 0 0 1 0 1\n"
      "EDGE_SE2 10 20 1 0 0 1 0 0 1 0 1\n"
      "EDGE_SE2 0 20 2 0 0 1 0 0 1 0 1\n"
      "EDGE_SE2 20 30 1 0 0 1 0 0 1 0 1\n"
      "EDGE_SE2 0 30 3 0 0 1 0 0 1 0 1\n"
      "EDGE_SE2 20 0 -2 0 0 1 0 0 1 0 1\n"
      "EDGE_SE2 30 40 1 0 0 1 0 0 1 0 1\n"
      "EDGE_SE2 20 40 2 0 0 1 0 0 1 0 1\n";
  auto g = ReadG2o(text, "test");
  ASSERT_TRUE(g.ok()) << g.status();
  std::vector<EdgeKind> kinds;
  for (const Edge& e : g->graph.edges) kinds.push_back(e.kind);
  EXPECT_THAT(kinds, ::testing::ElementsAre(EdgeKind::kOdometry, EdgeKind::kOdometry,
                                            EdgeKind::kOdometry, EdgeKind::kOdometry,
                                            EdgeKind::kLoop, EdgeKind::kLoop,
                                            EdgeKind::kOdometry, EdgeKind::kOdometry));
}

TEST(G2oRead, Se3QuaternionIsXyzwAndNormalised) {
  const std::string text = std::string("VERTEX_SE3:QUAT 0 1 2 3 0 0 0 2\n") +
                           "VERTEX_SE3:QUAT 1 0 0 0 0 0 0.7071067811865476 0.7071067811865476\n" +
                           "EDGE_SE3:QUAT 0 1 1 0 0 0 0 0 1" + kIdentity3 + "\n";
  auto g = ReadG2o(text, "test");
  ASSERT_TRUE(g.ok()) << g.status();
  EXPECT_DOUBLE_EQ(g->graph.nodes[0].T_map_node.rotation.w(), 1.0);
  EXPECT_NEAR(g->graph.nodes[1].T_map_node.rotation.z(), std::sqrt(0.5), 1e-15);
  EXPECT_EQ(g->graph.nodes[0].T_map_node.translation, Eigen::Vector3d(1, 2, 3));
  EXPECT_FALSE(g->graph.edges[0].planar);
  EXPECT_TRUE(g->graph.edges[0].information.isIdentity());
}

struct MalformedCase {
  const char* text;
  const char* expected;
};

class G2oMalformed : public ::testing::TestWithParam<MalformedCase> {};

TEST_P(G2oMalformed, ErrorNamesSourceAndLine) {
  auto g = ReadG2o(GetParam().text, "bad.g2o");
  ASSERT_FALSE(g.ok());
  EXPECT_EQ(g.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(std::string(g.status().message()), HasSubstr(GetParam().expected));
}

INSTANTIATE_TEST_SUITE_P(
    Cases, G2oMalformed,
    ::testing::Values(
        MalformedCase{"VERTEX_SE2 0 0 0 0\nEDGE_SE2 0 1 1 0 0 1 0 0 1 0\n",
                      "bad.g2o:2: EDGE_SE2 needs 11 fields, found 10"},
        MalformedCase{"VERTEX_SE2 0 0 0 zero\n", "bad.g2o:1: field 4 'zero' is not a number"},
        MalformedCase{"VERTEX_SE2 0 0 0 0\nEDGE_SE3:QUAT 0 1 0 0 0 0 0 0 1 1 0 0 0 0 0 1 0 0 0 0"
                      " 1 0 0 0 1 0 0 1 0 1\n",
                      "bad.g2o:2: mixes SE2 and SE3"},
        MalformedCase{"VERTEX_XYZ 0 1 2 3\n", "bad.g2o:1: unsupported record 'VERTEX_XYZ'"},
        MalformedCase{"EDGE_SE2 3 3 1 0 0 1 0 0 1 0 1\n", "bad.g2o:1: self-edge on node 3"},
        MalformedCase{"VERTEX_SE2 -1 0 0 0\n", "bad.g2o:1: bad vertex id '-1'"},
        MalformedCase{"VERTEX_SE2 0 nan 0 0\n", "bad.g2o:1: field 2 is not finite"},
        MalformedCase{"VERTEX_SE2 0 0 0 0\nVERTEX_SE2 0 0 0 0\n", "bad.g2o:2: vertex 0 defined twice"},
        MalformedCase{"VERTEX_SE3:QUAT 0 0 0 0 0 0 0 0\n", "bad.g2o:1: quaternion has zero norm"},
        MalformedCase{"", "bad.g2o: no vertices or edges"},
        MalformedCase{"VERTEX_SE2 0 0 0 0\nFIX 7\n", "FIX names node 7"}));

TEST(G2oRead, NonPositiveDefiniteInformationRefusedOrRepaired) {
  // Information [[1, 2, 0], [2, 1, 0], [0, 0, 1]] has eigenvalues 3, 1, -1.
  const std::string text =
      "EDGE_SE2 0 1 1 0 0 1 2 0 1 0 1\n"
      "EDGE_SE2 1 2 1 0 0 1 0 0 1 0 1\n";
  auto refused = ReadG2o(text, "npd.g2o");
  ASSERT_FALSE(refused.ok());
  EXPECT_THAT(std::string(refused.status().message()),
              HasSubstr("1 of 2 information matrices are not positive definite"));
  EXPECT_THAT(std::string(refused.status().message()), HasSubstr("line 1: edge 0 -> 1"));

  G2oReadOptions repair;
  repair.information_policy = InformationPolicy::kRepair;
  auto repaired = ReadG2o(text, "npd.g2o", repair);
  ASSERT_TRUE(repaired.ok()) << repaired.status();
  EXPECT_EQ(repaired->report.repaired_information, 1u);
  EXPECT_TRUE(ValidateEdgeContent(repaired->graph.edges[0]).ok());
  EXPECT_TRUE(ValidateEdgeContent(repaired->graph.edges[1]).ok());
  // A zero information has nothing to repair from (found by tests/fuzz/g2o_reader_fuzz).
  auto zero = ReadG2o("EDGE_SE2 0 1 1 0 0 0 0 0 0 0 0\n", "zero.g2o", repair);
  ASSERT_FALSE(zero.ok());
  EXPECT_THAT(std::string(zero.status().message()), ::testing::HasSubstr("zero.g2o:1: edge 0 -> 1"));
  EXPECT_THAT(std::string(zero.status().message()), ::testing::HasSubstr("no positive eigenvalue"));
}

TEST(G2oWrite, RoundTripIsExact) {
  const std::string text = std::string("VERTEX_SE3:QUAT 0 0.1 0.2 0.3 0 0 0 1\n") +
                           "VERTEX_SE3:QUAT 5 1.123456789012345 -2 3 0.5 0.5 0.5 0.5\n" +
                           "EDGE_SE3:QUAT 0 5 1 0 0 0 0 0 1" + kIdentity3 + "\n";
  auto first = ReadG2o(text, "a");
  ASSERT_TRUE(first.ok());
  auto second = ReadG2o(WriteG2o(first->graph), "b");
  ASSERT_TRUE(second.ok()) << second.status();
  ASSERT_EQ(second->graph.nodes.size(), 2u);
  for (size_t i = 0; i < 2; ++i) {
    EXPECT_TRUE(SameContent(first->graph.nodes[i], second->graph.nodes[i]));
  }
  EXPECT_TRUE(SameContent(first->graph.edges[0], second->graph.edges[0]));
}

TEST(G2oRead, SharedBenchmarksHaveTheDocumentedCounts) {
  REQUIRE_SHARED_DATA(data);
  struct Expected {
    const char* file;
    size_t poses, edges, duplicates;
  };
  for (const Expected& e : {Expected{"kitti_00.g2o", 4541, 4677, 1},
                            Expected{"CSAIL.g2o", 1045, 1172, 1},
                            Expected{"manhattan.g2o", 3500, 5453, 0},
                            Expected{"torus3D.g2o", 5000, 9048, 0}}) {
    auto g = ReadG2oFile(data + "/posegraph/" + e.file);
    ASSERT_TRUE(g.ok()) << g.status();
    EXPECT_EQ(g->graph.nodes.size(), e.poses) << e.file;
    EXPECT_EQ(g->graph.edges.size(), e.edges) << e.file;
    EXPECT_EQ(g->report.duplicate_edges, e.duplicates) << e.file;
  }
}

TEST(G2oRead, CubicleNonPositiveDefiniteCountMatchesBaselines) {
  REQUIRE_SHARED_DATA(data);
  auto refused = ReadG2oFile(data + "/posegraph/cubicle.g2o");
  ASSERT_FALSE(refused.ok());
  EXPECT_THAT(std::string(refused.status().message()), HasSubstr("5021 of 16869"));
  G2oReadOptions repair;
  repair.information_policy = InformationPolicy::kRepair;
  auto repaired = ReadG2oFile(data + "/posegraph/cubicle.g2o", repair);
  ASSERT_TRUE(repaired.ok());
  EXPECT_EQ(repaired->report.repaired_information, 5021u);
}

TEST(TrajectoryWrite, TumAndKittiLines) {
  Node n;
  n.stamp_ns = 1'500'000'000;
  n.T_map_node = PoseFromPlanar(1.0, 2.0, M_PI / 2);
  const std::string tum = WriteTum({n});
  EXPECT_EQ(tum.substr(0, 16), "1.500000000 1 2 ");
  const std::string kitti = WriteKitti({n});
  double v[12];
  ASSERT_EQ(std::sscanf(kitti.c_str(), "%lf %lf %lf %lf %lf %lf %lf %lf %lf %lf %lf %lf", &v[0],
                        &v[1], &v[2], &v[3], &v[4], &v[5], &v[6], &v[7], &v[8], &v[9], &v[10],
                        &v[11]),
            12);
  EXPECT_NEAR(v[0], 0.0, 1e-12);   // r11
  EXPECT_NEAR(v[1], -1.0, 1e-12);  // r12
  EXPECT_NEAR(v[3], 1.0, 1e-12);   // tx
  EXPECT_NEAR(v[7], 2.0, 1e-12);   // ty
}

}  // namespace
}  // namespace tether::graph
