// Maps from poses and scans, all embedded: `bundle` writes a reconstruction bundle from a run and
// a trajectory, `reconstruct` integrates a bundle into a TSDF and writes its mesh.

#include <chrono>
#include <cstdio>
#include <fstream>
#include <string>

#include <nlohmann/json.hpp>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_split.h"
#include "client/commands.h"
#include "client/scan_source.h"
#include "common/eval/trajectory_metrics.h"
#include "common/io/bundle.h"
#include "common/mapping/tsdf_volume.h"

namespace tether::cli {
namespace {

struct BundleArgs {
  std::string source, poses, out;
  bool groundtruth = false;
  double tolerance_s = 1e-3;
};

int RunBundle(const BundleArgs& args) {
  ScanSourceOptions options;
  options.use_wheel_odometry = false;
  auto source = ScanSource::Open(args.source, options);
  if (!source.ok()) return Fail(std::string(source.status().message()));
  if (args.groundtruth == !args.poses.empty()) return Fail("give exactly one of --poses FILE and --groundtruth");
  const std::string poses_path =
      args.groundtruth ? absl::StrCat(args.source, "/groundtruth.tum") : args.poses;
  auto poses = io::LoadTrajectory(poses_path);
  if (!poses.ok()) return Fail(std::string(poses.status().message()));
  // Scan stamps, to associate each scan with its pose.
  io::Trajectory stamps;
  std::vector<SourceScan> scans;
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

struct ReconstructArgs {
  std::string bundle, out, report, tv;
  double voxel = 0.1, trunc = 0.3, min_range = 0.0, max_range = 0.0;
  float min_weight = 1.0f;
  bool space_carving = false;
};

int RunReconstruct(const ReconstructArgs& args) {
  if (!(args.voxel > 0) || !(args.trunc >= args.voxel)) {
    return Fail("--voxel must be > 0 and --trunc at least one voxel");
  }
  mapping::TvConfig tv;
  bool with_tv = false;
  if (!args.tv.empty()) {
    const std::vector<std::string> parts = absl::StrSplit(args.tv, ',');
    try {
      if (parts.size() != 2) throw std::invalid_argument("two values");
      tv.lambda = std::stod(parts[0]);
      tv.iterations = std::stoi(parts[1]);
    } catch (const std::exception&) {
      return Fail("--tv takes LAMBDA,ITERATIONS, e.g. --tv 20,50");
    }
    if (!(tv.lambda > 0) || tv.iterations <= 0) return Fail("--tv needs LAMBDA > 0 and ITERATIONS > 0");
    with_tv = true;
  }
  auto bundle = io::ReadBundle(args.bundle);
  if (!bundle.ok()) return Fail(std::string(bundle.status().message()));
  mapping::TsdfConfig config;
  config.voxel_m = args.voxel;
  config.truncation_m = args.trunc;
  config.space_carving = args.space_carving;
  config.min_range_m = args.min_range;
  config.max_range_m = args.max_range;
  mapping::TsdfVolume volume(config);
  using Clock = std::chrono::steady_clock;
  double read_s = 0, integrate_s = 0;
  for (size_t k = 0; k < bundle->entries.size(); ++k) {
    const auto t0 = Clock::now();
    auto cloud = io::ReadBundleScan(*bundle, k);
    if (!cloud.ok()) return Fail(std::string(cloud.status().message()));
    const auto t1 = Clock::now();
    volume.Integrate(cloud->points, bundle->entries[k].T_map_sensor);
    integrate_s += std::chrono::duration<double>(Clock::now() - t1).count();
    read_s += std::chrono::duration<double>(t1 - t0).count();
  }
  const mapping::TsdfStats stats = volume.Stats();
  const auto t2 = Clock::now();
  if (with_tv) volume.Regularize(tv);
  const double tv_s = std::chrono::duration<double>(Clock::now() - t2).count();
  const auto t3 = Clock::now();
  const io::TriangleMesh mesh = volume.ExtractMesh(args.min_weight);
  const double mesh_s = std::chrono::duration<double>(Clock::now() - t3).count();
  if (auto s = io::WriteMeshPly(args.out, mesh, "tether reconstruct, map frame, metres"); !s.ok()) {
    return Fail(std::string(s.message()));
  }
  const nlohmann::json report = {
      {"bundle", args.bundle},
      {"mesh", args.out},
      {"voxel_m", args.voxel},
      {"truncation_m", args.trunc},
      {"space_carving", args.space_carving},
      {"tv", with_tv ? nlohmann::json{{"lambda", tv.lambda}, {"iterations", tv.iterations}} : nlohmann::json()},
      {"scans", stats.scans},
      {"points", stats.points},
      {"voxel_updates", stats.voxel_updates},
      {"active_voxels", stats.active_voxels},
      {"grid_bytes", stats.memory_bytes},
      {"read_seconds", read_s},
      {"integrate_seconds", integrate_s},
      {"points_per_second", integrate_s > 0 ? stats.points / integrate_s : 0.0},
      {"tv_seconds", tv_s},
      {"mesh_seconds", mesh_s},
      {"vertices", mesh.vertices.size()},
      {"triangles", mesh.faces.size()}};
  if (!args.report.empty()) {
    std::ofstream f(args.report);
    f << report.dump(2) << "\n";
    if (!f) return Fail(absl::StrCat(args.report, ": write failed"));
  }
  std::printf("reconstructed %zu scans (%llu points, %.0f points/s) into %llu voxels (%.1f MB); mesh %s: %zu vertices, %zu triangles\n",
              bundle->entries.size(), static_cast<unsigned long long>(stats.points),
              integrate_s > 0 ? stats.points / integrate_s : 0.0,
              static_cast<unsigned long long>(stats.active_voxels), stats.memory_bytes / 1e6,
              args.out.c_str(), mesh.vertices.size(), mesh.faces.size());
  return 0;
}

}  // namespace

void AddMappingCommands(CLI::App* app, Action* action) {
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
  {
    auto args = std::make_shared<ReconstructArgs>();
    CLI::App* cmd = app->add_subcommand("reconstruct", "TSDF-integrate a bundle and write its marching-cubes mesh");
    cmd->add_option("bundle", args->bundle, "bundle folder (poses.txt, scans/, meta.json)")->required();
    cmd->add_option("--voxel", args->voxel, "voxel edge, metres");
    cmd->add_option("--trunc", args->trunc, "truncation distance, metres");
    cmd->add_flag("--space-carving", args->space_carving, "update the whole ray, erasing what moved away");
    cmd->add_option("--tv", args->tv, "total-variation regularisation LAMBDA,ITERATIONS before meshing");
    cmd->add_option("--min-weight", args->min_weight, "observations a voxel needs to be meshed");
    cmd->add_option("--min-range", args->min_range, "ignore returns closer than this, metres");
    cmd->add_option("--max-range", args->max_range, "ignore returns farther than this, metres (0: all)");
    cmd->add_option("-o,--out", args->out, "mesh PLY to write")->required();
    cmd->add_option("--report", args->report, "JSON report: timings, points/s, voxels, memory");
    cmd->callback([args, action] { *action = [args] { return RunReconstruct(*args); }; });
  }
}

}  // namespace tether::cli
