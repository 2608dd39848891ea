// tether-reconstruct: TSDF-integrates a reconstruction bundle on OpenVDB and writes its
// marching-cubes mesh. `tether reconstruct` runs it (see client/reconstruct_command.h); it takes
// the same arguments. Exit code 0 on success, 1 on an error (one line on stderr), 2 on bad usage.

#include <chrono>
#include <cstdio>
#include <fstream>
#include <stdexcept>
#include <string>
#include <vector>

#include <CLI/CLI.hpp>
#include <nlohmann/json.hpp>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_split.h"
#include "cli/reconstruct_command.h"
#include "common/command_line.h"
#include "common/io/bundle.h"
#include "common/io/mesh_io.h"
#include "common/mapping/tsdf_volume.h"

namespace tether::cli {
namespace {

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
}  // namespace tether::cli

int main(int argc, char** argv) {
  CLI::App app{"tether-reconstruct: TSDF-integrate a bundle and write its marching-cubes mesh"};
  tether::cli::ReconstructArgs args;
  tether::cli::AddReconstructOptions(&app, &args);
  tether::ParseCommandLineOrExit(app, argc, argv);
  return tether::cli::RunReconstruct(args);
}
