// `tether simulate`: seeded LiDAR runs with ground truth.

#include <cstdio>
#include <memory>

#include "cli/commands.h"
#include "common/sim/simulator.h"

namespace tether::cli {
namespace {

struct SimulateArgs {
  std::string preset = "office";
  uint64_t seed = 1;
  int robots = 1;
  std::string lidar = "3d";
  int max_scans = 0;
  int threads = 2;
  double speed = 1.0;
  int moving = 0;
  int beams = 0;  // 3D rings; 0: the default sensor's 16
  bool raw_scans = false;
  std::string output;
};

int RunSimulate(const SimulateArgs& args) {
  sim::SimulationConfig config;
  config.preset = args.preset;
  config.seed = args.seed;
  config.robots = args.robots;
  config.lidar = args.lidar == "2d" ? sim::Default2dLidar() : sim::Default3dLidar();
  if (args.beams > 0 && args.lidar == "3d") config.lidar.beams = args.beams;
  config.lidar.motion_compensated = !args.raw_scans;
  config.max_scans = args.max_scans;
  config.threads = args.threads;
  config.speed_m_per_s = args.speed;
  config.moving_objects = args.moving;
  auto summary = sim::Simulate(config, args.output);
  if (!summary.ok()) return Fail(std::string(summary.status().message()));
  size_t scans = 0, points = 0;
  for (const auto& r : summary->robots) {
    std::printf("%s: %d scans, %.1f points per scan, %.1f m driven, odometry drift %.2f m at the end\n",
                r.folder.c_str(), r.scans, r.scans ? double(r.points) / r.scans : 0.0,
                r.path_length_m, r.odometry_final_error_m);
    scans += r.scans;
    points += r.points;
  }
  std::printf("simulated %s (%s LiDAR, seed %llu): %zu scans, %zu points in %.2f s; world mesh %s/world.ply\n",
              args.preset.c_str(), args.lidar.c_str(), static_cast<unsigned long long>(args.seed),
              scans, points, summary->seconds, args.output.c_str());
  return 0;
}

}  // namespace

void AddSimulateCommand(CLI::App* app, Action* action) {
  auto args = std::make_shared<SimulateArgs>();
  CLI::App* cmd = app->add_subcommand("simulate", "seeded LiDAR runs in procedural indoor worlds");
  cmd->add_option("--preset", args->preset)->check(CLI::IsMember({"office", "warehouse", "corridor"}));
  cmd->add_option("--seed", args->seed);
  cmd->add_option("--robots", args->robots)->check(CLI::Range(1, 16));
  cmd->add_option("--lidar", args->lidar)->check(CLI::IsMember({"2d", "3d"}));
  cmd->add_option("--max-scans", args->max_scans, "per robot; 0: the whole route")
      ->check(CLI::Range(0, 1000000));
  cmd->add_option("--beams", args->beams, "3D LiDAR rings (default 16; 64 gives ~60k points)")
      ->check(CLI::Range(2, 256));
  cmd->add_flag("--raw-scans", args->raw_scans,
                "3D points in the sensor frame at their capture time (distorted by the motion; "
                "each point's time is in the PLY) instead of deskewed to the scan's start");
  cmd->add_option("--threads", args->threads)->check(CLI::Range(1, 64));
  cmd->add_option("--speed", args->speed, "m/s")->check(CLI::Range(0.1, 5.0));
  cmd->add_option("--moving", args->moving, "people walking through the scene")
      ->check(CLI::Range(0, 100));
  cmd->add_option("-o,--output", args->output, "output folder")->required();
  cmd->callback([args, action] { *action = [args] { return RunSimulate(*args); }; });
}

}  // namespace tether::cli
