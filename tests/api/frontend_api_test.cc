// API tests of the frontend: the real tether-server, tether-frontend and tether binaries on
// loopback ports chosen at run time.

#include <gmock/gmock.h>
#include <gtest/gtest.h>
#include <zstd.h>

#include <cstring>
#include <algorithm>
#include <fstream>
#include <set>
#include <thread>

#include <nlohmann/json.hpp>

#include "client/pose_graph_client.h"
#include "common/graph/g2o_io.h"
#include "common/io/trajectory_io.h"
#include "frontend/loops/loop_closer.h"
#include "tests/api/process.h"
#include "tests/test_util.h"
#include "tether/v1/frontend.grpc.pb.h"

namespace tether {
namespace {

using ::testing::HasSubstr;
constexpr uint64_t kScanBits = (uint64_t{1} << 40) - 1;

std::string Listen(testing::ChildProcess& process) { return process.WaitForLine("listening on "); }

std::vector<std::string> ServerArgs(const std::string& listen, const std::string& data_dir) {
  return {TETHER_SERVER_BINARY, "--listen", listen, "--data-dir", data_dir};
}

std::vector<std::string> FrontendArgs(const std::string& backend, const std::string& data_dir) {
  return {TETHER_FRONTEND_BINARY, "--listen", "127.0.0.1:0", "--backend", backend,
          "--data-dir", data_dir};
}

std::string Cli(const std::string& args) { return std::string(TETHER_CLI_BINARY) + " " + args; }

nlohmann::json ReadJson(const std::string& path) {
  std::ifstream in(path);
  return nlohmann::json::parse(in);
}

size_t CountPoseLines(const std::string& path) {
  std::ifstream in(path);
  std::string line;
  size_t n = 0;
  while (std::getline(in, line)) n += (!line.empty() && line[0] != '#') ? 1 : 0;
  return n;
}

TEST(FrontendApi, AStreamedRunSurvivesABackendKilledMidRunAndEndsAccurate) {
  testing::TempDir dir;
  const std::string run = dir.path() + "/run";
  std::string output;
  ASSERT_EQ(testing::RunCommand(Cli("simulate --preset office --seed 3 --lidar 2d -o " + run),
                                &output),
            0)
      << output;

  auto backend = std::make_unique<testing::ChildProcess>(
      ServerArgs("127.0.0.1:0", dir.path() + "/backend"));
  const std::string backend_address = Listen(*backend);
  ASSERT_FALSE(backend_address.empty());
  testing::ChildProcess frontend(FrontendArgs(backend_address, dir.path() + "/frontend"));
  const std::string frontend_address = Listen(frontend);
  ASSERT_FALSE(frontend_address.empty());

  // 1585 scans recorded at 10 Hz, played 40x faster: about four seconds of streaming.
  const std::string est = dir.path() + "/est.tum", report = dir.path() + "/replay.json";
  testing::ChildProcess replay({TETHER_CLI_BINARY, "replay", run + "/robot_0", "--frontend",
                                frontend_address, "--map", "office", "--rate", "40", "--out", est,
                                "--report", report});
  std::this_thread::sleep_for(std::chrono::milliseconds(1500));
  ASSERT_EQ(replay.Wait(0.01), -1) << "the replay ended before the backend was killed";
  backend->Signal(SIGKILL);
  EXPECT_EQ(backend->Wait(), 128 + SIGKILL);
  std::this_thread::sleep_for(std::chrono::milliseconds(700));
  // The same address and data dir again.
  backend = std::make_unique<testing::ChildProcess>(
      ServerArgs(backend_address, dir.path() + "/backend"));
  ASSERT_EQ(Listen(*backend), backend_address);
  ASSERT_EQ(replay.Wait(600), 0);

  const nlohmann::json r = ReadJson(report);
  EXPECT_EQ(r["scans"].get<int>(), 1585);
  EXPECT_EQ(r["poses"].get<int>(), 1585);
  EXPECT_EQ(r["poses_optimized"].get<int>(), 1585);
  EXPECT_EQ(CountPoseLines(est), 1585u);
  // Every keyframe and odometry edge is in the restarted backend.
  auto client = client::PoseGraphClient::Connect(backend_address);
  ASSERT_TRUE(client.ok()) << client.status();
  grpc::ClientContext context;
  v1::GetMapRequest get;
  get.set_name("office");
  v1::MapInfo map;
  ASSERT_TRUE((*client)->stub().GetMap(&context, get, &map).ok());
  const auto keyframes = r["keyframes"].get<uint64_t>();
  EXPECT_GT(keyframes, 100u);
  EXPECT_EQ(map.node_count(), keyframes);
  // Odometry edges between consecutive keyframes, plus the verified loop closures.
  EXPECT_GT(r["loops_verified"].get<uint64_t>(), 50u);
  EXPECT_EQ(map.edge_count(), keyframes - 1 + r["loops_verified"].get<uint64_t>());

  // Precision of the loop closures that survived the backend's robust relaxation: each
  // measures its two keyframes' true relative pose (node id = hash << 40 | scan index).
  std::set<uint64_t> rejected(map.last_optimization().rejected_edge_ids().begin(),
                              map.last_optimization().rejected_edge_ids().end());
  v1::ExportGraphRequest export_request;
  export_request.set_map("office");
  export_request.set_format(v1::EXPORT_FORMAT_G2O);
  auto exported = (*client)->Export(export_request);
  ASSERT_TRUE(exported.ok()) << exported.status();
  auto graph = graph::ReadG2o(*exported, "export");
  ASSERT_TRUE(graph.ok()) << graph.status();
  auto truth = io::LoadTrajectory(run + "/robot_0/groundtruth.tum");
  ASSERT_TRUE(truth.ok());
  // Keyframes in scan order: odometry edges join neighbours, loop edges anything else.
  std::vector<uint64_t> order;
  for (const graph::Node& n : graph->graph.nodes) order.push_back(n.id & kScanBits);
  std::sort(order.begin(), order.end());
  size_t loops = 0, kept = 0, wrong_kept = 0;
  for (const graph::Edge& e : graph->graph.edges) {
    const uint64_t from = e.from_id & kScanBits, to = e.to_id & kScanBits;
    const auto at = std::lower_bound(order.begin(), order.end(), from);
    if (at + 1 != order.end() && *(at + 1) == to) continue;  // odometry
    ++loops;
    if (rejected.count(loops::LoopEdgeId(e.from_id, e.to_id))) continue;
    ++kept;
    const Pose3 truth_from_to =
        (*truth)[from].T_world_body.Inverse() * (*truth)[to].T_world_body;
    const Pose3 error = e.T_from_to.Inverse() * truth_from_to;
    if (error.translation.norm() > 0.2 ||
        error.rotation.angularDistance(Eigen::Quaterniond::Identity()) > 2.0 * M_PI / 180) {
      ++wrong_kept;
    }
  }
  EXPECT_EQ(loops, r["loops_verified"].get<size_t>());
  // The frontend lists the same verdicts.
  ASSERT_EQ(testing::RunCommand(Cli("loops office --frontend " + frontend_address), &output), 0)
      << output;
  EXPECT_THAT(output, HasSubstr(std::to_string(r["loop_candidates"].get<size_t>()) +
                                " candidates, " + std::to_string(loops) + " verified, " +
                                std::to_string(loops - kept) + " rejected by the backend"));
  EXPECT_GT(kept, 50u);
  EXPECT_EQ(wrong_kept, 0u) << "loop closures off by more than 0.2 m or 2 deg survived";

  // Accuracy against the ground truth. The wheel odometry of this run has an ATE of 0.37 m, the
  // LiDAR odometry alone 0.12 m; with loop closure the pipeline measured 0.014 m.
  const std::string eval_json = dir.path() + "/eval.json";
  ASSERT_EQ(testing::RunCommand(Cli("eval " + est + " --truth " + run +
                                    "/robot_0/groundtruth.tum --planar --json " + eval_json),
                                &output),
            0)
      << output;
  const nlohmann::json ate = ReadJson(eval_json)["ate"];
  EXPECT_EQ(ate["matched"].get<int>(), 1585);
  EXPECT_LT(ate["translation_m"]["rmse"].get<double>(), 0.05);
}

// Packs xyz records as the wire format wants them.
std::string PackPoints(const std::vector<Eigen::Vector3f>& points) {
  std::string bytes(points.size() * 3 * sizeof(float), '\0');
  std::memcpy(bytes.data(), points.data(), bytes.size());
  return bytes;
}

std::vector<Eigen::Vector3f> BoxRoom(float offset_x) {
  // Points on the walls, floor and ceiling of a 10 x 6 x 3 m room, seen from (offset_x, 0, 1).
  std::vector<Eigen::Vector3f> points;
  for (float a = -5; a <= 5; a += 0.1f) {
    for (float z = -1; z <= 2; z += 0.1f) {
      points.emplace_back(a - offset_x, -3.0f, z);
      points.emplace_back(a - offset_x, 3.0f, z);
    }
  }
  for (float b = -3; b <= 3; b += 0.1f) {
    for (float z = -1; z <= 2; z += 0.1f) {
      points.emplace_back(-5.0f - offset_x, b, z);
      points.emplace_back(5.0f - offset_x, b, z);
    }
    for (float a = -5; a <= 5; a += 0.2f) points.emplace_back(a - offset_x, b, -1.0f);
  }
  return points;
}

class FrontendService : public ::testing::Test {
 protected:
  void SetUp() override {
    backend_ = std::make_unique<testing::ChildProcess>(
        ServerArgs("127.0.0.1:0", dir_.path() + "/backend"));
    backend_address_ = Listen(*backend_);
    frontend_ = std::make_unique<testing::ChildProcess>(
        FrontendArgs(backend_address_, dir_.path() + "/frontend"));
    address_ = Listen(*frontend_);
    ASSERT_FALSE(address_.empty());
    stub_ = v1::Frontend::NewStub(client::PoseGraphClient::MakeChannel(address_));
  }

