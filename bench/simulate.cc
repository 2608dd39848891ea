// Simulator benchmark: one JSON line per (preset, lidar) with the wall time of a run of
// --scans scans for one robot, points per scan and bytes written.
// Usage: simulate [--scans N] [--threads N] [--out DIR]

#include <chrono>
#include <cstdio>
#include <filesystem>
#include <string>

#include <nlohmann/json.hpp>

#include "bench/flags.h"
#include "common/sim/simulator.h"

namespace fs = std::filesystem;

int main(int argc, char** argv) {
  int scans = 1000, threads = 2;
  std::string out = (fs::temp_directory_path() / "tether-bench-simulate").string();
  CLI::App app{"Simulator throughput: scans and points per second"};
  app.add_option("--scans", scans)->check(tether::bench::Positive());
  app.add_option("--threads", threads)->check(tether::bench::Positive());
  app.add_option("--out", out, "working folder");
  tether::ParseCommandLineOrExit(app, argc, argv);
  for (const char* preset : {"office", "warehouse"}) {
    for (const bool planar : {false, true}) {
      fs::remove_all(out);
      tether::sim::SimulationConfig config;
      config.preset = preset;
      config.lidar = planar ? tether::sim::Default2dLidar() : tether::sim::Default3dLidar();
      config.max_scans = scans;
      config.threads = threads;
      auto summary = tether::sim::Simulate(config, out);
      if (!summary.ok()) {
        std::fprintf(stderr, "simulate: %s\n", summary.status().ToString().c_str());
        return 1;
      }
      uintmax_t bytes = 0;
      for (const auto& e : fs::recursive_directory_iterator(out))
        if (e.is_regular_file()) bytes += e.file_size();
      const auto& robot = summary->robots.front();
      const nlohmann::json line = {
          {"bench", "simulate"},
          {"preset", preset},
          {"lidar", planar ? "2d" : "3d"},
          {"threads", threads},
          {"scans", robot.scans},
          {"points_per_scan", robot.scans ? double(robot.points) / robot.scans : 0.0},
          {"seconds", summary->seconds},
          {"bytes", bytes}};
      std::printf("%s\n", line.dump().c_str());
      std::fflush(stdout);
    }
  }
  fs::remove_all(out);
  return 0;
}
