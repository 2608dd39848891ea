// Registration benchmark: for each shared cloud pair with ground truth, each method and each
// voxel size, the whole pipeline (voxel downsampling, k-d trees, covariances or normals,
// alignment from identity) is run --runs times; one JSON line with p50/p95 milliseconds and
// the translation/rotation error against the pair's truth.
// When built with PCL, PCL 1.13's ICP, point-to-plane ICP and GICP run in the same process on
// the same clouds with the same voxel size, correspondence distance and iteration cap
// (--pcl-runs times; "pcl_p50_ms" and "speedup_vs_pcl" in the same line). Each is run once
// more before the timed runs, untimed. VGICP's line is compared with PCL's GICP.
// Usage: registration [--data DIR] [--runs N] [--pcl-runs N] [--threads N] [--method gicp|vgicp|plane|point]
//                     [--vgicp-resolution M]

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "bench/flags.h"
#include "common/io/point_cloud_io.h"
#include "common/io/trajectory_io.h"
#include "frontend/registration/registration.h"
#ifdef TETHER_WITH_PCL_BASELINES
#include "bench/pcl_baselines.h"
#endif

using namespace tether;

namespace {

std::vector<Eigen::Vector3d> Load(const std::string& path) {
  auto cloud = io::ReadPointCloud(path);
  if (!cloud.ok()) {
    std::fprintf(stderr, "registration: %s\n", std::string(cloud.status().message()).c_str());
    std::exit(2);
  }
  std::vector<Eigen::Vector3d> points;
  for (const auto& p : cloud->points) points.push_back(p.cast<double>());
  return points;
}

double Percentile(std::vector<double> v, double q) {
  std::sort(v.begin(), v.end());
  return v[std::min(v.size() - 1, static_cast<size_t>(q * (v.size() - 1) + 0.5))];
}

}  // namespace