  v1::Scan Scan(uint64_t id, float offset_x) {
    v1::Scan scan;
    scan.set_map("room");
    scan.set_trajectory("cart");
    scan.set_scan_id(id);
    scan.set_stamp_ns(static_cast<int64_t>(id) * 100000000);
    const auto points = BoxRoom(offset_x);
    scan.mutable_points()->set_point_count(static_cast<uint32_t>(points.size()));
    scan.mutable_points()->set_data(PackPoints(points));
    return scan;
  }

  grpc::Status Submit(const v1::Scan& scan, v1::ScanResult* result) {
    grpc::ClientContext context;
    context.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(30));
    return stub_->SubmitScan(&context, scan, result);
  }

  // Submit that, failing, says why (the status code and message).
  ::testing::AssertionResult Submitted(const v1::Scan& scan, v1::ScanResult* result) {
    const grpc::Status status = Submit(scan, result);
    if (status.ok()) return ::testing::AssertionSuccess();
    return ::testing::AssertionFailure() << "SubmitScan failed: code " << status.error_code() << ", "
                                         << status.error_message();
  }

  testing::TempDir dir_;
  std::unique_ptr<testing::ChildProcess> backend_, frontend_;
  std::string backend_address_, address_;
  std::unique_ptr<v1::Frontend::Stub> stub_;
};

TEST_F(FrontendService, RegistersCompressedScansAndAnswersResentScansFromItsStore) {
  v1::ScanResult first, second, resent;
  ASSERT_TRUE(Submitted(Scan(0, 0.0f), &first));
  EXPECT_TRUE(first.new_keyframe());
  EXPECT_FALSE(first.has_registration());

  v1::Scan moved = Scan(1, 0.3f);  // the cart moved 0.3 m along x
  const std::string raw = moved.points().data();
  std::string packed(ZSTD_compressBound(raw.size()), '\0');
  packed.resize(ZSTD_compress(packed.data(), packed.size(), raw.data(), raw.size(), 3));
  moved.mutable_points()->set_data(packed);
  moved.mutable_points()->set_compression(v1::COMPRESSION_ZSTD);
  ASSERT_TRUE(Submitted(moved, &second));
  ASSERT_TRUE(second.has_registration());
  EXPECT_TRUE(second.registration().converged());
  EXPECT_TRUE(second.registration().accepted());
  EXPECT_NEAR(second.t_map_base().x(), 0.3, 0.01);
  EXPECT_NEAR(second.t_map_base().y(), 0.0, 0.01);
  EXPECT_EQ(second.registration().information().values_size(), 36);

  ASSERT_TRUE(Submitted(moved, &resent));
  EXPECT_TRUE(resent.already_processed());
  EXPECT_EQ(resent.t_map_base().x(), second.t_map_base().x());
  EXPECT_EQ(resent.keyframe_node_id(), second.keyframe_node_id());
}

TEST_F(FrontendService, MalformedScansGetInvalidArgumentWithTheReason) {
  v1::ScanResult result;
  v1::Scan wrong_count = Scan(0, 0.0f);
  wrong_count.mutable_points()->set_point_count(wrong_count.points().point_count() + 1);
  grpc::Status s = Submit(wrong_count, &result);
  EXPECT_EQ(s.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_THAT(s.error_message(), HasSubstr("point_count"));

  v1::Scan not_zstd = Scan(0, 0.0f);
  not_zstd.mutable_points()->set_compression(v1::COMPRESSION_ZSTD);
  s = Submit(not_zstd, &result);
  EXPECT_EQ(s.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_THAT(s.error_message(), HasSubstr("zstd"));

  v1::Scan bad_map = Scan(0, 0.0f);
  bad_map.set_map("no spaces allowed");
  s = Submit(bad_map, &result);
  EXPECT_EQ(s.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_THAT(s.error_message(), HasSubstr("map name"));

  v1::Scan no_data;
  no_data.set_map("room");
  no_data.set_trajectory("cart");
  s = Submit(no_data, &result);
  EXPECT_EQ(s.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_THAT(s.error_message(), HasSubstr("neither points nor a laser scan"));

  // Per-point times must lie within a second after the stamp.
  v1::Scan timed = Scan(0, 0.0f);
  {
    const std::string xyz = timed.points().data();
    std::string records;
    for (size_t i = 0; i * 12 < xyz.size(); ++i) {
      records.append(xyz, i * 12, 12);
      const float t = i == 7 ? 5.0f : 0.05f;
      records.append(reinterpret_cast<const char*>(&t), sizeof t);
    }
    timed.mutable_points()->set_data(records);
    timed.mutable_points()->set_has_time(true);
  }
  s = Submit(timed, &result);
  EXPECT_EQ(s.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_THAT(s.error_message(), HasSubstr("point 7 has time 5"));

  v1::Scan bad_loops = Scan(0, 0.0f);
  bad_loops.mutable_loop_closure()->set_max_distance_m(-2.0);
  s = Submit(bad_loops, &result);
  EXPECT_EQ(s.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_THAT(s.error_message(), HasSubstr("max_distance_m"));

  // None of it reached the trajectory: its first real scan is still scan 0.
  ASSERT_TRUE(Submitted(Scan(0, 0.0f), &result));
  EXPECT_FALSE(result.already_processed());
}

TEST_F(FrontendService, AStreamEndsAtAMalformedScanAfterAnsweringTheScansBeforeIt) {
  grpc::ClientContext context;
  auto stream = stub_->StreamScans(&context);
  for (uint64_t k = 0; k < 3; ++k) ASSERT_TRUE(stream->Write(Scan(k, 0.1f * k)));
  v1::Scan broken = Scan(3, 0.3f);
  broken.mutable_points()->set_data("short");
  stream->Write(broken);
  stream->WritesDone();
  v1::ScanResult result;
  std::vector<uint64_t> answered;
  while (stream->Read(&result)) answered.push_back(result.scan_id());
  const grpc::Status status = stream->Finish();
  EXPECT_EQ(status.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_THAT(status.error_message(), HasSubstr("scan 3"));
  EXPECT_EQ(answered, (std::vector<uint64_t>{0, 1, 2}));
}

// A client that waits for each scan's answer before sending the next (the Python client):
// a scan the engine refuses ends the stream with its error at once, not at the half-close.
TEST_F(FrontendService, AScanRefusedInProcessingEndsTheStreamWithoutWaitingForTheClient) {
  grpc::ClientContext context;
  context.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(60));
  auto stream = stub_->StreamScans(&context);
  v1::ScanResult result;
  ASSERT_TRUE(stream->Write(Scan(0, 0.0f)));
  ASSERT_TRUE(stream->Read(&result));
  EXPECT_EQ(result.scan_id(), 0u);
  v1::Scan sparse = Scan(1, 0.1f);
  sparse.mutable_points()->set_point_count(3);
  sparse.mutable_points()->set_data(PackPoints({{1, 0, 0}, {0, 1, 0}, {1, 1, 0}}));
  ASSERT_TRUE(stream->Write(sparse));
  EXPECT_FALSE(stream->Read(&result));  // no answer: the call ends
  const grpc::Status status = stream->Finish();
  EXPECT_EQ(status.error_code(), grpc::StatusCode::INVALID_ARGUMENT) << status.error_message();
  EXPECT_THAT(status.error_message(), HasSubstr("valid points"));
}

TEST_F(FrontendService, DrainsOnSigtermAndARestartContinuesTheTrajectory) {
  v1::ScanResult result;
  ASSERT_TRUE(Submitted(Scan(0, 0.0f), &result));
  ASSERT_TRUE(Submitted(Scan(1, 0.2f), &result));
  frontend_->Signal(SIGTERM);
  EXPECT_EQ(frontend_->Wait(30), 0);
  frontend_ = std::make_unique<testing::ChildProcess>(
      FrontendArgs(backend_address_, dir_.path() + "/frontend"));
  address_ = Listen(*frontend_);
  stub_ = v1::Frontend::NewStub(client::PoseGraphClient::MakeChannel(address_));
  v1::ScanResult resent, next;
  ASSERT_TRUE(Submitted(Scan(1, 0.2f), &resent));
  EXPECT_TRUE(resent.already_processed());
  ASSERT_TRUE(Submitted(Scan(2, 0.4f), &next));
  EXPECT_FALSE(next.already_processed());
  EXPECT_NEAR(next.t_map_base().x(), 0.4, 0.01);
}

TEST(FrontendCli, ReplayWithoutAFrontendFailsWithOneLine) {
  testing::TempDir dir;
  std::string output;
  ASSERT_EQ(testing::RunCommand(Cli("simulate --preset office --lidar 2d --max-scans 5 -o " +
                                    dir.path() + "/run"),
                                &output),
            0);
  const int code = testing::RunCommand(
      Cli("replay " + dir.path() + "/run/robot_0 --frontend 127.0.0.1:1"), &output);
  EXPECT_EQ(code, 1);
  EXPECT_THAT(output, HasSubstr("cannot connect to the frontend at 127.0.0.1:1"));
  EXPECT_EQ(std::count(output.begin(), output.end(), '\n'), 1) << output;
  EXPECT_EQ(
      testing::RunCommand(Cli("replay " + dir.path() + "/run --frontend 127.0.0.1:1"), &output),
      1);
  EXPECT_THAT(output, HasSubstr("pass one of them"));
}

}  // namespace
}  // namespace tether
