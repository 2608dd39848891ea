// `tether odometry`: LiDAR keyframe odometry over a run folder (as `tether simulate` writes),
// embedded, no server: every scan's pose as TUM, the keyframe graph as g2o.

#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <memory>

#include <nlohmann/json.hpp>

#include "absl/strings/str_format.h"
#include "client/commands.h"
#include "common/io/point_cloud_io.h"
#include "common/io/trajectory_io.h"
#include "frontend/odometry/keyframe_odometry.h"
#include "server/graph/g2o_io.h"

namespace tether::cli {
namespace {

namespace fs = std::filesystem;

struct OdometryArgs {
  std::string run;
  std::string out;
  std::string graph;
  bool use_wheel_odometry = true;
  int max_scans = 0;
  // Indoors at 16 beams, 0.15 m keeps walls and edges: ATE 0.018 m over 40 m of the office
  // run against 0.033 m at 0.25 m, at about half the speed.
  double voxel_m = 0.15;
  double voxel_m_2d = 0.05;   // 2D scans are sparse: keep them nearly whole
  double max_range_m = 40.0;  // CARMEN logs: readings at or beyond this are no return
  std::string method = "gicp";
};

// Accumulates every scan's pose as TUM text and the per-scan statistics both inputs report.
class OdometryRun {
 public:
  OdometryRun() : start_(std::chrono::steady_clock::now()) {}

  void Add(double stamp_s, const odometry::ScanOutput& out) {
    const Pose3& T = out.T_map_base;
    tum_ += absl::StrFormat("%.6f %.9g %.9g %.9g %.9g %.9g %.9g %.9g\n", stamp_s,
                            T.translation.x(), T.translation.y(), T.translation.z(),
                            T.rotation.x(), T.rotation.y(), T.rotation.z(), T.rotation.w());
    registration_seconds_ += out.registration.seconds;
    degenerate_ += out.registration.degenerate ? 1 : 0;
    ++scans_;
  }
  size_t scans() const { return scans_; }

  // Writes the trajectory (and the keyframe graph) and prints the summary; the exit code.
  int Finish(const OdometryArgs& args, const graph::PoseGraph& keyframes) const {
    const double seconds =
        std::chrono::duration<double>(std::chrono::steady_clock::now() - start_).count();
    if (auto s = graph::WriteTextFile(args.out, tum_); !s.ok()) {
      return Fail(std::string(s.message()));
    }
    if (!args.graph.empty()) {
      if (auto s = graph::WriteTextFile(args.graph, graph::WriteG2o(keyframes)); !s.ok()) {
        return Fail(std::string(s.message()));
      }
    }
    std::printf(
        "%zu scans, %zu keyframes, %.1f scans/s (%.1f ms registration per scan), %zu degenerate; "
        "wrote %s%s%s\n",
        scans_, keyframes.nodes.size(), scans_ / seconds,
        1e3 * registration_seconds_ / std::max<size_t>(1, scans_ - 1), degenerate_,
        args.out.c_str(), args.graph.empty() ? "" : " and ", args.graph.c_str());
    return 0;
  }

