// API tests of the exports: a simulated run streamed through the real tether-server and
// tether-frontend, exported as a bundle, a graph and scan poses, then turned into a TSDF mesh,
// occupancy maps and a picture by the `tether` tool.

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>

#include <nlohmann/json.hpp>

#include "common/io/bundle.h"
#include "common/io/mesh_io.h"
#include "common/io/ply_io.h"
#include "common/io/trajectory_io.h"
#include "tests/api/process.h"
#include "tests/test_util.h"

namespace tether {
namespace {

using ::testing::HasSubstr;
namespace fs = std::filesystem;

std::string Cli(const std::string& args) { return std::string(TETHER_CLI_BINARY) + " " + args; }

nlohmann::json ReadJson(const std::string& path) {
  std::ifstream in(path);
  return nlohmann::json::parse(in);
}

// A backend and a frontend on loopback, and a short simulated 3D run streamed through them.
class ExportApi : public ::testing::Test {
 protected:
  void Start(bool keep_scans) {
    std::string output;
    run_ = dir_.path() + "/run";
    ASSERT_EQ(testing::RunCommand(Cli("simulate --preset office --seed 3 --lidar 3d --max-scans 80 -o " + run_), &output), 0)
        << output;
    backend_ = std::make_unique<testing::ChildProcess>(std::vector<std::string>{
        TETHER_SERVER_BINARY, "--listen", "127.0.0.1:0", "--data-dir", dir_.path() + "/backend"});
    backend_address_ = backend_->WaitForLine("listening on ");
    ASSERT_FALSE(backend_address_.empty());
    std::vector<std::string> frontend_args = {TETHER_FRONTEND_BINARY, "--listen", "127.0.0.1:0", "--backend",
                                              backend_address_, "--data-dir", dir_.path() + "/frontend"};
    if (keep_scans) frontend_args.push_back("--keep-scans");
    frontend_ = std::make_unique<testing::ChildProcess>(frontend_args);
    frontend_address_ = frontend_->WaitForLine("listening on ");
    ASSERT_FALSE(frontend_address_.empty());
    ASSERT_EQ(testing::RunCommand(Cli("replay " + run_ + "/robot_0 --frontend " + frontend_address_ +
                                      " --map office --compress --out " + dir_.path() + "/est.tum --report " +
                                      dir_.path() + "/replay.json"),
                                  &output),
              0)
        << output;
  }

  std::string Path(const std::string& name) const { return dir_.path() + "/" + name; }

