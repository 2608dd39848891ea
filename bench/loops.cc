// Loop-closure outliers: every .g2o file of a folder, relaxed clean and then with 10 %, 30 %
// and 50 % false loop closures (from the seeded generator in common/graph/synthetic_graph.h),
// robustly. How many a fraction f means (--fraction-of):
//  - edges (default): f times the file's edge count, false loops *added* on top of every edge:
//    a stress far beyond the literature's (MIT: 413 false loops against its 20 true ones, an
//    outlier ratio of 95 %; kitti_00 94 %, CSAIL 82 %);
//  - loop-closures: the outlier ratio among the loop closures, false / (false + true) = f, the
//    convention of the robust pose-graph literature (GNC, Yang et al. 2020; Kimera-RPGO): at
//    50 % as many false loop closures as true ones.
// One JSON line per file and fraction:
//  - "chi2_relative_gap": (chi2 of the file's own edges at the robust solution - clean optimum)
//    / clean optimum: 0 when the outliers changed nothing;
//  - "translation_rmse_vs_clean_m": node positions against the clean solution (same gauge);
//  - "false_rejected" of "false_loops", "true_rejected" of the file's loop edges;
//    "pairwise_rejected" and "prediction_rejected": of all rejected, those the pairwise filter
//    removed and the isolated ones the rest predicted far off, both before GNC;
//  - "seconds": the robust solve (initialisation included); "filter_seconds",
//    "prediction_seconds", "gnc_seconds", "rounds_seconds": its stages (OptimizeSummary), and
//    "final_rounds" how many rounds it took;
// and a "lost_loop_closure" line for each of the file's loop closures rejected and a
// "kept_false_loop_closure" line for each false one kept (up to 20 of each): its chi2 at the
// clean optimum and at the robust solution.
//
// With --filter-multiples M1,M2,..., only the pairwise-consistency filter runs, once per
// spread multiple (PairwiseConsistencyOptions::spread_multiple; 0: the stated bound), one
// "pairwise_filter" line each: the bound it used, false and true loop closures it removed and
// left isolated (with no neighbour to check), and the predicted size of and work for one
// Cholesky factorisation of what it leaves.
//
// Usage: loops [--data DIR] [--only NAME] [--fractions 0.1,0.3,0.5] [--seed S]
//              [--robust gnc|pcm+gnc] [--fraction-of edges|loop-closures]
//              [--filter-multiples 0,5,10,20,40]

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <set>
#include <string>
#include <unordered_set>
#include <vector>

#include <nlohmann/json.hpp>

#include "bench/flags.h"
#include "bench/g2o_files.h"
#include "common/graph/g2o_io.h"
#include "common/graph/synthetic_graph.h"
#include "server/solver/factor_density.h"
#include "server/solver/optimizer.h"
#include "server/solver/pairwise_consistency.h"

namespace fs = std::filesystem;
using namespace tether;

