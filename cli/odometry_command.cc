// `tether odometry`: LiDAR keyframe odometry over a run folder (as `tether simulate` writes),
// embedded, no server: every scan's pose as TUM, the keyframe graph as g2o.

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <memory>
#include <optional>
#include <unordered_map>

#include <nlohmann/json.hpp>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "cli/commands.h"
#include "cli/source_options.h"
#include "common/eval/trajectory_metrics.h"
#include "common/graph/g2o_io.h"
#include "common/io/scan_source.h"
#include "frontend/odometry/keyframe_odometry.h"

namespace tether::cli {
namespace {

struct OdometryArgs {
  RecordingArgs recording;
  std::string out;
  std::string graph;
  std::string report;
  bool deskew = true;
  int max_scans = 0;
  double voxel_m = odometry::DefaultConfig3d().voxel_m;
  double voxel_m_2d = odometry::DefaultConfigPlanar().voxel_m;
  std::string method = "gicp";
  int scan_neighbors = 0;  // 0: the preset's
  std::optional<double> wheel_overrule_margin;
  // A reference trajectory for the edges' NEES (TUM, or KITTI with its times file); run folders
  // and KITTI sequences bring their own.
  std::string truth, truth_times;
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
  // `truth`: the run's ground truth when it has one, for the consistency of the edges.
  int Finish(const OdometryArgs& args, const graph::PoseGraph& keyframes,
             const io::Trajectory& truth) const {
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
    nlohmann::json report = {{"scans", scans_},
                             {"keyframes", keyframes.nodes.size()},
                             {"seconds", seconds},
                             {"scans_per_second", scans_ / seconds},
                             {"degenerate", degenerate_}};
    if (!truth.empty()) {
      const eval::EdgeConsistency c = eval::EdgeNees(keyframes, TruthAtNodes(keyframes, truth));
      std::printf(
          "odometry edges against the reference: NEES mean %.2f, median %.2f (%d degrees of "
          "freedom: calibrated near %d), %.0f %% within the chi2 95 %% bound, over %zu edges\n",
          c.mean_nees, c.median_nees, c.dof, c.dof, 100.0 * c.fraction_within_95, c.edges);
      report["nees"] = {{"edges", c.edges},
                        {"dof", c.dof},
                        {"mean", c.mean_nees},
                        {"median", c.median_nees},
                        {"fraction_within_95", c.fraction_within_95}};
    }
    if (!args.report.empty()) {
      if (auto s = graph::WriteTextFile(args.report, report.dump(2) + "\n"); !s.ok()) {
        return Fail(std::string(s.message()));
      }
    }
    return 0;
  }

  // The true pose at each keyframe, by stamp (the simulator writes one per scan).
  static std::unordered_map<uint64_t, Pose3> TruthAtNodes(const graph::PoseGraph& keyframes,
                                                         const io::Trajectory& truth) {
    std::unordered_map<uint64_t, Pose3> out;
    for (const graph::Node& n : keyframes.nodes) {
      const double t = n.stamp_ns * 1e-9;
      auto it = std::lower_bound(truth.begin(), truth.end(), t,
                                 [](const io::StampedPose& p, double s) { return p.stamp_s < s; });
      for (auto c : {it, it == truth.begin() ? it : std::prev(it)}) {
        if (c != truth.end() && std::abs(c->stamp_s - t) < 1e-3) out[n.id] = c->T_world_body;
      }
    }
    return out;
  }

