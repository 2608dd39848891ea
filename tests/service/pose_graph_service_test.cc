// In-process service tests: a real gRPC server on a loopback port chosen at run time, the
// service under test, and the client library.

#include "server/service/pose_graph_service.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <grpcpp/grpcpp.h>

#include <set>
#include <thread>

#include "client/pose_graph_client.h"
#include "common/graph/g2o_io.h"
#include "common/graph/synthetic_graph.h"
#include "rpc/wire.h"
#include "tests/test_util.h"

namespace tether::service {
namespace {

using ::testing::HasSubstr;

// Two robots from one synthetic graph: the second's poses in an unknown frame, linked only by
// inter-robot edges (graph::SplitIntoTwoRobots), written through the API.
struct TwoRobotWrite {
  graph::SyntheticGraph s;
  std::vector<uint64_t> inter;
  Pose3 offset;
};

TwoRobotWrite MakeTwoRobotMap(size_t keep_links) {
  graph::SyntheticGraphOptions o;
  o.shape = graph::SyntheticGraphOptions::Shape::kSphere;
  o.nodes = 300;
  o.seed = 8;
  TwoRobotWrite w{graph::MakeSyntheticGraph(o), {}, {}};
  w.offset.translation = Eigen::Vector3d(-20.0, 15.0, 3.0);
  w.offset.rotation = Eigen::AngleAxisd(1.3, Eigen::Vector3d::UnitZ());
  w.inter = graph::SplitIntoTwoRobots(&w.s.graph, w.offset, "a", "b");
  w.inter.resize(std::min(w.inter.size(), keep_links));
  const std::set<uint64_t> keep(w.inter.begin(), w.inter.end());
  auto& edges = w.s.graph.edges;
  edges.erase(std::remove_if(edges.begin(), edges.end(),
                             [&](const graph::Edge& e) { return e.kind == graph::EdgeKind::kInterRobot && !keep.count(e.id); }),
              edges.end());
  return w;
}

class ServiceTest : public ::testing::Test {
 protected:
  void SetUp() override {
    auto manager = maps::MapManager::Open(dir_.path());
    ASSERT_TRUE(manager.ok());
    manager_ = std::move(*manager);
    ServiceOptions options;
    options.max_import_bytes = 1 << 20;
    service_ = std::make_unique<PoseGraphService>(manager_.get(), options);
    grpc::ServerBuilder builder;
    int port = 0;
    builder.AddListeningPort("127.0.0.1:0", grpc::InsecureServerCredentials(), &port);
    builder.RegisterService(service_.get());
    server_ = builder.BuildAndStart();
    ASSERT_NE(port, 0);
    auto c = client::PoseGraphClient::Connect("127.0.0.1:" + std::to_string(port));
    ASSERT_TRUE(c.ok()) << c.status();
    client_ = std::move(*c);
  }
  void TearDown() override {
    server_->Shutdown();
    manager_->Shutdown();
  }

  grpc::Status CreateMap(const std::string& name) {
    grpc::ClientContext ctx;
    v1::CreateMapRequest req;
    v1::CreateMapResponse resp;
    req.set_name(name);
    return client_->stub().CreateMap(&ctx, req, &resp);
  }
  grpc::Status AddTrajectory(const std::string& map, const std::string& name, bool planar) {
    grpc::ClientContext ctx;
    v1::AddTrajectoryRequest req;
    v1::AddTrajectoryResponse resp;
    req.set_map(map);
    req.set_name(name);
    req.set_planar(planar);
    return client_->stub().AddTrajectory(&ctx, req, &resp);
  }
  grpc::Status AddNodes(const v1::AddNodesRequest& req, v1::AddNodesResponse* resp = nullptr) {
    grpc::ClientContext ctx;
    v1::AddNodesResponse local;
    return client_->stub().AddNodes(&ctx, req, resp ? resp : &local);
  }
  grpc::Status AddEdges(const v1::AddEdgesRequest& req) {
    grpc::ClientContext ctx;
    v1::AddEdgesResponse resp;
    return client_->stub().AddEdges(&ctx, req, &resp);
  }
  grpc::Status Optimize(const std::string& map, v1::OptimizeResponse* resp) {
    grpc::ClientContext ctx;
    v1::OptimizeRequest req;
    req.set_map(map);
    return client_->stub().Optimize(&ctx, req, resp);
  }