int main(int argc, char** argv) {
  std::string data = "../shared/data/posegraph";
  std::string only;
  std::vector<double> fractions = {0.1, 0.3, 0.5};
  uint64_t seed = 1;
  std::string robust_mode = "pcm+gnc";
  std::string fraction_of = "edges";
  std::vector<double> filter_multiples;  // empty: the whole robust solve
  CLI::App app{"Shared pose-graph benchmarks with seeded false loop closures: the robust solve against the clean optimum"};
  app.add_option("--data", data, "folder of .g2o files and REFERENCE.md");
  app.add_option("--only", only, "only the files whose name contains this");
  app.add_option("--robust", robust_mode)->check(CLI::IsMember({"gnc", "pcm+gnc"}));
  app.add_option("--fraction-of", fraction_of, "false loop closures as a fraction of the edges or of the loop closures")
      ->check(CLI::IsMember({"edges", "loop-closures"}));
  app.add_option("--seed", seed)->check(bench::Whole());
  app.add_option("--fractions", fractions, "comma-separated")->delimiter(',');
  app.add_option("--filter-multiples", filter_multiples,
                 "comma-separated: the pairwise filter alone at these multiples of its bound")
      ->delimiter(',');
  tether::ParseCommandLineOrExit(app, argc, argv);
  const std::vector<fs::path> files = bench::G2oFiles(data, only);
  if (files.empty()) {
    std::fprintf(stderr, "loops: no .g2o files in %s\n", data.c_str());
    return 1;
  }

  int failures = 0;
  for (const fs::path& file : files) {
    auto g2o = bench::ReadBenchmark(file);
    if (!g2o.ok()) {
      std::fprintf(stderr, "loops: %s\n", g2o.status().ToString().c_str());
      ++failures;
      continue;
    }
    solver::OptimizerOptions options;
    options.initialization = solver::Initialization::kChordal;
    options.fixed_ids = g2o->fixed_ids;
    graph::PoseGraph clean = g2o->graph;
    // The filter alone needs no clean optimum.
    auto clean_summary = filter_multiples.empty()
                             ? solver::Optimize(&clean, options)
                             : absl::StatusOr<solver::OptimizeSummary>(solver::OptimizeSummary{});
    if (!clean_summary.ok()) {
      std::fprintf(stderr, "loops: %s: %s\n", file.c_str(),
                   clean_summary.status().ToString().c_str());
      ++failures;
      continue;
    }
    size_t file_loops = 0;
    for (const graph::Edge& e : g2o->graph.edges) file_loops += e.kind == graph::EdgeKind::kLoop;
    for (double fraction : fractions) {
      graph::PoseGraph corrupted = g2o->graph;
      // Edge ids of the file are its line order; the false ones come after.
      const uint64_t first_false = corrupted.edges.size();
      if (fraction_of == "loop-closures" && fraction >= 1.0) {
        std::fprintf(stderr, "loops: an outlier ratio must be below 1\n");
        return 2;
      }
      const double wanted = fraction_of == "edges" ? fraction * static_cast<double>(g2o->graph.edges.size())
                                                   : fraction / (1.0 - fraction) * static_cast<double>(file_loops);
      const auto count = static_cast<size_t>(std::llround(wanted));
      const std::vector<uint64_t> false_ids =
          graph::AddFalseLoopClosures(&corrupted, count, seed, first_false);
      if (!filter_multiples.empty()) {
        for (double multiple : filter_multiples) {
          solver::PairwiseConsistencyOptions filter;
          filter.spread_multiple = multiple;
          const solver::PairwiseConsistencyResult r = solver::CheckPairwiseConsistency(corrupted, filter);
          size_t false_removed = 0;
          for (uint64_t id : r.rejected_edge_ids) false_removed += id >= first_false;
          // What the filter had nothing to check against (left to the prediction and GNC).
          size_t false_isolated = 0;
          for (uint64_t id : r.isolated_edge_ids) false_isolated += id >= first_false;
          // The Cholesky factor of what the filter leaves, the graph GNC relaxes: random
          // long-range false loop closures fill it.
          const std::set<uint64_t> removed(r.rejected_edge_ids.begin(), r.rejected_edge_ids.end());
          const solver::FactorDensity factor =
              solver::PredictFactorDensity(corrupted, [&](const graph::Edge& e) { return !removed.count(e.id); });
          const double block = corrupted.planar() ? 3.0 : 6.0;
          const double factor_entries = static_cast<double>(factor.factor_blocks) * block * block;
          nlohmann::json line = {{"bench", "pairwise_filter"},
                                 {"dataset", file.stem().string()},
                                 {"outlier_fraction", fraction},
                                 {"fraction_of", fraction_of},
                                 {"seed", seed},
                                 {"spread_multiple", multiple},
                                 {"median_ratio", r.median_ratio},
                                 {"bound", r.bound},
                                 {"bound_from_data", r.bound_from_data},
                                 {"file_loop_edges", file_loops},
                                 {"false_loops", false_ids.size()},
                                 {"false_removed", false_removed},
                                 {"true_removed", r.rejected_edge_ids.size() - false_removed},
                                 {"false_isolated", false_isolated},
                                 {"true_isolated", r.isolated_edge_ids.size() - false_isolated},
                                 {"factor_megabytes", factor_entries * sizeof(double) / 1e6},
                                 {"factor_gflop", factor.Flops(block) / 1e9}};
          std::printf("%s\n", line.dump().c_str());
        }
        continue;
      }
      solver::OptimizerOptions robust = options;
      robust.robust = robust_mode == "gnc" ? solver::RobustMode::kGnc : solver::RobustMode::kPcmGnc;
      const auto start = std::chrono::steady_clock::now();
      auto summary = solver::Optimize(&corrupted, robust);
      const double seconds =
          std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
      if (!summary.ok()) {
        std::fprintf(stderr, "loops: %s: %s\n", file.c_str(), summary.status().ToString().c_str());
        ++failures;
        continue;
      }
      // The file's own edges at the robust solution.
      graph::PoseGraph own = corrupted;
      own.edges.resize(g2o->graph.edges.size());
      const double chi2_own = solver::Chi2(own);
      size_t false_rejected = 0, true_rejected = 0;
      for (uint64_t id : summary->rejected_edge_ids) {
        (id >= first_false ? false_rejected : true_rejected) += 1;
      }
      double sum_sq = 0.0;
      for (size_t k = 0; k < clean.nodes.size(); ++k) {
        sum_sq += (corrupted.nodes[k].T_map_node.translation - clean.nodes[k].T_map_node.translation)
                      .squaredNorm();
      }
      nlohmann::json line = {
          {"bench", "loops"},
          {"dataset", file.stem().string()},
          {"robust", robust_mode},
          {"pairwise_rejected", summary->pairwise_rejected},
          {"prediction_rejected", summary->prediction_rejected},
          {"outlier_fraction", fraction},
          {"fraction_of", fraction_of},
          {"seed", seed},
          {"nodes", clean.nodes.size()},
          {"edges", g2o->graph.edges.size()},
          {"file_loop_edges", file_loops},
          {"false_loops", false_ids.size()},
          {"false_rejected", false_rejected},
          {"true_rejected", true_rejected},
          {"clean_chi2", clean_summary->final_chi2},
          {"robust_chi2_own_edges", chi2_own},
          {"chi2_relative_gap", (chi2_own - clean_summary->final_chi2) / clean_summary->final_chi2},
          {"translation_rmse_vs_clean_m", std::sqrt(sum_sq / std::max<size_t>(1, clean.nodes.size()))},
          {"gnc_steps", summary->gnc_steps},
          {"iterations", summary->iterations},
          {"seconds", seconds},
          {"filter_seconds", summary->filter_seconds},
          {"prediction_seconds", summary->prediction_seconds},
          {"gnc_seconds", summary->gnc_seconds},
          {"rounds_seconds", summary->rounds_seconds},
          {"final_rounds", summary->rounds},
          {"clean_seconds", clean_summary->init_seconds + clean_summary->solve_seconds}};
      std::printf("%s\n", line.dump().c_str());
      // Which of the file's loop closures were lost and which false ones were kept (the first 20
      // of each by id): their chi2 at the clean optimum and at the robust solution. A lost one
      // with a large clean chi2 is a loop closure the file itself does not fit; a large robust
      // chi2 at a small clean one is what the gap charges. A kept false one's clean chi2 says how
      // far it is from the truth, its robust chi2 how far the map bent to it.
      std::vector<uint64_t> lost, kept_false;
      const std::unordered_set<uint64_t> rejected(summary->rejected_edge_ids.begin(),
                                                  summary->rejected_edge_ids.end());
      for (uint64_t id : summary->rejected_edge_ids)
        if (id < first_false) lost.push_back(id);
      for (uint64_t id : false_ids)
        if (!rejected.count(id)) kept_false.push_back(id);
      graph::PoseGraph one_clean = clean, one_robust = corrupted;
      const auto print_edges = [&](std::vector<uint64_t> ids, const char* what) {
        std::sort(ids.begin(), ids.end());
        if (ids.size() > 20) ids.resize(20);
        for (uint64_t id : ids) {
          const graph::Edge& e = *std::find_if(corrupted.edges.begin(), corrupted.edges.end(),
                                               [&](const graph::Edge& edge) { return edge.id == id; });
          one_clean.edges.assign(1, e);
          one_robust.edges.assign(1, e);
          nlohmann::json edge_line = {{"bench", what},        {"dataset", file.stem().string()},
                                      {"outlier_fraction", fraction}, {"fraction_of", fraction_of},
                                      {"edge", id},           {"from", e.from_id},
                                      {"to", e.to_id},        {"chi2_clean", solver::Chi2(one_clean)},
                                      {"chi2_robust", solver::Chi2(one_robust)}};
          std::printf("%s\n", edge_line.dump().c_str());
        }
      };
      print_edges(lost, "lost_loop_closure");
      print_edges(kept_false, "kept_false_loop_closure");
      std::fflush(stdout);
    }
  }
  return failures == 0 ? 0 : 1;
}