 private:
  std::chrono::steady_clock::time_point start_;
  std::string tum_ = "# stamp x y z qx qy qz qw (T_map_base, map = the first scan's base)\n";
  double registration_seconds_ = 0.0;
  size_t degenerate_ = 0;
  size_t scans_ = 0;
};

int RunOdometry(const OdometryArgs& args) {
  auto source = OpenRecording(args.recording);
  if (!source.ok()) return Fail(std::string(source.status().message()));
  const bool planar = (*source)->planar();

  odometry::KeyframeConfig config =
      planar ? odometry::DefaultConfigPlanar() : odometry::DefaultConfig3d();
  config.voxel_m = planar ? args.voxel_m_2d : args.voxel_m;
  config.registration.method = args.method == "plane" ? registration::Method::kPointToPlane
                                                      : registration::Method::kGicp;
  if (args.scan_neighbors > 0) config.scan_covariance_neighbors = args.scan_neighbors;
  if (args.wheel_overrule_margin) config.wheel_overrule_agreement_margin = *args.wheel_overrule_margin;
  odometry::KeyframeOdometry pipeline(config, (*source)->T_base_sensor());
  OdometryRun run;
  for (size_t k = 0; k < (*source)->size(); ++k) {
    if (args.max_scans > 0 && static_cast<int>(k) >= args.max_scans) break;
    auto scan = (*source)->Read(k);
    if (!scan.ok()) return Fail(std::string(scan.status().message()));
    odometry::ScanInput input;
    input.stamp_ns = scan->stamp_ns;
    input.points_sensor.reserve(scan->points.size());
    for (const auto& p : scan->points) input.points_sensor.push_back(p.cast<double>());
    if (args.deskew) input.time_offsets_s = std::move(scan->time_offsets_s);
    input.T_odom_base = scan->T_odom_base;
    run.Add(scan->stamp_ns * 1e-9, pipeline.Process(input));
  }
  io::Trajectory truth;
  if (!args.truth.empty()) {
    auto loaded = io::LoadTrajectory(args.truth, io::TrajectoryFormat::kAuto, args.truth_times);
    if (!loaded.ok()) return Fail(std::string(loaded.status().message()));
    truth = std::move(*loaded);
  } else if ((*source)->format() == io::SourceFormat::kRunFolder &&
      std::filesystem::exists(args.recording.path + "/groundtruth.tum")) {
    auto loaded = io::LoadTrajectory(args.recording.path + "/groundtruth.tum");
    if (!loaded.ok()) return Fail(std::string(loaded.status().message()));
    truth = std::move(*loaded);
  } else if ((*source)->format() == io::SourceFormat::kKitti && !(*source)->ground_truth_path().empty()) {
    // KITTI's poses.txt: camera 0 in the first camera frame, stamped by the sequence's times.txt.
    auto loaded = io::LoadTrajectory((*source)->ground_truth_path(), io::TrajectoryFormat::kKitti,
                                     args.recording.path + "/times.txt");
    if (!loaded.ok()) return Fail(std::string(loaded.status().message()));
    truth = std::move(*loaded);
  }
  return run.Finish(args, pipeline.graph(), truth);
}

}  // namespace

void AddOdometryCommand(CLI::App* app, Action* action) {
  auto args = std::make_shared<OdometryArgs>();
  CLI::App* cmd = app->add_subcommand(
      "odometry", "LiDAR keyframe odometry over a recording, without services or loop closure");
  AddRecordingOptions(cmd, &args->recording, "predict with constant velocity instead of the wheel odometry");
  cmd->add_option("--out", args->out, "TUM trajectory of every scan")->required();
  cmd->add_option("--graph", args->graph, "keyframe graph as g2o");
  cmd->add_option("--report", args->report, "JSON summary (with the edges' NEES on simulated runs)");
  cmd->add_option("--max-scans", args->max_scans)->check(CLI::Range(0, 10000000));
  cmd->add_flag("!--no-deskew", args->deskew,
                "register scans measured at capture time (--raw-scans runs) as they are");
  cmd->add_option("--voxel", args->voxel_m, "3D voxel, m")->check(CLI::Range(0.01, 10.0));
  cmd->add_option("--voxel-2d", args->voxel_m_2d, "2D voxel, m")->check(CLI::Range(0.005, 10.0));
  cmd->add_option("--method", args->method)->check(CLI::IsMember({"gicp", "plane"}));
  cmd->add_option("--scan-neighbors", args->scan_neighbors,
                  "neighbours for the normals of the scans registered (default: the preset's)")
      ->check(CLI::Range(3, 100));
  cmd->add_option("--wheel-overrule-margin", args->wheel_overrule_margin,
                  "planar with wheels: how much more of a scan must lie on the keyframe's surfaces at the "
                  "registration's pose than at the wheels' for the registration to stand against them (share, 0-1)")
      ->check(CLI::Range(-1.0, 1e9));
  cmd->add_option("--truth", args->truth,
                  "reference trajectory for the edges' NEES: TUM, or KITTI poses with --truth-times")
      ->check(CLI::ExistingFile);
  cmd->add_option("--truth-times", args->truth_times, "times file of a KITTI reference")
      ->check(CLI::ExistingFile);
  cmd->callback([args, action] { *action = [args] { return RunOdometry(*args); }; });
}

}  // namespace tether::cli
