// Maps from poses and scans, all embedded: `bundle` writes a reconstruction bundle from a run and
// a trajectory, `occupancy` builds log-odds occupancy maps (2D grid, 3D octree) of a bundle,
// `mesh-eval` and `render` check and draw them. `reconstruct` (the TSDF) is in
// reconstruct_command.cc.

#include <chrono>
#include <cmath>
#include <cstdio>
#include <algorithm>
#include <fstream>
#include <map>
#include <memory>
#include <string>

#include <nlohmann/json.hpp>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_split.h"
#include "cli/commands.h"
#include "common/eval/mesh_metrics.h"
#include "common/eval/plot_png.h"
#include "common/eval/trajectory_metrics.h"
#include "common/graph/g2o_io.h"
#include "common/io/bundle.h"
#include "common/io/scan_source.h"
#include "common/mapping/occupancy_grid.h"
#include "common/mapping/octree_map.h"

namespace tether::cli {
namespace {

struct BundleArgs {
  std::string source, poses, out;
  bool groundtruth = false;
  double tolerance_s = 1e-3;
};

int RunBundle(const BundleArgs& args) {
  io::ScanSourceOptions options;
  options.use_wheel_odometry = false;
  auto source = io::ScanSource::Open(args.source, options);
  if (!source.ok()) return Fail(std::string(source.status().message()));
  if (args.groundtruth == !args.poses.empty()) return Fail("give exactly one of --poses FILE and --groundtruth");
  const std::string poses_path =
      args.groundtruth ? absl::StrCat(args.source, "/groundtruth.tum") : args.poses;
  auto poses = io::LoadTrajectory(poses_path);
  if (!poses.ok()) return Fail(std::string(poses.status().message()));
  // Scan stamps, to associate each scan with its pose.
  io::Trajectory stamps;
  std::vector<io::SourceScan> scans;
  for (size_t k = 0; k < (*source)->size(); ++k) {
    auto scan = (*source)->Read(k);
    if (!scan.ok()) return Fail(std::string(scan.status().message()));
    stamps.push_back({scan->stamp_ns * 1e-9, Pose3::Identity()});
  }
  const eval::Association association = eval::AssociateByStamp(stamps, *poses, args.tolerance_s);
  io::BundleInfo info;
  info.pose_source = args.groundtruth ? "groundtruth" : "given";
  info.trajectories[(*source)->name()] = {(*source)->T_base_sensor(), (*source)->planar()};
  auto writer = io::BundleWriter::Create(args.out, info);
  if (!writer.ok()) return Fail(std::string(writer.status().message()));
  for (const auto& [k, j] : association.pairs) {
    auto scan = (*source)->Read(k);
    if (!scan.ok()) return Fail(std::string(scan.status().message()));
    if (!scan->time_offsets_s.empty()) {
      return Fail(absl::StrCat(args.source, ": points are at their capture time; a bundle holds deskewed scans"));
    }
    io::PointCloud cloud;
    cloud.points = std::move(scan->points);
    io::BundleEntry entry;
    entry.trajectory = (*source)->name();
    entry.scan_id = k;
    entry.stamp_ns = scan->stamp_ns;
    entry.T_map_sensor = (*poses)[j].T_world_body * (*source)->T_base_sensor();
    if (auto s = writer->Add(entry, cloud); !s.ok()) return Fail(std::string(s.message()));
  }
  if (auto s = writer->Finish(); !s.ok()) return Fail(std::string(s.message()));
  std::printf("bundle %s: %zu scans (%zu without a pose within %.3f s)\n", args.out.c_str(), writer->size(),
              association.unmatched, args.tolerance_s);
  return 0;
}

struct OccupancyArgs {
  std::string bundle, out, octomap;
  double resolution = 0.05, octomap_resolution = 0.1, z_min = 0.1, z_max = 2.0, max_range = 30.0;
  mapping::InverseSensorModel model;
};

int RunOccupancy(const OccupancyArgs& args) {
  if (auto s = mapping::ValidateSensorModel(args.model); !s.ok()) return Fail(std::string(s.message()));
  if (!(args.resolution > 0) || !(args.z_max > args.z_min)) return Fail("--resolution must be > 0 and --z-max > --z-min");
  auto bundle = io::ReadBundle(args.bundle);
  if (!bundle.ok()) return Fail(std::string(bundle.status().message()));
  std::unique_ptr<mapping::OctreeMap> octree;
  if (!args.octomap.empty()) {
    auto created = mapping::OctreeMap::Create(args.octomap_resolution, args.model, args.max_range);
    if (!created.ok()) return Fail(std::string(created.status().message()));
    octree = std::move(*created);
  }
  // One grid per trajectory (sensor), fused by adding their evidence.
  std::map<std::string, mapping::OccupancyGrid2d> grids;
  const auto t0 = std::chrono::steady_clock::now();
  size_t points = 0;
  for (size_t k = 0; k < bundle->entries.size(); ++k) {
    const io::BundleEntry& e = bundle->entries[k];
    auto cloud = io::ReadBundleScan(*bundle, k);
    if (!cloud.ok()) return Fail(std::string(cloud.status().message()));
    const Eigen::Vector3d origin = e.T_map_sensor.translation;
    std::vector<Eigen::Vector3d> points_map;
    points_map.reserve(cloud->points.size());
    for (const auto& q : cloud->points) {
      if (args.max_range > 0 && q.cast<double>().norm() > args.max_range) continue;
      points_map.push_back(e.T_map_sensor * q.cast<double>());
    }
    points += points_map.size();
    auto it = grids.try_emplace(e.trajectory, args.resolution, args.model).first;
    it->second.InsertScan3d(origin, points_map, args.z_min, args.z_max);
    if (octree) octree->InsertScan(origin, points_map);
  }
  mapping::OccupancyGrid2d fused(args.resolution, args.model);
  for (const auto& [name, grid] : grids) {
    if (auto s = fused.Fuse(grid); !s.ok()) return Fail(std::string(s.message()));
  }
  const double seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  if (auto s = fused.WriteMapServer(args.out); !s.ok()) return Fail(std::string(s.message()));
  std::printf("occupancy %s.pgm/.yaml: %zu cells observed at %.3g m from %zu scans of %zu trajectories (%zu points, %.2f s)\n",
              args.out.c_str(), fused.ObservedCells(), args.resolution, bundle->entries.size(), grids.size(),
              points, seconds);
  if (octree) {
    if (auto s = octree->WriteBinary(args.octomap); !s.ok()) return Fail(std::string(s.message()));
    const mapping::OctreeStats stats = octree->Stats();
    std::printf("octree %s: %zu leaves (%zu occupied) at %.3g m, %.1f MB\n", args.octomap.c_str(), stats.leaves,
                stats.occupied_leaves, args.octomap_resolution, stats.memory_bytes / 1e6);
  }
  return 0;
}

struct MeshEvalArgs {
  std::string mesh, reference, json, trajectory, truth;
  double voxel = 0.1, max_distance = 1.0;
};

// Accuracy of a mesh against a reference surface (the simulator's world.ply) and completeness
// of the reference within two voxels of it.
int RunMeshEval(const MeshEvalArgs& args) {
  auto mesh = io::ReadMeshPly(args.mesh);
  if (!mesh.ok()) return Fail(std::string(mesh.status().message()));
  auto reference = io::ReadMeshPly(args.reference);
  if (!reference.ok()) return Fail(std::string(reference.status().message()));
  if (mesh->faces.empty()) return Fail(args.mesh + ": the mesh has no triangles");
  if (args.trajectory.empty() != args.truth.empty()) return Fail("give both --trajectory and --truth, or neither");
  if (!args.trajectory.empty()) {
    // The map frame is the pipeline's own: move the mesh into the truth's frame by the rigid
    // alignment of its trajectory to the ground truth (the ATE alignment).
    auto estimate = io::LoadTrajectory(args.trajectory);
    if (!estimate.ok()) return Fail(std::string(estimate.status().message()));
    auto truth = io::LoadTrajectory(args.truth);
    if (!truth.ok()) return Fail(std::string(truth.status().message()));
    auto ate = eval::ComputeAte(*estimate, *truth, eval::AssociateByStamp(*estimate, *truth, 1e-3), {});
    if (!ate.ok()) return Fail(std::string(ate.status().message()));
    for (auto& v : mesh->vertices) v = (ate->T_truth_estimate * v.cast<double>()).cast<float>();
  }
  const eval::MeshProximity near_reference(*reference, args.max_distance);
  std::vector<double> errors;
  size_t beyond = 0;
  for (const auto& v : mesh->vertices) {
    const double d = near_reference.Distance(v.cast<double>());
    if (std::isfinite(d)) errors.push_back(d);
    else ++beyond;
  }
  const eval::Statistics accuracy = eval::Summarize(errors);
  const eval::MeshProximity near_mesh(*mesh, 2 * args.voxel);
  const auto samples = eval::SampleSurface(*reference, 0.0025, 11);
  size_t covered = 0;
  for (const auto& s : samples) covered += std::isfinite(near_mesh.Distance(s)) ? 1 : 0;
  const nlohmann::json line = {{"mesh", args.mesh},
                               {"reference", args.reference},
                               {"vertices", mesh->vertices.size()},
                               {"accuracy_mean_m", accuracy.mean},
                               {"accuracy_median_m", accuracy.median},
                               {"accuracy_p90_m", accuracy.p90},
                               {"vertices_beyond_max_distance", beyond},
                               {"max_distance_m", args.max_distance},
                               {"completeness", samples.empty() ? 0.0 : double(covered) / samples.size()},
                               {"completeness_tolerance_m", 2 * args.voxel}};
  if (!args.json.empty()) {
    std::ofstream f(args.json);
    f << line.dump(2) << "\n";
    if (!f) return Fail(absl::StrCat(args.json, ": write failed"));
  }
  std::printf("mesh %s against %s: vertices %.1f mm from the surface on average (median %.1f, 90%% within %.1f mm, %zu beyond %.2f m); completeness %.1f%% within %.2f m\n",
              args.mesh.c_str(), args.reference.c_str(), accuracy.mean * 1e3, accuracy.median * 1e3,
              accuracy.p90 * 1e3, beyond, args.max_distance,
              samples.empty() ? 0.0 : 100.0 * covered / samples.size(), 2 * args.voxel);
  return 0;
}

struct RenderArgs {
  std::string grid, bundle, graph, out;
  int width = 1600, height = 1200;
};

int RunRender(const RenderArgs& args) {
  auto map = mapping::ReadMapServer(args.grid);
  if (!map.ok()) return Fail(std::string(map.status().message()));
  eval::PlotRaster raster;
  raster.origin = map->origin;
  raster.resolution = map->resolution;
  raster.width = map->width;
  raster.height = map->height;
  raster.gray = map->pixels;
  std::vector<eval::PlotLayer> layers;
  size_t trajectories = 0, loops = 0;
  if (!args.bundle.empty()) {
    auto bundle = io::ReadBundle(args.bundle);
    if (!bundle.ok()) return Fail(std::string(bundle.status().message()));
    std::map<std::string, std::vector<Eigen::Vector2d>> paths;
    for (const auto& e : bundle->entries) paths[e.trajectory].push_back(e.T_map_sensor.translation.head<2>());
    const uint8_t colours[4][3] = {{30, 90, 220}, {0, 150, 70}, {200, 120, 0}, {150, 40, 180}};
    for (const auto& [name, path] : paths) {
      const auto& c = colours[trajectories++ % 4];
      layers.push_back({{path}, c[0], c[1], c[2], 2});
    }
  }
  if (!args.graph.empty()) {
    auto graph = graph::ReadG2oFile(args.graph);
    if (!graph.ok()) return Fail(std::string(graph.status().message()));
    eval::PlotLayer loop_layer{{}, 220, 30, 30, 1};
    for (const graph::Edge& e : graph->graph.edges) {
      if (e.kind == graph::EdgeKind::kOdometry) continue;
      const graph::Node* a = graph->graph.FindNode(e.from_id);
      const graph::Node* b = graph->graph.FindNode(e.to_id);
      if (!a || !b) continue;
      loop_layer.polylines.push_back({a->T_map_node.translation.head<2>(), b->T_map_node.translation.head<2>()});
      ++loops;
    }
    layers.push_back(std::move(loop_layer));
  }
  auto spacing = eval::WriteTopViewPng(args.out, layers, args.width, args.height, &raster);
  if (!spacing.ok()) return Fail(std::string(spacing.status().message()));
  std::printf("rendered %s: %dx%d cells at %.3g m, %zu trajectories, %zu loop closures\n", args.out.c_str(),
              map->width, map->height, map->resolution, trajectories, loops);
  return 0;
}

}  // namespace

void AddMappingCommands(CLI::App* app, Action* action) {
  {
    auto args = std::make_shared<MeshEvalArgs>();
    CLI::App* cmd = app->add_subcommand(
        "mesh-eval", "accuracy and completeness of a mesh against a reference mesh");
    cmd->add_option("mesh", args->mesh, "reconstructed mesh PLY")->required();
    cmd->add_option("--reference", args->reference, "true surface, e.g. the simulator's world.ply")->required();
    cmd->add_option("--voxel", args->voxel, "reconstruction voxel: completeness counts reference points within two");
    cmd->add_option("--max-distance", args->max_distance, "accuracy search radius, metres (vertices farther are counted apart)");
    cmd->add_option("--json", args->json, "write the figures as JSON");
    cmd->add_option("--trajectory", args->trajectory, "the mesh's trajectory (TUM), to align it to --truth");
    cmd->add_option("--truth", args->truth, "ground-truth trajectory (TUM) in the reference's frame");
    cmd->callback([args, action] { *action = [args] { return RunMeshEval(*args); }; });
  }
  {
    auto args = std::make_shared<RenderArgs>();
    CLI::App* cmd = app->add_subcommand(
        "render", "PNG top view of an occupancy grid with the trajectories and loop closures");
    cmd->add_option("grid", args->grid, "map_server YAML (tether occupancy -o STEM writes STEM.yaml)")->required();
    cmd->add_option("--bundle", args->bundle, "draw the bundle's trajectories");
    cmd->add_option("--graph", args->graph, "draw the loop closures of a g2o graph (tether export --format g2o)");
    cmd->add_option("--width", args->width, "pixels")->check(CLI::Range(100, 10000));
    cmd->add_option("--height", args->height, "pixels")->check(CLI::Range(100, 10000));
    cmd->add_option("-o,--out", args->out, "PNG to write")->required();
    cmd->callback([args, action] { *action = [args] { return RunRender(*args); }; });
  }
  {
    auto args = std::make_shared<OccupancyArgs>();
    CLI::App* cmd = app->add_subcommand(
        "occupancy", "log-odds occupancy maps of a bundle: a 2D grid (map_server PGM + YAML) and optionally an OctoMap .bt");
    cmd->add_option("bundle", args->bundle, "bundle folder")->required();
    cmd->add_option("-o,--out", args->out, "2D grid path stem: writes STEM.pgm and STEM.yaml")->required();
    cmd->add_option("--resolution", args->resolution, "2D cell size, metres");
    cmd->add_option("--z-min", args->z_min, "2D grid: lowest map height that counts as an obstacle");
    cmd->add_option("--z-max", args->z_max, "2D grid: highest map height that counts as an obstacle");
    cmd->add_option("--max-range", args->max_range, "ignore returns beyond this, metres (0: all)");
    cmd->add_option("--octomap", args->octomap, "also write a 3D OctoMap binary tree (.bt)");
    cmd->add_option("--octomap-resolution", args->octomap_resolution, "octree leaf size, metres");
    cmd->add_option("--p-free", args->model.p_free, "inverse sensor model: cells a ray crosses");
    cmd->add_option("--p-occ", args->model.p_occupied, "inverse sensor model: the cell a ray ends in");
    cmd->add_option("--prior", args->model.p_prior, "occupancy before any observation");
    cmd->add_option("--clamp-min", args->model.p_clamp_min, "lowest probability a cell keeps");
    cmd->add_option("--clamp-max", args->model.p_clamp_max, "highest probability a cell keeps");
    cmd->callback([args, action] { *action = [args] { return RunOccupancy(*args); }; });
  }
  {
    auto args = std::make_shared<BundleArgs>();
    CLI::App* cmd = app->add_subcommand(
        "bundle", "write a reconstruction bundle from a run folder and a trajectory (TUM/KITTI) or its ground truth");
    cmd->add_option("source", args->source, "run folder (robot_K of `tether simulate`)")->required();
    cmd->add_option("--poses", args->poses, "T_map_base per scan stamp, e.g. `tether replay --out`");
    cmd->add_flag("--groundtruth", args->groundtruth, "use the run's groundtruth.tum");
    cmd->add_option("--tolerance", args->tolerance_s, "stamp association tolerance, seconds");
    cmd->add_option("-o,--out", args->out, "bundle folder to create")->required();
    cmd->callback([args, action] { *action = [args] { return RunBundle(*args); }; });
  }
}

}  // namespace tether::cli
