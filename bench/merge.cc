// Pose-graph-level merges: each .g2o benchmark of a folder split into two robots at its median
// node (graph::SplitIntoTwoRobots: the odometry across the split dropped, the second robot's
// initial poses moved by a random rigid transform, the loop closures across the split become
// its only links), with 0 %, 30 % and 50 % extra false inter-robot links (as a share of the true
// ones; random measurements as certain as the true links), relaxed with the merge gate and GNC
// from the default chordal start (`--robust`: pcm+gnc, the default, or gnc). One JSON line per
// file and fraction:
//  - "merged", "consistent" (the gate's largest mutually consistent set), "false_held",
//    "false_accepted" (false links the gate let through), "false_kept" (of those, what GNC kept
//    in the solution), "false_merge": merged although fewer than 3 true links agreed;
//  - "translation_rmse_vs_clean_m": node positions against the unsplit file's own optimum
//    (robot a's first node is the gauge of both), the cost of not knowing the second frame;
//  - "seconds": gate + solve.
// Usage: merge [--data DIR] [--only NAME] [--fractions 0,0.3,0.5] [--seed S] [--robust pcm+gnc|gnc]

#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <random>
#include <set>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "bench/flags.h"
#include "bench/g2o_files.h"
#include "common/graph/g2o_io.h"
#include "common/graph/synthetic_graph.h"
#include "server/solver/optimizer.h"

namespace fs = std::filesystem;
using namespace tether;

namespace {

Pose3 RandomFrame(std::mt19937_64* rng, bool planar) {
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  if (planar) return PoseFromPlanar(50 * u(*rng), 50 * u(*rng), M_PI * u(*rng));
  return Pose3{Eigen::Quaterniond(u(*rng), u(*rng), u(*rng), u(*rng)).normalized(),
               Eigen::Vector3d(50 * u(*rng), 50 * u(*rng), 50 * u(*rng))};
}

}  // namespace

int main(int argc, char** argv) {
  std::string data = "../shared/data/posegraph", only, robust_mode = "pcm+gnc";
  std::vector<double> fractions = {0.0, 0.3, 0.5};
  uint64_t seed = 1;
  CLI::App app{"Shared pose-graph benchmarks split into two robots' maps and merged by inter-robot links"};
  app.add_option("--data", data, "folder of .g2o files and REFERENCE.md");
  app.add_option("--only", only, "only the files whose name contains this");
  app.add_option("--seed", seed)->check(bench::Whole());
  app.add_option("--robust", robust_mode)->check(CLI::IsMember({"gnc", "pcm+gnc"}));
  app.add_option("--fractions", fractions, "comma-separated fractions of false links")->delimiter(',');
  tether::ParseCommandLineOrExit(app, argc, argv);
  const std::vector<fs::path> files = bench::G2oFiles(data, only);
  if (files.empty()) {
    std::fprintf(stderr, "merge: no .g2o files in %s\n", data.c_str());
    return 1;
  }
  int failures = 0;
  for (const fs::path& file : files) {
    auto g2o = bench::ReadBenchmark(file);
    if (!g2o.ok()) {
      std::fprintf(stderr, "merge: %s\n", g2o.status().ToString().c_str());
      ++failures;
      continue;
    }
    solver::OptimizerOptions options;
    options.initialization = solver::Initialization::kChordal;
    graph::PoseGraph clean = g2o->graph;
    if (!solver::Optimize(&clean, options).ok()) {
      ++failures;
      continue;
    }
    std::mt19937_64 rng(seed);
    const bool planar = g2o->graph.nodes.front().planar;
    for (double fraction : fractions) {
      graph::PoseGraph split = g2o->graph;
      const std::vector<uint64_t> links = graph::SplitIntoTwoRobots(&split, RandomFrame(&rng, planar), "a", "b");
      std::vector<uint64_t> a_nodes, b_nodes;
      for (const auto& n : split.nodes) (n.trajectory == "a" ? a_nodes : b_nodes).push_back(n.id);
      const uint64_t first_false = 1ull << 40;
      const auto count = static_cast<size_t>(std::llround(fraction * links.size()));
      std::uniform_int_distribution<size_t> pick_a(0, a_nodes.size() - 1), pick_b(0, b_nodes.size() - 1);
      std::uniform_real_distribution<double> u(-1.0, 1.0);
      for (size_t k = 0; k < count && !links.empty(); ++k) {
        graph::Edge e = *std::find_if(split.edges.begin(), split.edges.end(),
                                      [&](const graph::Edge& x) { return x.id == links[k % links.size()]; });
        e.id = first_false + k;
        e.from_id = a_nodes[pick_a(rng)];
        e.to_id = b_nodes[pick_b(rng)];
        e.T_from_to = planar ? PoseFromPlanar(5 * u(rng), 5 * u(rng), M_PI * u(rng))
                             : Pose3{Eigen::Quaterniond(u(rng), u(rng), u(rng), u(rng)).normalized(),
                                     Eigen::Vector3d(5 * u(rng), 5 * u(rng), 5 * u(rng))};
        split.edges.push_back(e);
      }
      solver::OptimizerOptions robust = options;
      robust.robust = robust_mode == "gnc" ? solver::RobustMode::kGnc : solver::RobustMode::kPcmGnc;
      const auto start = std::chrono::steady_clock::now();
      auto summary = solver::Optimize(&split, robust);
      const double seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
      if (!summary.ok()) {
        std::fprintf(stderr, "merge: %s: %s\n", file.c_str(), summary.status().ToString().c_str());
        ++failures;
        continue;
      }
      const bool merged = !summary->merges.empty() && summary->merges.front().merged;
      const std::set<uint64_t> held(summary->held_edge_ids.begin(), summary->held_edge_ids.end());
      size_t false_held = 0;
      for (size_t k = 0; k < count; ++k) false_held += held.count(first_false + k);
      const size_t false_accepted = merged ? count - false_held : 0;
      size_t false_gnc_rejected = 0;
      for (uint64_t id : summary->rejected_edge_ids) false_gnc_rejected += id >= first_false ? 1 : 0;
      const size_t consistent = summary->merges.empty() ? 0 : summary->merges.front().consistent;
      const bool false_merge = merged && consistent - false_accepted < 3;
      double sum_sq = 0.0;
      for (size_t k = 0; k < clean.nodes.size(); ++k) {
        sum_sq += (split.nodes[k].T_map_node.translation - clean.nodes[k].T_map_node.translation).squaredNorm();
      }
      const nlohmann::json line = {
          {"bench", "merge"},
          {"dataset", file.stem().string()},
          {"robust", robust_mode},
          {"false_fraction", fraction},
          {"seed", seed},
          {"nodes", clean.nodes.size()},
          {"true_links", links.size()},
          {"false_links", count},
          {"merged", merged},
          {"consistent", consistent},
          {"reason", summary->merges.empty() ? "no links" : summary->merges.front().reason},
          {"false_held", false_held},
          {"false_accepted", false_accepted},
          {"false_kept", false_accepted - std::min(false_accepted, false_gnc_rejected)},
          {"false_merge", false_merge},
          {"true_held", held.size() - false_held},
          {"gnc_rejected", summary->rejected_edge_ids.size()},
          {"translation_rmse_vs_clean_m", std::sqrt(sum_sq / clean.nodes.size())},
          {"seconds", seconds}};
      std::printf("%s\n", line.dump().c_str());
      std::fflush(stdout);
    }
  }
  return failures == 0 ? 0 : 1;
}
