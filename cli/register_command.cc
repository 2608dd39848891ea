// `tether register`: align two point clouds here, no server.

#include <chrono>
#include <utility>
#include <cstdio>
#include <memory>

#include <nlohmann/json.hpp>

#include "cli/commands.h"
#include "common/graph/g2o_io.h"
#include "common/io/point_cloud_io.h"
#include "common/io/trajectory_io.h"
#include "frontend/registration/registration.h"

namespace tether::cli {
namespace {

struct RegisterArgs {
  std::string source, target, init, truth, report;
  std::string method = "gicp";
  double voxel_m = 0.25;
  double max_distance_m = 1.0;
  int max_iterations = 50;
  int threads = 2;
  double vgicp_resolution_m = 0, vgicp_cell_m = 0;  // 0: the defaults
};

absl::StatusOr<std::vector<Eigen::Vector3d>> LoadPoints(const std::string& path) {
  auto cloud = io::ReadPointCloud(path);
  if (!cloud.ok()) return cloud.status();
  std::vector<Eigen::Vector3d> points;
  points.reserve(cloud->points.size());
  for (const auto& p : cloud->points) points.push_back(p.cast<double>());
  return points;
}

int RunRegister(const RegisterArgs& args) {
  const auto start = std::chrono::steady_clock::now();
  auto source_points = LoadPoints(args.source);
  if (!source_points.ok()) return Fail(std::string(source_points.status().message()));
  auto target_points = LoadPoints(args.target);
  if (!target_points.ok()) return Fail(std::string(target_points.status().message()));
  Pose3 guess = Pose3::Identity();
  if (!args.init.empty()) {
    auto g = io::ReadTransformFile(args.init);
    if (!g.ok()) return Fail(std::string(g.status().message()));
    guess = *g;
  }
  registration::RegistrationConfig config;
  config.method = args.method == "point"   ? registration::Method::kPointToPoint
                  : args.method == "plane" ? registration::Method::kPointToPlane
                  : args.method == "vgicp" ? registration::Method::kVgicp
                                           : registration::Method::kGicp;
  config.max_correspondence_m = args.max_distance_m;
  config.max_iterations = args.max_iterations;
  config.num_threads = args.threads;
  if (args.vgicp_resolution_m > 0) config.vgicp_resolution_m = args.vgicp_resolution_m;
  if (args.vgicp_cell_m > 0) config.vgicp_covariance_cell_m = args.vgicp_cell_m;
  const auto read_done = std::chrono::steady_clock::now();
  auto source_down = registration::VoxelDownsample(*source_points, args.voxel_m, config.num_threads);
  auto target_down = registration::VoxelDownsample(*target_points, args.voxel_m, config.num_threads);
  const size_t source_count = source_down.size(), target_count = target_down.size();
  registration::RegistrationResult r;
  if (config.method == registration::Method::kVgicp) {
    const registration::VoxelizedCloud source(std::move(source_down), config.vgicp_covariance_cell_m,
                                              config.vgicp_resolution_m, config.num_threads);
    const registration::VoxelizedCloud target(std::move(target_down), config.vgicp_covariance_cell_m,
                                              config.vgicp_resolution_m, config.num_threads);
    r = registration::Align(source, target, guess, config);
  } else {
    const registration::PreparedCloud source(std::move(source_down), config.covariance_neighbors, config.num_threads);
    const registration::PreparedCloud target(std::move(target_down), config.covariance_neighbors, config.num_threads);
    r = registration::Align(source, target, guess, config);
  }
  const auto done = std::chrono::steady_clock::now();
  const double seconds = std::chrono::duration<double>(done - read_done).count();

  Eigen::Matrix4d M = Eigen::Matrix4d::Identity();
  M.topLeftCorner<3, 3>() = r.T_target_source.rotation.toRotationMatrix();
  M.topRightCorner<3, 1>() = r.T_target_source.translation;
  std::printf("%s %s: %zu -> %zu and %zu -> %zu points after %.3g m voxels\n", args.method.c_str(),
              r.converged ? "converged" : "did not converge", source_points->size(),
              source_count, target_points->size(), target_count, args.voxel_m);
  std::printf("  %d iterations, %.1f ms (downsampling, covariances and alignment), overlap %.3f, "
              "inliers %.3f, rmse %.4f m, alignability %.3f%s\n",
              r.iterations, 1e3 * seconds, r.overlap, r.inlier_ratio, r.rmse_m, r.alignability,
              r.degenerate ? " (DEGENERATE)" : "");
  for (int row = 0; row < 4; ++row) {
    std::printf("  %12.6f %12.6f %12.6f %12.6f\n", M(row, 0), M(row, 1), M(row, 2), M(row, 3));
  }
  nlohmann::json report = {
      {"source", args.source},       {"target", args.target},
      {"method", args.method},       {"voxel_m", args.voxel_m},
      {"seconds", seconds},          {"align_seconds", r.seconds},
      {"read_seconds", std::chrono::duration<double>(read_done - start).count()},
      {"converged", r.converged},    {"iterations", r.iterations},
      {"inlier_ratio", r.inlier_ratio}, {"overlap", r.overlap},
      {"rmse_m", r.rmse_m},          {"alignability", r.alignability},
      {"degenerate", r.degenerate},
      {"source_points", source_count}, {"target_points", target_count}};
  std::vector<double> T16, info36;
  for (int i = 0; i < 16; ++i) T16.push_back(M(i / 4, i % 4));
  for (int i = 0; i < 36; ++i) info36.push_back(r.information(i / 6, i % 6));
  report["T_target_source"] = T16;
  report["information"] = info36;
  if (!args.truth.empty()) {
    auto truth = io::ReadTransformFile(args.truth);
    if (!truth.ok()) return Fail(std::string(truth.status().message()));
    const Pose3 error = truth->Inverse() * r.T_target_source;
    const double dt = error.translation.norm();
    const double dr = error.rotation.angularDistance(Eigen::Quaterniond::Identity()) * 180.0 / M_PI;
    std::printf("  error against %s: %.4f m, %.4f deg\n", args.truth.c_str(), dt, dr);
    report["translation_error_m"] = dt;
    report["rotation_error_deg"] = dr;
  }
  if (!args.report.empty()) {
    if (auto s = graph::WriteTextFile(args.report, report.dump(2) + "\n"); !s.ok()) {
      return Fail(std::string(s.message()));
    }
  }
  return 0;
}

}  // namespace

void AddRegisterCommand(CLI::App* app, Action* action) {
  auto args = std::make_shared<RegisterArgs>();
  CLI::App* cmd = app->add_subcommand("register", "align SOURCE to TARGET (PCD, PLY or KITTI .bin)");
  cmd->add_option("source", args->source)->required();
  cmd->add_option("target", args->target)->required();
  cmd->add_option("--init", args->init, "initial T_target_source, a 4x4 text matrix");
  cmd->add_option("--truth", args->truth, "true T_target_source, to report the error");
  cmd->add_option("--method", args->method, "point, plane, gicp, or vgicp (GICP against a Gaussian voxel map)")
      ->check(CLI::IsMember({"point", "plane", "gicp", "vgicp"}));
  cmd->add_option("--vgicp-resolution", args->vgicp_resolution_m, "VGICP voxel edge, metres (default 1)")
      ->check(CLI::PositiveNumber);
  cmd->add_option("--vgicp-cell", args->vgicp_cell_m,
                  "VGICP covariance cell, metres: each point's covariance comes from the 3x3x3 cells around it (default 0.5)")
      ->check(CLI::PositiveNumber);
  cmd->add_option("--voxel", args->voxel_m, "downsampling voxel, m (0: none)")
      ->check(CLI::Range(0.0, 100.0));
  cmd->add_option("--max-distance", args->max_distance_m, "correspondence distance, m")
      ->check(CLI::PositiveNumber);
  cmd->add_option("--max-iterations", args->max_iterations)->check(CLI::Range(1, 1000));
  cmd->add_option("--threads", args->threads)->check(CLI::Range(1, 64));
  cmd->add_option("--report", args->report, "write a JSON report");
  cmd->callback([args, action] { *action = [args] { return RunRegister(*args); }; });
}

}  // namespace tether::cli
