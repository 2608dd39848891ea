#include "server/store/sqlite_store.h"

#include <gtest/gtest.h>

#include "tests/test_util.h"

namespace tether::store {
namespace {

graph::Node MakeNode(uint64_t id, const std::string& trajectory) {
  graph::Node n;
  n.id = id;
  n.trajectory = trajectory;
  n.stamp_ns = static_cast<int64_t>(id) * 1000 + 7;
  n.T_map_node = Pose3{Eigen::Quaterniond(0.5, 0.5, -0.5, 0.5), Eigen::Vector3d(id, -1.25, 3.5)};
  return n;
}

graph::Edge MakeEdge(uint64_t id, uint64_t from, uint64_t to) {
  graph::Edge e;
  e.id = id;
  e.from_id = from;
  e.to_id = to;
  e.kind = graph::EdgeKind::kLoop;
  e.T_from_to = Pose3{Eigen::Quaterniond(0.9, 0.1, 0.1, 0.1).normalized(),
                      Eigen::Vector3d(0.1, 0.2, 1.0 / 3.0)};
  e.information = Eigen::MatrixXd::Identity(6, 6) * 3.0;
  e.information(0, 1) = e.information(1, 0) = 0.123456789;
  return e;
}

TEST(SqliteStore, EverythingRoundTripsExactlyAcrossReopen) {
  testing::TempDir dir;
  const uint64_t big_id = 0xFFFFFFFFFFFFFFF0ull;  // above INT64_MAX: stored bit for bit
  {
    auto store = SqliteStore::Open(dir.path());
    ASSERT_TRUE(store.ok()) << store.status();
    ASSERT_TRUE((*store)->CreateMap("m").ok());
    MapWrite write;
    write.new_revision = 2;
    write.new_trajectories = {{"robot", false}};
    write.new_nodes = {MakeNode(1, "robot"), MakeNode(big_id, "robot")};
    write.new_edges = {MakeEdge(5, 1, big_id)};
    ASSERT_TRUE((*store)->Apply("m", write).ok());
    OptimizationRecord record;
    record.revision = 2;
    record.final_chi2 = 1.5;
    record.termination = "CONVERGENCE";
    record.converged = true;
    ASSERT_TRUE((*store)->SaveOptimization("m", record, {{1, MakeNode(9, "x").T_map_node}}).ok());
  }
  auto store = SqliteStore::Open(dir.path());
  ASSERT_TRUE(store.ok());
  auto maps = (*store)->LoadAll();
  ASSERT_TRUE(maps.ok()) << maps.status();
  ASSERT_EQ(maps->size(), 1u);
  const MapRecord& m = maps->front();
  EXPECT_EQ(m.revision, 2u);
  EXPECT_EQ(m.trajectories.at("robot"), false);
  ASSERT_EQ(m.graph.nodes.size(), 2u);
  EXPECT_TRUE(graph::SameContent(*m.graph.FindNode(1), MakeNode(1, "robot")));
  EXPECT_TRUE(graph::SameContent(*m.graph.FindNode(big_id), MakeNode(big_id, "robot")));
  ASSERT_EQ(m.graph.edges.size(), 1u);
  EXPECT_TRUE(graph::SameContent(m.graph.edges[0], MakeEdge(5, 1, big_id)));
  EXPECT_EQ(m.last_optimization.revision, 2u);
  EXPECT_EQ(m.last_optimization.termination, "CONVERGENCE");
  EXPECT_TRUE(m.optimized.at(1) == MakeNode(9, "x").T_map_node);
}

TEST(SqliteStore, FailedTransactionChangesNothing) {
  testing::TempDir dir;
  auto store = SqliteStore::Open(dir.path());
  ASSERT_TRUE(store.ok());
  ASSERT_TRUE((*store)->CreateMap("m").ok());
  MapWrite first;
  first.new_revision = 2;
  first.new_trajectories = {{"t", true}};
  first.new_nodes = {MakeNode(1, "t")};
  ASSERT_TRUE((*store)->Apply("m", first).ok());
  MapWrite clash;  // a second node plus a duplicate primary key: the whole write must roll back
  clash.new_revision = 3;
  clash.new_nodes = {MakeNode(2, "t"), MakeNode(1, "t")};
  EXPECT_FALSE((*store)->Apply("m", clash).ok());
  auto maps = (*store)->LoadAll();
  ASSERT_TRUE(maps.ok());
  EXPECT_EQ(maps->front().revision, 2u);
  EXPECT_EQ(maps->front().graph.nodes.size(), 1u);
}

TEST(SqliteStore, DeleteRemovesEveryRow) {
  testing::TempDir dir;
  auto store = SqliteStore::Open(dir.path());
  ASSERT_TRUE(store.ok());
  ASSERT_TRUE((*store)->CreateMap("a").ok());
  ASSERT_TRUE((*store)->CreateMap("b").ok());
  MapWrite w;
  w.new_revision = 2;
  w.new_trajectories = {{"t", false}};
  w.new_nodes = {MakeNode(1, "t"), MakeNode(2, "t")};
  w.new_edges = {MakeEdge(1, 1, 2)};
  ASSERT_TRUE((*store)->Apply("a", w).ok());
  ASSERT_TRUE((*store)->Apply("b", w).ok());
  ASSERT_TRUE((*store)->DeleteMap("a").ok());
  auto maps = (*store)->LoadAll();
  ASSERT_TRUE(maps.ok());
  ASSERT_EQ(maps->size(), 1u);
  EXPECT_EQ(maps->front().name, "b");
  EXPECT_EQ(maps->front().graph.edges.size(), 1u);
}

TEST(SqliteStore, UnwritableDataDirIsAClearError) {
  auto store = SqliteStore::Open("/proc/tether-cannot-exist/data");
  ASSERT_FALSE(store.ok());
  EXPECT_EQ(store.status().code(), absl::StatusCode::kFailedPrecondition);
}

}  // namespace
}  // namespace tether::store