 private:
  std::chrono::steady_clock::time_point start_;
  std::string tum_ = "# stamp x y z qx qy qz qw (T_map_base, map = the first scan's base)\n";
  double registration_seconds_ = 0.0;
  size_t degenerate_ = 0;
  size_t scans_ = 0;
};

bool IsCarmenLog(const std::string& path) {
  for (const char* suffix : {".clf", ".clf.bz2", ".log", ".log.bz2"}) {
    const std::string s(suffix);
    if (path.size() >= s.size() && path.compare(path.size() - s.size(), s.size(), s) == 0) return true;
  }
  return false;
}

// A CARMEN log: each laser reading becomes a planar scan (no return at or beyond max_range_m),
// with the robot odometry the log stores with it and the log's laser timestamp.
int RunOdometryOnCarmen(const OdometryArgs& args) {
  auto text = io::ReadFileMaybeCompressed(args.run);
  if (!text.ok()) return Fail(std::string(text.status().message()));
  auto log = io::ReadCarmen(*text, args.run);
  if (!log.ok()) return Fail(std::string(log.status().message()));
  if (log->scans.empty()) return Fail(args.run + ": no laser readings");
  odometry::KeyframeConfig config;
  config.voxel_m = args.voxel_m_2d;
  config.registration.planar = true;
  config.registration.max_correspondence_m = 0.5;
  config.registration.robust_kernel_m = 0.1;
  config.keyframe_distance_m = 0.5;
  odometry::KeyframeOdometry pipeline(config, Pose3::Identity());
  OdometryRun run;
  for (const io::LaserScan& scan : log->scans) {
    if (args.max_scans > 0 && static_cast<int>(run.scans()) >= args.max_scans) break;
    const double max_range = scan.max_range_m > 0 ? std::min(scan.max_range_m, args.max_range_m)
                                                  : args.max_range_m;
    odometry::ScanInput input;
    input.stamp_ns = static_cast<int64_t>(std::llround(scan.stamp_s * 1e9));
    for (size_t i = 0; i < scan.ranges_m.size(); ++i) {
      const double r = scan.ranges_m[i];
      if (!(r > 0.05) || r >= max_range) continue;
      const double a = scan.start_angle_rad + static_cast<double>(i) * scan.angular_step_rad;
      input.points_sensor.emplace_back(r * std::cos(a), r * std::sin(a), 0.0);
    }
    input.T_odom_base = scan.T_odom_robot;
    run.Add(scan.stamp_s, pipeline.Process(input));
  }
  return run.Finish(args, pipeline.graph());
}

int RunOdometry(const OdometryArgs& args) {
  if (IsCarmenLog(args.run)) return RunOdometryOnCarmen(args);
  std::ifstream meta_file(fs::path(args.run) / "meta.json");
  if (!meta_file) return Fail(args.run + "/meta.json: cannot open (is this a run folder?)");
  nlohmann::json meta;
  try {
    meta = nlohmann::json::parse(meta_file);
  } catch (const std::exception& e) {
    return Fail(args.run + "/meta.json: " + e.what());
  }
  const bool planar =
      meta.value("sensor", nlohmann::json::object()).value("type", "") == "lidar_2d";
  const auto& e = meta["T_base_sensor"];
  const Pose3 T_base_sensor{Eigen::Quaterniond(e["qw"].get<double>(), e["qx"].get<double>(),
                                               e["qy"].get<double>(), e["qz"].get<double>())
                                .normalized(),
                            Eigen::Vector3d(e["x"].get<double>(), e["y"].get<double>(),
                                            e["z"].get<double>())};
  io::Trajectory wheel;
  if (args.use_wheel_odometry) {
    auto loaded = io::LoadTrajectory((fs::path(args.run) / "odometry.tum").string());
    if (!loaded.ok()) return Fail(std::string(loaded.status().message()));
    wheel = *loaded;
  }
  auto scans = io::ListScans((fs::path(args.run) / "scans").string());
  if (!scans.ok()) return Fail(std::string(scans.status().message()));
  if (scans->empty()) return Fail(args.run + "/scans: no scans");

  odometry::KeyframeConfig config;
  config.voxel_m = planar ? args.voxel_m_2d : args.voxel_m;
  config.registration.planar = planar;
  config.registration.method = args.method == "plane" ? registration::Method::kPointToPlane
                                                      : registration::Method::kGicp;
  odometry::KeyframeOdometry pipeline(config, T_base_sensor);
  OdometryRun run;
  for (size_t k = 0; k < scans->size(); ++k) {
    if (args.max_scans > 0 && static_cast<int>(k) >= args.max_scans) break;
    auto cloud = io::ReadPointCloud((*scans)[k]);
    if (!cloud.ok()) return Fail(std::string(cloud.status().message()));
    odometry::ScanInput input;
    input.stamp_ns = cloud->stamp_ns;
    for (const auto& p : cloud->points) input.points_sensor.push_back(p.cast<double>());
    if (k < wheel.size()) input.T_odom_base = wheel[k].T_world_body;
    run.Add(cloud->stamp_ns * 1e-9, pipeline.Process(input));
  }
  return run.Finish(args, pipeline.graph());
}

}  // namespace

void AddOdometryCommand(CLI::App* app, Action* action) {
  auto args = std::make_shared<OdometryArgs>();
  CLI::App* cmd = app->add_subcommand(
      "odometry", "LiDAR keyframe odometry over a run folder (scans/, odometry.tum, meta.json)");
  cmd->add_option("run", args->run, "robot folder (RUN/robot_0) or a CARMEN log (.clf, .clf.bz2)")
      ->required()
      ->check(CLI::ExistingPath);
  cmd->add_option("--out", args->out, "TUM trajectory of every scan")->required();
  cmd->add_option("--graph", args->graph, "keyframe graph as g2o");
  cmd->add_flag("!--no-wheel-odometry", args->use_wheel_odometry,
                "predict with constant velocity instead of the wheel odometry");
  cmd->add_option("--max-scans", args->max_scans)->check(CLI::Range(0, 10000000));
  cmd->add_option("--voxel", args->voxel_m, "3D voxel, m")->check(CLI::Range(0.01, 10.0));
  cmd->add_option("--voxel-2d", args->voxel_m_2d, "2D voxel, m")->check(CLI::Range(0.005, 10.0));
  cmd->add_option("--max-range", args->max_range_m, "CARMEN: no-return threshold, m")
      ->check(CLI::PositiveNumber);
  cmd->add_option("--method", args->method)->check(CLI::IsMember({"gicp", "plane"}));
  cmd->callback([args, action] { *action = [args] { return RunOdometry(*args); }; });
}

}  // namespace tether::cli
