// TSDF reconstruction benchmark on a simulated run with ground-truth poses: one JSON line per
// (voxel, total variation on/off) with integration speed (points/s), the grids' memory, the
// process's peak RSS, and the mesh against the simulator's world:
//   accuracy      distance of mesh vertices to the true surface (mean, median, p90), exact;
//   completeness  share of points sampled over every world surface (one per 25 cm^2) within two
//                 voxels of the mesh; completeness_observed counts only the samples the scans
//                 saw (a scan point within one voxel), since no pipeline meshes the outside of
//                 the walls or the tops of shelves above the sensor.
// Usage: reconstruct [--preset office] [--seed 3] [--scans 300] [--voxels 0.1,0.05] [--tv 20,50]
//                    [--out DIR]

#include <sys/resource.h>

#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <string>
#include <unordered_set>

#include <nlohmann/json.hpp>

#include "absl/strings/str_split.h"
#include "common/eval/mesh_metrics.h"
#include "common/io/ply_io.h"
#include "common/io/trajectory_io.h"
#include "common/mapping/tsdf_volume.h"
#include "common/sim/scenario.h"
#include "common/sim/simulator.h"

namespace fs = std::filesystem;
using namespace tether;

namespace {

uint64_t CellKey(const Eigen::Vector3d& p, double cell) {
  const Eigen::Vector3i c = (p / cell).array().floor().cast<int>();
  return (uint64_t(c.x() + (1 << 20)) & 0x1FFFFF) | ((uint64_t(c.y() + (1 << 20)) & 0x1FFFFF) << 21) |
         ((uint64_t(c.z() + (1 << 20)) & 0x1FFFFF) << 42);
}

long PeakRssKb() {
  rusage usage{};
  getrusage(RUSAGE_SELF, &usage);
  return usage.ru_maxrss;
}

}  // namespace