  static v1::Node MakeNode(uint64_t id, double x) {
    v1::Node n;
    n.set_id(id);
    n.set_trajectory("robot");
    n.mutable_t_map_node()->set_x(x);
    n.mutable_t_map_node()->set_qw(1.0);
    return n;
  }
  static v1::Edge MakeEdge(uint64_t id, uint64_t from, uint64_t to) {
    v1::Edge e;
    e.set_id(id);
    e.set_from_id(from);
    e.set_to_id(to);
    e.set_kind(v1::EDGE_KIND_ODOMETRY);
    e.mutable_t_from_to()->set_x(1.0);
    e.mutable_t_from_to()->set_qw(1.0);
    for (int r = 0; r < 6; ++r)
      for (int c = 0; c < 6; ++c) e.mutable_information()->add_values(r == c ? 100.0 : 0.0);
    return e;
  }

  static v1::Edge ToProtoEdge(const graph::Edge& e) {
    v1::Edge p;
    wire::ToProto(e, &p);
    return p;
  }

  // A graph's trajectories, nodes and edges, written through the API.
  void WriteGraph(const graph::PoseGraph& g, const std::string& map) {
    std::set<std::string> trajectories;
    for (const graph::Node& n : g.nodes) trajectories.insert(n.trajectory);
    for (const std::string& t : trajectories) ASSERT_TRUE(AddTrajectory(map, t, false).ok());
    v1::AddNodesRequest nodes;
    nodes.set_map(map);
    for (const graph::Node& n : g.nodes) {
      v1::Node* p = nodes.add_nodes();
      p->set_id(n.id);
      p->set_trajectory(n.trajectory);
      wire::ToProto(n.T_map_node, p->mutable_t_map_node());
    }
    ASSERT_TRUE(AddNodes(nodes).ok());
    v1::AddEdgesRequest edges;
    edges.set_map(map);
    for (const graph::Edge& e : g.edges) *edges.add_edges() = ToProtoEdge(e);
    ASSERT_TRUE(AddEdges(edges).ok());
  }