  testing::TempDir dir_;
  std::string run_, backend_address_, frontend_address_;
  std::unique_ptr<testing::ChildProcess> backend_, frontend_;
};

TEST_F(ExportApi, ABundleOfEveryScanRoundTripsAndBecomesMeshAndMaps) {
  ASSERT_NO_FATAL_FAILURE(Start(/*keep_scans=*/true));
  std::string output;
  ASSERT_EQ(testing::RunCommand(Cli("export office --frontend " + frontend_address_ + " --bundle " + Path("all") +
                                    " --all-scans"),
                                &output),
            0)
      << output;
  EXPECT_THAT(output, HasSubstr("80 scans"));
  ASSERT_EQ(testing::RunCommand(Cli("export office --frontend " + frontend_address_ +
                                    " --scan-poses --format kitti --trajectory robot_0 -o " + Path("scans.kitti")),
                                &output),
            0)
      << output;

  auto bundle = io::ReadBundle(Path("all"));
  ASSERT_TRUE(bundle.ok()) << bundle.status();
  ASSERT_EQ(bundle->entries.size(), 80u);
  EXPECT_EQ(bundle->info.map, "office");
  EXPECT_GT(bundle->info.revision, 0u);
  EXPECT_EQ(bundle->info.points, "full");
  ASSERT_EQ(bundle->info.trajectories.count("robot_0"), 1u);
  const Pose3 T_base_sensor = bundle->info.trajectories.at("robot_0").T_base_sensor;
  EXPECT_NEAR(T_base_sensor.translation.z(), 1.0, 1e-9);  // the simulator's 3D LiDAR mount

  // The same poses as the frontend's scan poses, and the scans as the run recorded them.
  std::ifstream kitti_file(Path("scans.kitti"));
  std::stringstream kitti_text;
  kitti_text << kitti_file.rdbuf();
  auto scan_poses = io::ReadKitti(kitti_text.str(), "scans.kitti");
  ASSERT_TRUE(scan_poses.ok()) << scan_poses.status();
  ASSERT_EQ(scan_poses->size(), 80u);
  std::vector<fs::path> source_scans;
  for (const auto& e : fs::directory_iterator(run_ + "/robot_0/scans")) source_scans.push_back(e.path());
  std::sort(source_scans.begin(), source_scans.end());
  for (size_t k = 0; k < 80; ++k) {
    const io::BundleEntry& e = bundle->entries[k];
    EXPECT_EQ(e.scan_id, k);
    EXPECT_POSE_NEAR(e.T_map_sensor, (*scan_poses)[k].T_world_body * T_base_sensor, 1e-9, 1e-7);
    auto exported = io::ReadBundleScan(*bundle, k);
    auto recorded = io::ReadPly(source_scans[k].string());
    ASSERT_TRUE(exported.ok() && recorded.ok());
    EXPECT_EQ(exported->stamp_ns, recorded->stamp_ns);
    ASSERT_EQ(exported->points.size(), recorded->points.size()) << "scan " << k;
    float worst = 0;
    for (size_t i = 0; i < exported->points.size(); ++i) {
      worst = std::max(worst, (exported->points[i] - recorded->points[i]).norm());
    }
    EXPECT_LT(worst, 1e-4f) << "scan " << k;  // float32 through the base frame and back
  }

  // The bundle becomes a mesh that lies on the simulated world once aligned by the trajectory.
  ASSERT_EQ(testing::RunCommand(Cli("reconstruct " + Path("all") + " --voxel 0.1 --trunc 0.3 -o " + Path("mesh.ply") +
                                    " --report " + Path("reconstruct.json")),
                                &output),
            0)
      << output;
  auto mesh = io::ReadMeshPly(Path("mesh.ply"));
  ASSERT_TRUE(mesh.ok()) << mesh.status();
  EXPECT_GT(mesh->faces.size(), 5000u);
  EXPECT_EQ(ReadJson(Path("reconstruct.json"))["scans"].get<int>(), 80);
  ASSERT_EQ(testing::RunCommand(Cli("mesh-eval " + Path("mesh.ply") + " --reference " + run_ + "/world.ply" +
                                    " --voxel 0.1 --trajectory " + Path("est.tum") + " --truth " + run_ +
                                    "/robot_0/groundtruth.tum --json " + Path("mesh_eval.json")),
                                &output),
            0)
      << output;
  const nlohmann::json eval = ReadJson(Path("mesh_eval.json"));
  EXPECT_LT(eval["accuracy_mean_m"].get<double>(), 0.03) << output;
  EXPECT_EQ(eval["vertices_beyond_max_distance"].get<int>(), 0);
  EXPECT_GT(eval["completeness"].get<double>(), 0.05);

  // Occupancy maps and their picture.
  ASSERT_EQ(testing::RunCommand(Cli("occupancy " + Path("all") + " -o " + Path("grid") + " --octomap " + Path("map.bt")),
                                &output),
            0)
      << output;
  EXPECT_TRUE(fs::file_size(Path("grid.pgm")) > 1000);
  EXPECT_TRUE(fs::file_size(Path("map.bt")) > 1000);
  ASSERT_EQ(testing::RunCommand(Cli("render " + Path("grid.yaml") + " --bundle " + Path("all") + " -o " + Path("map.png")),
                                &output),
            0)
      << output;
  std::ifstream png(Path("map.png"), std::ios::binary);
  char signature[8] = {};
  png.read(signature, 8);
  EXPECT_EQ(std::string(signature + 1, 3), "PNG");
}

TEST_F(ExportApi, KeyframeBundleAndOpen3dGraphMatchTheBackendsGraph) {
  ASSERT_NO_FATAL_FAILURE(Start(/*keep_scans=*/false));
  std::string output;
  const nlohmann::json replay = ReadJson(Path("replay.json"));
  const uint64_t keyframes = replay["keyframes"].get<uint64_t>();
  ASSERT_EQ(testing::RunCommand(Cli("export office --frontend " + frontend_address_ + " --bundle " + Path("kf")),
                                &output),
            0)
      << output;
  auto bundle = io::ReadBundle(Path("kf"));
  ASSERT_TRUE(bundle.ok()) << bundle.status();
  EXPECT_EQ(bundle->entries.size(), keyframes);
  EXPECT_EQ(bundle->info.points, "keyframe");
  for (const auto& e : bundle->entries) EXPECT_TRUE(e.keyframe);

  // Every scan needs --keep-scans; an existing bundle is not overwritten; an unknown map is named.
  EXPECT_EQ(testing::RunCommand(Cli("export office --frontend " + frontend_address_ + " --bundle " + Path("all") +
                                    " --all-scans"),
                                &output),
            1);
  EXPECT_THAT(output, HasSubstr("FAILED_PRECONDITION"));
  EXPECT_THAT(output, HasSubstr("--keep-scans"));
  EXPECT_EQ(testing::RunCommand(Cli("export office --frontend " + frontend_address_ + " --bundle " + Path("kf")), &output),
            1);
  EXPECT_THAT(output, HasSubstr("already holds a bundle"));
  EXPECT_EQ(testing::RunCommand(Cli("export nowhere --frontend " + frontend_address_ + " --bundle " + Path("none")),
                                &output),
            1);
  EXPECT_THAT(output, HasSubstr("NOT_FOUND"));

  // Open3D's pose graph: one node per keyframe; each edge's transformation agrees with the
  // optimised poses of its nodes (target^-1 * source).
  ASSERT_EQ(testing::RunCommand(Cli("export office --backend " + backend_address_ + " --format open3d -o " +
                                    Path("graph.json")),
                                &output),
            0)
      << output;
  const nlohmann::json graph = ReadJson(Path("graph.json"));
  EXPECT_EQ(graph["class_name"], "PoseGraph");
  ASSERT_EQ(graph["nodes"].size(), keyframes);
  EXPECT_EQ(graph["edges"].size(), keyframes - 1 + replay["loops_verified"].get<uint64_t>());
  const auto matrix = [](const nlohmann::json& values) {
    Eigen::Matrix4d m;
    for (int i = 0; i < 16; ++i) m.data()[i] = values[i].get<double>();  // column-major
    return m;
  };
  double worst = 0;
  for (const auto& edge : graph["edges"]) {
    const Eigen::Matrix4d source = matrix(graph["nodes"][edge["source_node_id"].get<int>()]["pose"]);
    const Eigen::Matrix4d target = matrix(graph["nodes"][edge["target_node_id"].get<int>()]["pose"]);
    const Eigen::Matrix4d predicted = target.inverse() * source;
    worst = std::max(worst, (predicted.topRightCorner<3, 1>() - matrix(edge["transformation"]).topRightCorner<3, 1>()).norm());
    ASSERT_EQ(edge["information"].size(), 36u);
  }
  EXPECT_LT(worst, 0.1);
}

TEST(MappingCli, BadInputFailsWithOneLine) {
  testing::TempDir dir;
  std::string output;
  EXPECT_EQ(testing::RunCommand(Cli("reconstruct " + dir.path() + " -o " + dir.path() + "/m.ply"), &output), 1);
  EXPECT_THAT(output, HasSubstr("not a bundle"));
  EXPECT_EQ(std::count(output.begin(), output.end(), '\n'), 1);
  EXPECT_EQ(testing::RunCommand(Cli("reconstruct " + dir.path() + " --tv 5 -o " + dir.path() + "/m.ply"), &output), 1);
  EXPECT_THAT(output, HasSubstr("LAMBDA,ITERATIONS"));
  EXPECT_EQ(testing::RunCommand(Cli("occupancy " + dir.path() + " --p-free 0.6 -o " + dir.path() + "/g"), &output), 1);
  EXPECT_THAT(output, HasSubstr("sensor model"));
  EXPECT_EQ(testing::RunCommand(Cli("export office --bundle " + dir.path() + "/b"), &output), 1);
  EXPECT_THAT(output, HasSubstr("--frontend"));
}

}  // namespace
}  // namespace tether
