// Correctness of inter-robot closures on a simulated multi-robot run: every edge of a relaxed
// graph (g2o, from `tether export --backend --format g2o`) that joins two robots is compared
// with the true relative pose of its keyframes (node id = hash24(trajectory) << 40 | scan
// index, the scan's ground truth in the world frame). One JSON line: links, correct ones
// (within 0.3 m and 3 deg), and the median error.
// Usage: inter_robot_links --graph G.g2o --truth NAME=groundtruth.tum [--truth NAME=...]

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <map>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "bench/flags.h"
#include "common/io/trajectory_io.h"
#include "frontend/engine/frontend_engine.h"
#include "server/graph/g2o_io.h"

using namespace tether;

int main(int argc, char** argv) {
  std::string graph_path;
  std::map<uint64_t, std::pair<std::string, io::Trajectory>> robots;  // by node-id high bits
  std::vector<std::pair<std::string, std::string>> truth_files;  // robot name, TUM file
  std::vector<std::string> truth_flags;
  CLI::App app{"Inter-robot links of a relaxed multi-robot graph against the robots' ground truth"};
  app.add_option("--graph", graph_path, "relaxed graph (g2o)")->required();
  app.add_option("--truth", truth_flags, "NAME=groundtruth.tum, once per robot")
      ->required()
      ->take_all()
      ->check(CLI::Validator(
          [](std::string& value) {
            return value.find('=') == std::string::npos ? "takes NAME=FILE, not " + value : std::string();
          },
          "NAME=FILE"));
  tether::ParseCommandLineOrExit(app, argc, argv);
  for (const std::string& value : truth_flags) {
    const size_t eq = value.find('=');
    truth_files.emplace_back(value.substr(0, eq), value.substr(eq + 1));
  }
  for (const auto& [name, file] : truth_files) {
    auto truth = io::LoadTrajectory(file);
    if (!truth.ok()) {
      std::fprintf(stderr, "inter_robot_links: %s\n", truth.status().ToString().c_str());
      return 1;
    }
    robots[frontend::NodeIdFor(name, 0) >> 40] = {name, std::move(*truth)};
  }
  auto g2o = graph::ReadG2oFile(graph_path);
  if (!g2o.ok()) {
    std::fprintf(stderr, "inter_robot_links: %s\n", g2o.status().ToString().c_str());
    return 1;
  }
  constexpr uint64_t kScanBits = (uint64_t{1} << 40) - 1;
  const auto truth_of = [&](uint64_t id, Pose3* T) {
    auto it = robots.find(id >> 40);
    if (it == robots.end() || (id & kScanBits) >= it->second.second.size()) return false;
    *T = it->second.second[id & kScanBits].T_world_body;
    return true;
  };
  std::vector<double> errors;
  size_t correct = 0;
  for (const graph::Edge& e : g2o->graph.edges) {
    if ((e.from_id >> 40) == (e.to_id >> 40)) continue;
    Pose3 a, b;
    if (!truth_of(e.from_id, &a) || !truth_of(e.to_id, &b)) continue;
    const Pose3 error = (a.Inverse() * b).Inverse() * e.T_from_to;
    const double t = error.translation.norm();
    const double r = error.rotation.angularDistance(Eigen::Quaterniond::Identity()) * 180.0 / M_PI;
    errors.push_back(t);
    correct += (t <= 0.3 && r <= 3.0) ? 1 : 0;
  }
  std::sort(errors.begin(), errors.end());
  const nlohmann::json line = {{"bench", "inter_robot_links"},
                               {"links", errors.size()},
                               {"correct", correct},
                               {"median_error_m", errors.empty() ? 0.0 : errors[errors.size() / 2]}};
  std::printf("%s\n", line.dump().c_str());
  return 0;
}
