// TSDF reconstruction benchmark on a simulated run with ground-truth poses: one JSON line per
// (voxel, total variation on/off) with integration speed (points/s), the grids' memory, the
// process's peak RSS, and the mesh against the simulator's world:
//   accuracy      distance of mesh vertices to the true surface (mean, median, p90), exact;
//   completeness  share of points sampled over every world surface (one per 25 cm^2) within two
//                 voxels of the mesh; completeness_observed counts only the samples the scans
//                 saw (a scan point within one voxel), since no pipeline meshes the outside of
//                 the walls or the tops of shelves above the sensor.
// Then one line per occupancy grid ("bench": "occupancy"), from the same 3D run (obstacles
// between 0.1 and 2.0 m) and from a 2D LiDAR run of the same route: every cell the grid calls
// free or occupied against the world rasterised at that height (a cell is occupied when a box
// or pillar meets it), as a confusion matrix, the share of occupied cells within one cell of a
// true obstacle (a wall face falls on a cell boundary half of the time), and seconds.
// Usage: reconstruct [--preset office] [--seed 3] [--scans 300] [--voxels 0.1,0.05] [--tv 20,50]
//                    [--grid 0.05] [--out DIR]

#include <sys/resource.h>

#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <string>
#include <unordered_set>

#include <nlohmann/json.hpp>

#include "bench/flags.h"
#include "common/eval/mesh_metrics.h"
#include "common/io/ply_io.h"
#include "common/io/trajectory_io.h"
#include "common/mapping/occupancy_grid.h"
#include "common/mapping/tsdf_volume.h"
#include "common/sim/scenario.h"
#include "common/sim/simulator.h"
#include "common/voxel_key.h"

namespace fs = std::filesystem;
using namespace tether;

namespace {

uint64_t CellKey(const Eigen::Vector3d& p, double cell) {
  const Eigen::Vector3i c = (p / cell).array().floor().cast<int>();
  return PackVoxelKey(c.x(), c.y(), c.z());
}

struct Run {
  std::vector<io::PointCloud> clouds;
  std::vector<Pose3> T_world_sensor;
};

// A simulated robot's scans and ground-truth sensor poses.
bool LoadRun(const fs::path& robot, const Pose3& T_base_sensor, Run* run) {
  auto truth = io::LoadTrajectory((robot / "groundtruth.tum").string());
  if (!truth.ok()) {
    std::fprintf(stderr, "reconstruct: %s\n", truth.status().ToString().c_str());
    return false;
  }
  std::vector<fs::path> files;
  for (const auto& e : fs::directory_iterator(robot / "scans")) files.push_back(e.path());
  std::sort(files.begin(), files.end());
  if (files.size() != truth->size()) {
    std::fprintf(stderr, "reconstruct: %zu scans for %zu ground-truth poses\n", files.size(), truth->size());
    return false;
  }
  for (size_t k = 0; k < files.size(); ++k) {
    auto cloud = io::ReadPly(files[k].string());
    if (!cloud.ok()) return false;
    run->clouds.push_back(std::move(*cloud));
    run->T_world_sensor.push_back((*truth)[k].T_world_body * T_base_sensor);
  }
  return true;
}

// The grid against the rasterised world between z_lo and z_hi.
nlohmann::json EvaluateGrid(const mapping::OccupancyGrid2d& grid, const sim::World& world, double z_lo,
                            double z_hi) {
  Eigen::Vector2i lo, hi;
  size_t counts[2][2] = {{0, 0}, {0, 0}};  // [grid occupied][truth occupied]
  size_t occupied_near_truth = 0, unknown = 0;
  if (grid.Bounds(&lo, &hi)) {
    const double r = grid.resolution();
    const auto truth_at = [&](int x, int y) {
      const Eigen::Vector2d c0 = Eigen::Vector2d(x, y) * r;
      return world.Occupied(c0, c0 + Eigen::Vector2d(r, r), z_lo, z_hi);
    };
    for (int x = lo.x(); x <= hi.x(); ++x) {
      for (int y = lo.y(); y <= hi.y(); ++y) {
        if (!grid.Observed({x, y})) continue;
        const mapping::CellState state = grid.StateAt({x, y});
        if (state == mapping::CellState::kUnknown) {
          ++unknown;
          continue;
        }
        const bool occupied = state == mapping::CellState::kOccupied;
        const bool truth = truth_at(x, y);
        ++counts[occupied][truth];
        if (occupied) {
          bool near = truth;
          for (int dx = -1; dx <= 1 && !near; ++dx)
            for (int dy = -1; dy <= 1 && !near; ++dy) near = truth_at(x + dx, y + dy);
          occupied_near_truth += near;
        }
      }
    }
  }
  const size_t known = counts[0][0] + counts[0][1] + counts[1][0] + counts[1][1];
  const size_t grid_occupied = counts[1][0] + counts[1][1];
  return {{"cells_known", known},
          {"cells_observed_undecided", unknown},
          {"free_truly_free", counts[0][0]},
          {"free_truly_occupied", counts[0][1]},
          {"occupied_truly_free", counts[1][0]},
          {"occupied_truly_occupied", counts[1][1]},
          {"cell_accuracy", known ? double(counts[0][0] + counts[1][1]) / known : 0.0},
          {"occupied_within_one_cell", grid_occupied ? double(occupied_near_truth) / grid_occupied : 0.0},
          {"free_precision", counts[0][0] + counts[0][1] ? double(counts[0][0]) / (counts[0][0] + counts[0][1]) : 0.0}};
}

long PeakRssKb() {
  rusage usage{};
  getrusage(RUSAGE_SELF, &usage);
  return usage.ru_maxrss;
}

}  // namespace