int main(int argc, char** argv) {
  std::string preset = "office", voxels_arg = "0.1,0.05", tv_arg = "20,50";
  uint64_t seed = 3;
  int scans = 300;
  std::string out = (fs::temp_directory_path() / "tether-bench-reconstruct").string();
  for (int i = 1; i + 1 < argc; i += 2) {
    const std::string arg = argv[i];
    if (arg == "--preset") preset = argv[i + 1];
    else if (arg == "--seed") seed = std::stoull(argv[i + 1]);
    else if (arg == "--scans") scans = std::stoi(argv[i + 1]);
    else if (arg == "--voxels") voxels_arg = argv[i + 1];
    else if (arg == "--tv") tv_arg = argv[i + 1];
    else if (arg == "--out") out = argv[i + 1];
    else {
      std::fprintf(stderr, "reconstruct: unknown argument %s\n", arg.c_str());
      return 2;
    }
  }
  fs::remove_all(out);
  sim::SimulationConfig config;
  config.preset = preset;
  config.seed = seed;
  config.max_scans = scans;
  auto summary = sim::Simulate(config, out);
  if (!summary.ok()) {
    std::fprintf(stderr, "reconstruct: %s\n", summary.status().ToString().c_str());
    return 1;
  }
  auto scenario = sim::MakeScenario(preset, seed, config.robots);
  if (!scenario.ok()) return 1;
  const sim::World& world = scenario->world;
  const fs::path robot = fs::path(summary->robots.front().folder);
  auto truth = io::LoadTrajectory((robot / "groundtruth.tum").string());
  if (!truth.ok()) {
    std::fprintf(stderr, "reconstruct: %s\n", truth.status().ToString().c_str());
    return 1;
  }
  const Pose3 T_base_sensor = config.lidar.T_base_sensor;
  std::vector<fs::path> files;
  for (const auto& e : fs::directory_iterator(robot / "scans")) files.push_back(e.path());
  std::sort(files.begin(), files.end());
  if (files.size() != truth->size()) {
    std::fprintf(stderr, "reconstruct: %zu scans for %zu ground-truth poses\n", files.size(), truth->size());
    return 1;
  }
  std::vector<io::PointCloud> clouds;
  for (const auto& f : files) {
    auto cloud = io::ReadPly(f.string());
    if (!cloud.ok()) return 1;
    clouds.push_back(std::move(*cloud));
  }
  const std::vector<Eigen::Vector3d> samples = eval::SampleSurface(world.Mesh(), 0.0025, 11);
  std::vector<double> tv_values;
  for (const auto& part : absl::StrSplit(tv_arg, ',')) tv_values.push_back(std::stod(std::string(part)));
  for (const auto& voxel_text : absl::StrSplit(voxels_arg, ',')) {
    const double voxel = std::stod(std::string(voxel_text));
    // Which world samples the scans saw: a scan point within one voxel.
    std::unordered_set<uint64_t> seen;
    for (size_t k = 0; k < clouds.size(); ++k) {
      const Pose3 T = (*truth)[k].T_world_body * T_base_sensor;
      for (const auto& p : clouds[k].points) seen.insert(CellKey(T * p.cast<double>(), voxel));
    }
    std::vector<bool> observed(samples.size(), false);
    size_t observed_count = 0;
    for (size_t i = 0; i < samples.size(); ++i) {
      for (int dx = -1; dx <= 1 && !observed[i]; ++dx)
        for (int dy = -1; dy <= 1 && !observed[i]; ++dy)
          for (int dz = -1; dz <= 1 && !observed[i]; ++dz)
            if (seen.count(CellKey(samples[i] + voxel * Eigen::Vector3d(dx, dy, dz), voxel))) observed[i] = true;
      observed_count += observed[i];
    }
    for (const bool with_tv : {false, true}) {
      mapping::TsdfConfig tsdf;
      tsdf.voxel_m = voxel;
      tsdf.truncation_m = 3 * voxel;
      mapping::TsdfVolume volume(tsdf);
      const auto t0 = std::chrono::steady_clock::now();
      for (size_t k = 0; k < clouds.size(); ++k) {
        volume.Integrate(clouds[k].points, (*truth)[k].T_world_body * T_base_sensor);
      }
      const double integrate_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
      const mapping::TsdfStats stats = volume.Stats();
      mapping::TvConfig tv;
      if (with_tv) {
        tv.lambda = tv_values.at(0);
        tv.iterations = static_cast<int>(tv_values.at(1));
      }
      const auto t1 = std::chrono::steady_clock::now();
      if (with_tv) volume.Regularize(tv);
      const double tv_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t1).count();
      const auto t2 = std::chrono::steady_clock::now();
      const io::TriangleMesh mesh = volume.ExtractMesh();
      const double mesh_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t2).count();
      std::vector<double> errors;
      errors.reserve(mesh.vertices.size());
      for (const auto& v : mesh.vertices) errors.push_back(world.SurfaceDistance(v.cast<double>()));
      const eval::Statistics accuracy = eval::Summarize(errors);
      const eval::MeshProximity near_mesh(mesh, 2 * voxel);
      size_t covered = 0, covered_observed = 0;
      for (size_t i = 0; i < samples.size(); ++i) {
        if (std::isfinite(near_mesh.Distance(samples[i]))) {
          ++covered;
          covered_observed += observed[i];
        }
      }
      const nlohmann::json line = {
          {"bench", "reconstruct"},
          {"preset", preset},
          {"seed", seed},
          {"scans", clouds.size()},
          {"voxel_m", voxel},
          {"truncation_m", tsdf.truncation_m},
          {"tv", with_tv ? nlohmann::json{{"lambda", tv.lambda}, {"iterations", tv.iterations}} : nlohmann::json(false)},
          {"points", stats.points},
          {"integrate_seconds", integrate_s},
          {"points_per_second", stats.points / integrate_s},
          {"tv_seconds", tv_s},
          {"mesh_seconds", mesh_s},
          {"active_voxels", stats.active_voxels},
          {"grid_megabytes", stats.memory_bytes / 1e6},
          {"peak_rss_megabytes", PeakRssKb() / 1024.0},
          {"vertices", mesh.vertices.size()},
          {"triangles", mesh.faces.size()},
          {"accuracy_mean_m", accuracy.mean},
          {"accuracy_median_m", accuracy.median},
          {"accuracy_p90_m", accuracy.p90},
          {"completeness", double(covered) / samples.size()},
          {"completeness_observed", observed_count ? double(covered_observed) / observed_count : 0.0},
          {"world_samples", samples.size()},
          {"observed_samples", observed_count}};
      std::printf("%s\n", line.dump().c_str());
      std::fflush(stdout);
    }
  }
  fs::remove_all(out);
  return 0;
}