  testing::TempDir dir_;
  std::unique_ptr<maps::MapManager> manager_;
  std::unique_ptr<PoseGraphService> service_;
  std::unique_ptr<grpc::Server> server_;
  std::unique_ptr<client::PoseGraphClient> client_;
};

TEST_F(ServiceTest, WritesOptimiseAndReadBack) {
  ASSERT_TRUE(CreateMap("m").ok());
  ASSERT_TRUE(AddTrajectory("m", "robot", false).ok());
  v1::AddNodesRequest nodes;
  nodes.set_map("m");
  for (int i = 0; i < 4; ++i) *nodes.add_nodes() = MakeNode(i, 0.9 * i);
  v1::AddNodesResponse added;
  ASSERT_TRUE(AddNodes(nodes, &added).ok());
  EXPECT_EQ(added.added(), 4u);
  ASSERT_TRUE(AddNodes(nodes, &added).ok()) << "a retry succeeds";
  EXPECT_EQ(added.already_present(), 4u);
  v1::AddEdgesRequest edges;
  edges.set_map("m");
  for (int i = 0; i < 3; ++i) *edges.add_edges() = MakeEdge(i, i, i + 1);
  ASSERT_TRUE(AddEdges(edges).ok());

  v1::OptimizeResponse optimized;
  ASSERT_TRUE(Optimize("m", &optimized).ok());
  EXPECT_TRUE(optimized.summary().converged());
  EXPECT_NEAR(optimized.summary().final_chi2(), 0.0, 1e-12);
  EXPECT_EQ(optimized.summary().initialization(), v1::INITIALIZATION_CHORDAL);

  uint64_t revision = 0;
  auto poses = client_->AllPoses("m", "", &revision, /*page_size=*/3);
  ASSERT_TRUE(poses.ok()) << poses.status();
  ASSERT_EQ(poses->size(), 4u);
  EXPECT_EQ(revision, optimized.summary().revision());
  for (int i = 0; i < 4; ++i) {
    EXPECT_EQ((*poses)[i].id(), static_cast<uint64_t>(i));
    EXPECT_NEAR((*poses)[i].t_map_node().x(), 1.0 * i, 1e-9);
    EXPECT_TRUE((*poses)[i].optimized());
  }
}

TEST_F(ServiceTest, BadInputGetsTheRightStatusAndAReason) {
  ASSERT_TRUE(CreateMap("m").ok());
  ASSERT_TRUE(AddTrajectory("m", "robot", false).ok());
  EXPECT_EQ(CreateMap("bad name!").error_code(), grpc::StatusCode::INVALID_ARGUMENT);

  v1::AddNodesRequest nodes;
  nodes.set_map("m");
  *nodes.add_nodes() = MakeNode(1, std::nan(""));
  grpc::Status s = AddNodes(nodes);
  EXPECT_EQ(s.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_THAT(s.error_message(), HasSubstr("not finite"));

  nodes.clear_nodes();
  *nodes.add_nodes() = MakeNode(1, 0.0);
  nodes.mutable_nodes(0)->mutable_t_map_node()->set_qw(0.5);
  s = AddNodes(nodes);
  EXPECT_EQ(s.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_THAT(s.error_message(), HasSubstr("quaternion norm"));

  nodes.clear_nodes();
  *nodes.add_nodes() = MakeNode(1, 0.0);
  *nodes.add_nodes() = MakeNode(2, 1.0);
  ASSERT_TRUE(AddNodes(nodes).ok());
  nodes.mutable_nodes(1)->mutable_t_map_node()->set_x(2.0);
  EXPECT_EQ(AddNodes(nodes).error_code(), grpc::StatusCode::ALREADY_EXISTS);

  v1::AddEdgesRequest edges;
  edges.set_map("m");
  *edges.add_edges() = MakeEdge(1, 1, 2);
  edges.mutable_edges(0)->mutable_information()->add_values(1.0);
  s = AddEdges(edges);
  EXPECT_EQ(s.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_THAT(s.error_message(), HasSubstr("36 values"));

  edges.clear_edges();
  *edges.add_edges() = MakeEdge(1, 1, 2);
  edges.mutable_edges(0)->set_kind(v1::EDGE_KIND_UNSPECIFIED);
  EXPECT_EQ(AddEdges(edges).error_code(), grpc::StatusCode::INVALID_ARGUMENT);

  edges.clear_edges();
  *edges.add_edges() = MakeEdge(1, 1, 42);
  s = AddEdges(edges);
  EXPECT_EQ(s.error_code(), grpc::StatusCode::FAILED_PRECONDITION);
  EXPECT_THAT(s.error_message(), HasSubstr("node 42 does not exist"));

  edges.clear_edges();
  *edges.add_edges() = MakeEdge(1, 1, 1);
  EXPECT_EQ(AddEdges(edges).error_code(), grpc::StatusCode::INVALID_ARGUMENT);

  ASSERT_TRUE(CreateMap("empty").ok());
  v1::OptimizeResponse optimized;
  EXPECT_EQ(Optimize("empty", &optimized).error_code(), grpc::StatusCode::FAILED_PRECONDITION);
  EXPECT_EQ(Optimize("nowhere", &optimized).error_code(), grpc::StatusCode::NOT_FOUND);

  grpc::ClientContext ctx;
  v1::GetPosesRequest bad_page;
  bad_page.set_map("m");
  bad_page.set_page_token("zz");
  v1::GetPosesResponse page;
  EXPECT_EQ(client_->stub().GetPoses(&ctx, bad_page, &page).error_code(),
            grpc::StatusCode::INVALID_ARGUMENT);

  auto info = [&] {
    grpc::ClientContext c;
    v1::GetMapRequest req;
    req.set_name("m");
    v1::MapInfo m;
    EXPECT_TRUE(client_->stub().GetMap(&c, req, &m).ok());
    return m;
  }();
  EXPECT_EQ(info.node_count(), 2u);
  EXPECT_EQ(info.edge_count(), 0u) << "no rejected edge was stored";
}

TEST_F(ServiceTest, ImportStreamsChunksAndExportRoundTrips) {
  graph::SyntheticGraphOptions o;
  o.shape = graph::SyntheticGraphOptions::Shape::kManhattan;
  o.nodes = 300;
  const std::string text = graph::WriteG2o(graph::MakeSyntheticGraph(o).graph);
  v1::ImportOptions options;
  options.set_map("imp");
  options.set_create_map(true);
  options.set_trajectory("walk");
  auto imported = client_->ImportG2o(options, text, /*chunk_bytes=*/997);
  ASSERT_TRUE(imported.ok()) << imported.status();
  EXPECT_EQ(imported->nodes_added(), 300u);

  v1::OptimizeResponse optimized;
  ASSERT_TRUE(Optimize("imp", &optimized).ok());
  v1::ExportGraphRequest request;
  request.set_map("imp");
  request.set_format(v1::EXPORT_FORMAT_G2O);
  uint64_t revision = 0;
  auto exported = client_->Export(request, &revision);
  ASSERT_TRUE(exported.ok()) << exported.status();
  EXPECT_EQ(revision, optimized.summary().revision());
  auto parsed = graph::ReadG2o(*exported, "export");
  ASSERT_TRUE(parsed.ok()) << parsed.status();
  EXPECT_EQ(parsed->graph.nodes.size(), 300u);
  EXPECT_EQ(parsed->graph.edges.size(), static_cast<size_t>(imported->edges()));

  request.set_format(v1::EXPORT_FORMAT_KITTI);
  auto kitti = client_->Export(request);
  ASSERT_TRUE(kitti.ok());
  EXPECT_EQ(std::count(kitti->begin(), kitti->end(), '\n'), 300);
  request.set_format(v1::EXPORT_FORMAT_UNSPECIFIED);
  EXPECT_EQ(client_->Export(request).status().code(), absl::StatusCode::kInvalidArgument);
}

TEST_F(ServiceTest, RobustOptimizeRejectsFalseLoopClosuresAndKeepsTheVerdict) {
  graph::SyntheticGraphOptions o;
  o.shape = graph::SyntheticGraphOptions::Shape::kManhattan;
  o.nodes = 400;
  graph::PoseGraph corrupted = graph::MakeSyntheticGraph(o).graph;
  const size_t real_edges = corrupted.edges.size();
  const auto false_ids = graph::AddFalseLoopClosures(&corrupted, real_edges / 5, 3, 1'000'000);
  v1::ImportOptions options;
  options.set_map("loops");
  options.set_create_map(true);
  // Imported edges get id = k for the k-th edge line: the false loops come last.
  ASSERT_TRUE(client_->ImportG2o(options, graph::WriteG2o(corrupted)).ok());

  grpc::ClientContext ctx;
  v1::OptimizeRequest req;
  req.set_map("loops");
  req.set_robust(v1::ROBUST_MODE_GNC);
  v1::OptimizeResponse resp;
  ASSERT_TRUE(client_->stub().Optimize(&ctx, req, &resp).ok());
  const auto& rejected = resp.summary().rejected_edge_ids();
  EXPECT_EQ(resp.summary().robust(), v1::ROBUST_MODE_GNC);
  size_t false_rejected = 0;
  for (uint64_t id : rejected) false_rejected += id >= real_edges ? 1 : 0;
  EXPECT_EQ(false_rejected, false_ids.size());
  EXPECT_LE(static_cast<size_t>(rejected.size()) - false_rejected, false_ids.size() / 10);

  grpc::ClientContext get_ctx;
  v1::GetMapRequest get;
  get.set_name("loops");
  v1::MapInfo info;
  ASSERT_TRUE(client_->stub().GetMap(&get_ctx, get, &info).ok());
  EXPECT_EQ(info.last_optimization().rejected_edge_ids_size(), rejected.size());

  grpc::ClientContext bad_ctx;
  req.set_robust(static_cast<v1::RobustMode>(42));
  const grpc::Status bad = client_->stub().Optimize(&bad_ctx, req, &resp);
  EXPECT_EQ(bad.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_THAT(bad.error_message(), HasSubstr("robust mode"));
}

TEST_F(ServiceTest, RobotsInUnknownFramesMergeOnConsistentLinksAndReportTheirAnchors) {
  const TwoRobotWrite w = MakeTwoRobotMap(1000);
  ASSERT_GE(w.inter.size(), 5u);
  ASSERT_TRUE(CreateMap("fleet").ok());
  ASSERT_NO_FATAL_FAILURE(WriteGraph(w.s.graph, "fleet"));
  v1::OptimizeResponse resp;
  ASSERT_TRUE(Optimize("fleet", &resp).ok());
  ASSERT_EQ(resp.summary().merges_size(), 1);
  const v1::Merge& merge = resp.summary().merges(0);
  EXPECT_TRUE(merge.merged()) << merge.reason();
  EXPECT_EQ(merge.consistent(), w.inter.size());
  EXPECT_THAT(std::vector<std::string>(merge.trajectories_a().begin(), merge.trajectories_a().end()),
              ::testing::ElementsAre("a"));
  EXPECT_EQ(resp.summary().held_edge_ids_size(), 0);
  EXPECT_EQ(resp.summary().components(), 1u);

  uint64_t revision = 0;
  auto poses = client_->AllPoses("fleet", "", &revision);
  ASSERT_TRUE(poses.ok()) << poses.status();
  double worst = 0;
  for (const v1::PoseEntry& p : *poses) {
    const graph::Node* truth = w.s.truth.FindNode(p.id());
    worst = std::max(worst, (Eigen::Vector3d(p.t_map_node().x(), p.t_map_node().y(), p.t_map_node().z()) -
                             truth->T_map_node.translation).norm());
  }
  EXPECT_LT(worst, 1.0);  // robot b in robot a's frame
  grpc::ClientContext ctx;
  v1::GetPosesRequest req;
  req.set_map("fleet");
  req.set_trajectory("b");
  req.set_page_size(1);
  v1::GetPosesResponse page;
  ASSERT_TRUE(client_->stub().GetPoses(&ctx, req, &page).ok());
  ASSERT_EQ(page.anchors_size(), 1);
  EXPECT_EQ(page.anchors(0).trajectory(), "b");
  EXPECT_THAT(std::vector<std::string>(page.anchors(0).linked().begin(), page.anchors(0).linked().end()),
              ::testing::ElementsAre("a", "b"));
  // b's odometry frame in the map: the frame its poses were written in, undone.
  auto anchor = wire::FromProto(page.anchors(0).t_map_odom(), "anchor");
  ASSERT_TRUE(anchor.ok());
  const graph::Node* first_b = nullptr;
  for (const graph::Node& n : w.s.graph.nodes) {
    if (n.trajectory == "b" && (!first_b || n.id < first_b->id)) first_b = &n;
  }
  const Pose3 expected = w.s.truth.FindNode(first_b->id)->T_map_node * first_b->T_map_node.Inverse();
  EXPECT_POSE_NEAR(*anchor, expected, 0.5, 2.0);
}

TEST_F(ServiceTest, TooFewInterRobotLinksDoNotMergeUntilTheClientAllowsIt) {
  const TwoRobotWrite w = MakeTwoRobotMap(2);
  ASSERT_TRUE(CreateMap("pair").ok());
  ASSERT_NO_FATAL_FAILURE(WriteGraph(w.s.graph, "pair"));
  v1::OptimizeResponse resp;
  ASSERT_TRUE(Optimize("pair", &resp).ok());
  ASSERT_EQ(resp.summary().merges_size(), 1);
  EXPECT_FALSE(resp.summary().merges(0).merged());
  EXPECT_THAT(resp.summary().merges(0).reason(), HasSubstr("2 mutually consistent inter-robot edges of 3 needed"));
  EXPECT_THAT(std::vector<uint64_t>(resp.summary().held_edge_ids().begin(), resp.summary().held_edge_ids().end()),
              ::testing::ElementsAreArray(w.inter));
  EXPECT_EQ(resp.summary().components(), 2u);
  grpc::ClientContext get_ctx;
  v1::GetMapRequest get;
  get.set_name("pair");
  v1::MapInfo info;
  ASSERT_TRUE(client_->stub().GetMap(&get_ctx, get, &info).ok());
  EXPECT_EQ(info.last_optimization().merges_size(), 1);
  grpc::ClientContext ctx;
  v1::GetPosesRequest poses_req;
  poses_req.set_map("pair");
  v1::GetPosesResponse page;
  ASSERT_TRUE(client_->stub().GetPoses(&ctx, poses_req, &page).ok());
  ASSERT_EQ(page.anchors_size(), 2);
  EXPECT_EQ(page.anchors(1).linked_size(), 1);  // b alone

  grpc::ClientContext allow_ctx;
  v1::OptimizeRequest allow;
  allow.set_map("pair");
  allow.set_min_inter_robot_links(2);
  ASSERT_TRUE(client_->stub().Optimize(&allow_ctx, allow, &resp).ok());
  EXPECT_TRUE(resp.summary().merges(0).merged()) << resp.summary().merges(0).reason();
  EXPECT_EQ(resp.summary().components(), 1u);
}

TEST_F(ServiceTest, MergeMapsMovesASessionIntoAnotherOnlyOnConsistentLinks) {
  const TwoRobotWrite w = MakeTwoRobotMap(1000);
  // Robot a's session in map "north", robot b's in map "south"; the links are the inter-robot
  // edges, sent with the merge.
  TwoRobotWrite a = w, b = w;
  const auto keep = [](TwoRobotWrite* x, const std::string& robot) {
    auto& g = x->s.graph;
    std::vector<graph::Node> nodes;
    for (const graph::Node& n : g.nodes)
      if (n.trajectory == robot) nodes.push_back(n);
    graph::PoseGraph kept;
    for (graph::Node& n : nodes) kept.AddNode(n);
    for (const graph::Edge& e : g.edges)
      if (e.kind != graph::EdgeKind::kInterRobot && kept.FindNode(e.from_id) && kept.FindNode(e.to_id)) kept.edges.push_back(e);
    g = std::move(kept);
  };
  keep(&a, "a");
  keep(&b, "b");
  ASSERT_TRUE(CreateMap("north").ok());
  ASSERT_NO_FATAL_FAILURE(WriteGraph(a.s.graph, "north"));
  ASSERT_TRUE(CreateMap("south").ok());
  ASSERT_NO_FATAL_FAILURE(WriteGraph(b.s.graph, "south"));
  v1::MergeMapsRequest request;
  request.set_target("north");
  request.set_source("south");
  for (const graph::Edge& e : w.s.graph.edges) {
    if (e.kind == graph::EdgeKind::kInterRobot && request.links_size() < 2) *request.add_links() = ToProtoEdge(e);
  }
  // Two links are not enough: refused with the reason, both maps as they were.
  {
    grpc::ClientContext ctx;
    v1::MergeMapsResponse response;
    const grpc::Status status = client_->stub().MergeMaps(&ctx, request, &response);
    EXPECT_EQ(status.error_code(), grpc::StatusCode::FAILED_PRECONDITION);
    EXPECT_THAT(status.error_message(), HasSubstr("2 mutually consistent inter-robot edges of 3 needed"));
    grpc::ClientContext get_ctx;
    v1::GetMapRequest get;
    get.set_name("south");
    v1::MapInfo info;
    EXPECT_TRUE(client_->stub().GetMap(&get_ctx, get, &info).ok());
  }
  request.clear_links();
  for (const graph::Edge& e : w.s.graph.edges) {
    if (e.kind == graph::EdgeKind::kInterRobot) *request.add_links() = ToProtoEdge(e);
  }
  {
    grpc::ClientContext ctx;
    v1::MergeMapsResponse response;
    const grpc::Status status = client_->stub().MergeMaps(&ctx, request, &response);
    ASSERT_TRUE(status.ok()) << status.error_message();
    EXPECT_THAT(response.reason(), HasSubstr("mutually consistent"));
  }
  grpc::ClientContext get_ctx;
  v1::GetMapRequest get;
  get.set_name("south");
  v1::MapInfo info;
  EXPECT_EQ(client_->stub().GetMap(&get_ctx, get, &info).error_code(), grpc::StatusCode::NOT_FOUND);
  v1::OptimizeResponse resp;
  ASSERT_TRUE(Optimize("north", &resp).ok());
  EXPECT_EQ(resp.summary().components(), 1u);
  auto poses = client_->AllPoses("north");
  ASSERT_TRUE(poses.ok());
  EXPECT_EQ(poses->size(), w.s.graph.nodes.size());
  double worst = 0;
  for (const v1::PoseEntry& p : *poses) {
    worst = std::max(worst, (Eigen::Vector3d(p.t_map_node().x(), p.t_map_node().y(), p.t_map_node().z()) -
                             w.s.truth.FindNode(p.id())->T_map_node.translation).norm());
  }
  EXPECT_LT(worst, 1.0);
}

TEST_F(ServiceTest, RetriedDeleteSucceedsWithAllowMissing) {
  ASSERT_TRUE(CreateMap("gone").ok());
  v1::DeleteMapRequest req;
  v1::DeleteMapResponse resp;
  req.set_name("gone");
  {
    grpc::ClientContext ctx;
    ASSERT_TRUE(client_->stub().DeleteMap(&ctx, req, &resp).ok());
  }
  {
    grpc::ClientContext ctx;
    EXPECT_EQ(client_->stub().DeleteMap(&ctx, req, &resp).error_code(),
              grpc::StatusCode::NOT_FOUND);
  }
  req.set_allow_missing(true);
  grpc::ClientContext ctx;
  EXPECT_TRUE(client_->stub().DeleteMap(&ctx, req, &resp).ok());
}

TEST_F(ServiceTest, ImportErrorsNameTheLineAndLimitsHold) {
  v1::ImportOptions options;
  options.set_map("imp");
  options.set_create_map(true);
  auto bad = client_->ImportG2o(options, "VERTEX_SE2 0 0 0 0\nEDGE_SE2 0 1 1 0\n");
  ASSERT_FALSE(bad.ok());
  EXPECT_EQ(bad.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(std::string(bad.status().message()), HasSubstr("import:2:"));

  const std::string huge((1 << 20) + 10, '#');
  auto too_big = client_->ImportG2o(options, huge, 1 << 16);
  EXPECT_EQ(too_big.status().code(), absl::StatusCode::kResourceExhausted);

  grpc::ClientContext ctx;
  v1::ImportGraphResponse resp;
  auto writer = client_->stub().ImportGraph(&ctx, &resp);
  v1::ImportGraphRequest chunk_first;
  chunk_first.set_chunk("VERTEX_SE2 0 0 0 0\n");
  writer->Write(chunk_first);
  writer->WritesDone();
  EXPECT_EQ(writer->Finish().error_code(), grpc::StatusCode::INVALID_ARGUMENT);
}


TEST(ServiceLimits, OversizedWritesAndCallersOverTheirRateAreRefusedWithAReason) {
  testing::TempDir dir;
  auto manager = maps::MapManager::Open(dir.path());
  ASSERT_TRUE(manager.ok());
  ServiceOptions options;
  options.max_items_per_write = 10;
  // 2 calls per second after a burst of 5, per client.
  const wire::Authorizer gate(std::nullopt, std::make_shared<wire::RateLimiter>(2.0, 5.0));
  PoseGraphService service(manager->get(), options, &gate);
  grpc::ServerBuilder builder;
  int port = 0;
  builder.AddListeningPort("127.0.0.1:0", grpc::InsecureServerCredentials(), &port);
  builder.RegisterService(&service);
  auto server = builder.BuildAndStart();
  ASSERT_NE(port, 0);
  auto client = client::PoseGraphClient::Connect("127.0.0.1:" + std::to_string(port));
  ASSERT_TRUE(client.ok());

  {  // 11 edges in one write: refused whole, nothing written.
    grpc::ClientContext ctx;
    v1::AddEdgesRequest request;
    request.set_map("m");
    for (int i = 0; i < 11; ++i) request.add_edges();
    v1::AddEdgesResponse response;
    const grpc::Status st = (*client)->stub().AddEdges(&ctx, request, &response);
    EXPECT_EQ(st.error_code(), grpc::StatusCode::RESOURCE_EXHAUSTED);
    EXPECT_THAT(st.error_message(), HasSubstr("at most 10 at a time: split it"));
  }
  // The burst is spent (one call above); three more pass, then the rate holds them back.
  int admitted = 0;
  grpc::Status refused;
  std::string retry_after;
  for (int i = 0; i < 10 && refused.ok(); ++i) {
    grpc::ClientContext ctx;
    v1::ListMapsResponse response;
    const grpc::Status st = (*client)->stub().ListMaps(&ctx, {}, &response);
    if (st.ok()) {
      ++admitted;
    } else {
      refused = st;
      auto it = ctx.GetServerTrailingMetadata().find("retry-after-ms");
      if (it != ctx.GetServerTrailingMetadata().end()) retry_after = std::string(it->second.data(), it->second.size());
    }
  }
  EXPECT_GE(admitted, 4);
  EXPECT_LE(admitted, 5);
  EXPECT_EQ(refused.error_code(), grpc::StatusCode::RESOURCE_EXHAUSTED);
  EXPECT_THAT(refused.error_message(), HasSubstr("rate limit: retry after"));
  ASSERT_FALSE(retry_after.empty());
  EXPECT_GT(std::stoi(retry_after), 0);
  EXPECT_LE(std::stoi(retry_after), 500);
  // After the hinted wait the call goes through.
  std::this_thread::sleep_for(std::chrono::milliseconds(std::stoi(retry_after) + 20));
  grpc::ClientContext ctx;
  v1::ListMapsResponse response;
  EXPECT_TRUE((*client)->stub().ListMaps(&ctx, {}, &response).ok());
  server->Shutdown();
  (*manager)->Shutdown();
}

}  // namespace
}  // namespace tether::service