int main(int argc, char** argv) {
  std::string preset = "office";
  std::vector<double> voxels = {0.1, 0.05}, tv_values = {20, 50};
  double grid_resolution = 0.05;
  uint64_t seed = 3;
  int scans = 300;
  std::string out = (fs::temp_directory_path() / "tether-bench-reconstruct").string();
  CLI::App app{"TSDF reconstruction and occupancy maps of a simulated run against its world"};
  app.add_option("--preset", preset, "simulated world");
  app.add_option("--seed", seed)->check(bench::Whole());
  app.add_option("--scans", scans)->check(bench::Positive());
  app.add_option("--voxels", voxels, "comma-separated TSDF voxel edges (m)")->delimiter(',');
  app.add_option("--tv", tv_values, "the total-variation smoothing's LAMBDA,ITERATIONS")->delimiter(',')->expected(2);
  app.add_option("--grid", grid_resolution, "occupancy grid resolution (m)")->check(CLI::PositiveNumber);
  app.add_option("--out", out, "working folder");
  tether::ParseCommandLineOrExit(app, argc, argv);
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
  Run run;
  if (!LoadRun(fs::path(summary->robots.front().folder), config.lidar.T_base_sensor, &run)) return 1;
  const std::vector<io::PointCloud>& clouds = run.clouds;
  const std::vector<Eigen::Vector3d> samples = eval::SampleSurface(world.Mesh(), 0.0025, 11);
  for (const double voxel : voxels) {
    // Which world samples the scans saw: a scan point within one voxel.
    std::unordered_set<uint64_t> seen;
    for (size_t k = 0; k < clouds.size(); ++k) {
      const Pose3& T = run.T_world_sensor[k];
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
        volume.Integrate(clouds[k].points, run.T_world_sensor[k]);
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
  // Occupancy grids: the 3D run sliced between 0.1 and 2.0 m, then a 2D LiDAR run.
  const auto grid_line = [&](const Run& r, const char* lidar, double z_lo, double z_hi, bool planar) {
    mapping::OccupancyGrid2d grid(grid_resolution, mapping::InverseSensorModel{});
    const auto t0 = std::chrono::steady_clock::now();
    size_t points = 0;
    for (size_t k = 0; k < r.clouds.size(); ++k) {
      std::vector<Eigen::Vector3d> points_map;
      for (const auto& p : r.clouds[k].points) points_map.push_back(r.T_world_sensor[k] * p.cast<double>());
      points += points_map.size();
      const Eigen::Vector3d origin = r.T_world_sensor[k].translation;
      // A planar scan's slab is the scan plane itself.
      grid.InsertScan3d(origin, points_map, planar ? origin.z() - 0.05 : z_lo, planar ? origin.z() + 0.05 : z_hi);
    }
    const double seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    nlohmann::json line = {{"bench", "occupancy"}, {"preset", preset}, {"seed", seed}, {"lidar", lidar},
                           {"scans", r.clouds.size()}, {"points", points}, {"resolution_m", grid_resolution},
                           {"seconds", seconds}, {"points_per_second", points / seconds}};
    const double eval_lo = planar ? r.T_world_sensor.front().translation.z() - 0.01 : z_lo;
    const double eval_hi = planar ? r.T_world_sensor.front().translation.z() + 0.01 : z_hi;
    line.update(EvaluateGrid(grid, world, eval_lo, eval_hi));
    std::printf("%s\n", line.dump().c_str());
    std::fflush(stdout);
  };
  grid_line(run, "3d", 0.1, 2.0, false);
  fs::remove_all(out);
  sim::SimulationConfig planar_config = config;
  planar_config.lidar = sim::Default2dLidar();
  auto planar_summary = sim::Simulate(planar_config, out);
  if (!planar_summary.ok()) return 1;
  Run planar_run;
  if (!LoadRun(fs::path(planar_summary->robots.front().folder), planar_config.lidar.T_base_sensor, &planar_run)) {
    return 1;
  }
  grid_line(planar_run, "2d", 0.0, 0.0, true);
  fs::remove_all(out);
  return 0;
}