int main(int argc, char** argv) {
  std::string data = "../shared/data/clouds";
  int runs = 10, pcl_runs = 3, threads = 2;
  std::string only_method;  // empty: every method
  double vgicp_resolution_m = registration::RegistrationConfig{}.vgicp_resolution_m;
  int vgicp_neighbours = registration::RegistrationConfig{}.vgicp_neighbours;
  CLI::App app{"Registration of the shared cloud pairs against their ground-truth transforms, with PCL's as baselines"};
  app.add_option("--data", data, "folder of the cloud pairs");
  app.add_option("--runs", runs)->check(bench::Positive());
  app.add_option("--threads", threads)->check(bench::Positive());
  app.add_option("--pcl-runs", pcl_runs, "0: no PCL baselines")->check(bench::Whole());
  app.add_option("--method", only_method, "only this method (default: every one)")
      ->check(CLI::IsMember({"gicp", "vgicp", "plane", "point"}));
  app.add_option("--vgicp-resolution", vgicp_resolution_m)->check(CLI::PositiveNumber);
  app.add_option("--vgicp-neighbours", vgicp_neighbours)->check(CLI::IsMember(std::vector<int>{1, 7}));
  tether::ParseCommandLineOrExit(app, argc, argv);
  struct Pair {
    const char *name, *source, *target, *truth;
  };
  const Pair pairs[] = {
      {"small_gicp", "small_gicp/source.ply", "small_gicp/target.ply", "small_gicp/T_target_source.txt"},
      {"fast_gicp", "fast_gicp/251371071.pcd", "fast_gicp/251370668.pcd", "fast_gicp/relative.txt"}};
  const std::pair<registration::Method, const char*> methods[] = {
      {registration::Method::kGicp, "gicp"},
      {registration::Method::kVgicp, "vgicp"},
      {registration::Method::kPointToPlane, "plane"},
      {registration::Method::kPointToPoint, "point"}};
  for (const Pair& pair : pairs) {
    const auto source = Load(data + "/" + pair.source);
    const auto target = Load(data + "/" + pair.target);
    auto truth_file = io::ReadTransformFile(data + "/" + pair.truth);
    if (!truth_file.ok()) {
      std::fprintf(stderr, "registration: %s\n", std::string(truth_file.status().message()).c_str());
      return 2;
    }
    const Pose3 truth = *truth_file;
    for (double voxel : {0.25, 0.2}) {
      for (const auto& [method, method_name] : methods) {
        if (!only_method.empty() && only_method != method_name) continue;
        registration::RegistrationConfig config;
        config.method = method;
        config.num_threads = threads;
        config.vgicp_resolution_m = vgicp_resolution_m;
        config.vgicp_neighbours = vgicp_neighbours;
        // Whole pipeline per run, and its stages: downsampling both clouds, preparing both
        // (search index, covariances and normals), aligning.
        std::vector<double> ms, downsample_ms, prepare_ms;
        registration::RegistrationResult r;
        size_t source_points = 0, target_points = 0;
        const auto since = [](std::chrono::steady_clock::time_point t0) {
          return 1e3 * std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
        };
        // Run -1 warms up (page faults, worker threads) and is not counted, as for PCL below.
        for (int k = -1; k < runs; ++k) {
          if (k == 0) ms.clear(), downsample_ms.clear(), prepare_ms.clear();
          const auto start = std::chrono::steady_clock::now();
          auto source_down = registration::VoxelDownsample(source, voxel, threads);
          auto target_down = registration::VoxelDownsample(target, voxel, threads);
          downsample_ms.push_back(since(start));
          const auto prepare_start = std::chrono::steady_clock::now();
          source_points = source_down.size();
          target_points = target_down.size();
          if (method == registration::Method::kVgicp) {
            const registration::VoxelizedCloud s(std::move(source_down), config.vgicp_covariance_cell_m,
                                                 config.vgicp_resolution_m, threads);
            const registration::VoxelizedCloud t(std::move(target_down), config.vgicp_covariance_cell_m,
                                                 config.vgicp_resolution_m, threads);
            prepare_ms.push_back(since(prepare_start));
            r = registration::Align(s, t, Pose3::Identity(), config);
          } else {
            const registration::PreparedCloud s(std::move(source_down), config.covariance_neighbors, threads);
            const registration::PreparedCloud t(std::move(target_down), config.covariance_neighbors, threads);
            prepare_ms.push_back(since(prepare_start));
            r = registration::Align(s, t, Pose3::Identity(), config);
          }
          ms.push_back(since(start));
        }
        const Pose3 error = truth.Inverse() * r.T_target_source;
        nlohmann::json line = {
            {"bench", "registration"}, {"pair", pair.name}, {"method", method_name},
            {"voxel_m", voxel}, {"max_correspondence_m", config.max_correspondence_m},
            {"vgicp_resolution_m", config.vgicp_resolution_m},
            {"threads", threads}, {"runs", runs},
            {"p50_ms", Percentile(ms, 0.5)}, {"p95_ms", Percentile(ms, 0.95)},
            {"downsample_p50_ms", Percentile(downsample_ms, 0.5)},
            {"prepare_p50_ms", Percentile(prepare_ms, 0.5)}, {"align_ms", 1e3 * r.seconds},
            {"input_points", {source.size(), target.size()}},
            {"downsampled_points", {source_points, target_points}}, {"iterations", r.iterations}, {"converged", r.converged},
            {"translation_error_m", error.translation.norm()},
            {"rotation_error_deg", error.rotation.angularDistance(Eigen::Quaterniond::Identity()) * 180.0 / M_PI},
            {"overlap", r.overlap}, {"alignability", r.alignability}};
#ifdef TETHER_WITH_PCL_BASELINES
        if (pcl_runs > 0) {
        std::vector<double> pcl_ms;
        bench::PclRun pcl_run;
        for (int k = -1; k < pcl_runs; ++k) {
          if (k == 0) pcl_ms.clear();
          // VGICP is measured against PCL's GICP.
          pcl_run = bench::RunPcl(method == registration::Method::kVgicp ? "gicp" : method_name, source, target, voxel, config.max_correspondence_m,
                                  config.max_iterations);
          pcl_ms.push_back(1e3 * pcl_run.seconds);
        }
        const Pose3 pcl_T{Eigen::Quaterniond(Eigen::Matrix3d(pcl_run.T_target_source.topLeftCorner<3, 3>())).normalized(),
                          pcl_run.T_target_source.topRightCorner<3, 1>()};
        const Pose3 pcl_error = truth.Inverse() * pcl_T;
        line["pcl_p50_ms"] = Percentile(pcl_ms, 0.5);
        line["pcl_runs"] = pcl_runs;
        line["pcl_converged"] = pcl_run.converged;
        line["pcl_translation_error_m"] = pcl_error.translation.norm();
        line["pcl_rotation_error_deg"] =
            pcl_error.rotation.angularDistance(Eigen::Quaterniond::Identity()) * 180.0 / M_PI;
        line["speedup_vs_pcl"] = Percentile(pcl_ms, 0.5) / Percentile(ms, 0.5);
        }
#endif
        std::printf("%s\n", line.dump().c_str());
        std::fflush(stdout);
      }
    }
  }
  return 0;
}
