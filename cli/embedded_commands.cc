#include <chrono>
#include <cstdio>
#include <memory>
#include <unordered_map>

#include <nlohmann/json.hpp>

#include "cli/commands.h"
#include "common/eval/trajectory_metrics.h"
#include "common/graph/g2o_io.h"
#include "common/graph/synthetic_graph.h"
#include "server/solver/optimizer.h"

namespace tether::cli {
namespace {

struct OptimizeArgs {
  std::string input;
  std::string output;
  std::string init = "chordal";
  std::string report;
  bool repair_information = false;
  int max_iterations = 100;
  int threads = 2;
  std::string robust = "none";
};

int RunOptimize(const OptimizeArgs& args) {
  const auto start = std::chrono::steady_clock::now();
  graph::G2oReadOptions read_options;
  read_options.information_policy = args.repair_information ? graph::InformationPolicy::kRepair
                                                            : graph::InformationPolicy::kRefuse;
  auto g2o = graph::ReadG2oFile(args.input, read_options);
  if (!g2o.ok()) return Fail(std::string(g2o.status().message()));
  if (args.init == "file" && g2o->report.nodes_without_vertex > 0) {
    return Fail(args.input + ": " + std::to_string(g2o->report.nodes_without_vertex) +
                " nodes have no VERTEX line, so there is no initial guess to start from; use "
                "--init chordal or --init odometry");
  }
  solver::OptimizerOptions options;
  options.initialization = args.init == "chordal"    ? solver::Initialization::kChordal
                           : args.init == "odometry" ? solver::Initialization::kOdometry
                                                     : solver::Initialization::kNone;
  options.max_iterations = args.max_iterations;
  options.num_threads = args.threads;
  options.fixed_ids = g2o->fixed_ids;
  options.robust = args.robust == "huber"    ? solver::RobustMode::kHuber
                   : args.robust == "cauchy" ? solver::RobustMode::kCauchy
                   : args.robust == "gnc"    ? solver::RobustMode::kGnc
                   : args.robust == "pcm+gnc" ? solver::RobustMode::kPcmGnc
                                             : solver::RobustMode::kNone;
  auto summary = solver::Optimize(&g2o->graph, options);
  if (!summary.ok()) return Fail(std::string(summary.status().message()));
  if (!args.output.empty()) {
    if (auto s = graph::WriteTextFile(args.output, graph::WriteG2o(g2o->graph)); !s.ok()) {
      return Fail(std::string(s.message()));
    }
  }
  const double total_seconds =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  if (g2o->report.repaired_information > 0) {
    std::printf("repaired %zu information matrices that were not positive definite\n",
                g2o->report.repaired_information);
  }
  std::printf(
      "optimised %zu nodes, %zu edges (%d components): chi2 %.6g -> %.6g in %d iterations, "
      "%.3f s solve, %.3f s total, %s\n",
      summary->nodes, summary->edges, summary->components, summary->initial_chi2,
      summary->final_chi2, summary->iterations, summary->solve_seconds, total_seconds,
      summary->converged ? "converged" : summary->termination.c_str());
  if (args.robust != "none") {
    std::printf("robust %s: %zu of the loop-closure edges rejected, inlier chi2 %.6g\n",
                args.robust.c_str(), summary->rejected_edge_ids.size(), summary->inlier_chi2);
  }
  if (!args.report.empty()) {
    nlohmann::json report = {
        {"input", args.input},
        {"nodes", summary->nodes},
        {"edges", summary->edges},
        {"components", summary->components},
        {"init", args.init},
        {"initial_chi2", summary->initial_chi2},
        {"final_chi2", summary->final_chi2},
        {"iterations", summary->iterations},
        {"init_seconds", summary->init_seconds},
        {"solve_seconds", summary->solve_seconds},
        {"total_seconds", total_seconds},
        {"converged", summary->converged},
        {"termination", summary->termination},
        {"duplicate_edges", g2o->report.duplicate_edges},
        {"nodes_without_vertex", g2o->report.nodes_without_vertex},
        {"repaired_information", g2o->report.repaired_information},
        {"robust", args.robust},
    };
    if (args.robust != "none") {
      // Edge ids of a g2o file are their line order; report the node pairs.
      std::unordered_map<uint64_t, const graph::Edge*> by_id;
      for (const graph::Edge& e : g2o->graph.edges) by_id.emplace(e.id, &e);
      nlohmann::json rejected = nlohmann::json::array();
      for (uint64_t id : summary->rejected_edge_ids) {
        rejected.push_back({by_id.at(id)->from_id, by_id.at(id)->to_id});
      }
      report["rejected_edges"] = rejected;
      report["inlier_chi2"] = summary->inlier_chi2;
      report["gnc_steps"] = summary->gnc_steps;
      report["pairwise_rejected"] = summary->pairwise_rejected;
      report["prediction_rejected"] = summary->prediction_rejected;
      report["loop_closure_scale"] = summary->loop_closure_scale;
      report["seconds_by_stage"] = {{"pairwise_filter", summary->filter_seconds},
                                    {"isolated_prediction", summary->prediction_seconds},
                                    {"gnc", summary->gnc_seconds},
                                    {"final_rounds", summary->rounds_seconds}};
      report["final_rounds"] = summary->rounds;
    }
    if (auto s = graph::WriteTextFile(args.report, report.dump(2) + "\n"); !s.ok()) {
      return Fail(std::string(s.message()));
    }
  }
  return 0;
}

struct GenerateArgs {
  std::string shape = "sphere";
  int nodes = 500;
  uint64_t seed = 1;
  double translation_sigma_m = 0.05;
  double rotation_sigma_rad = 0.01;
  std::string output;
  std::string truth;
};

int RunGenerate(const GenerateArgs& args) {
  graph::SyntheticGraphOptions options;
  options.shape = args.shape == "manhattan" ? graph::SyntheticGraphOptions::Shape::kManhattan
                                            : graph::SyntheticGraphOptions::Shape::kSphere;
  options.nodes = args.nodes;
  options.seed = args.seed;
  options.translation_sigma_m = args.translation_sigma_m;
  options.rotation_sigma_rad = args.rotation_sigma_rad;
  const graph::SyntheticGraph synthetic = graph::MakeSyntheticGraph(options);
  if (auto s = graph::WriteTextFile(args.output, graph::WriteG2o(synthetic.graph)); !s.ok()) {
    return Fail(std::string(s.message()));
  }
  if (!args.truth.empty()) {
    if (auto s = graph::WriteTextFile(args.truth, graph::WriteG2o(synthetic.truth)); !s.ok()) {
      return Fail(std::string(s.message()));
    }
  }
  std::printf("wrote %s: %s graph, %zu nodes, %zu edges, seed %llu\n", args.output.c_str(),
              args.shape.c_str(), synthetic.graph.nodes.size(), synthetic.graph.edges.size(),
              static_cast<unsigned long long>(args.seed));
  return 0;
}

struct CompareArgs {
  std::string estimate;
  std::string truth;
  std::string json;
};

int RunCompare(const CompareArgs& args) {
  graph::G2oReadOptions keep;
  keep.information_policy = graph::InformationPolicy::kKeep;  // only the poses matter here
  auto estimate = graph::ReadG2oFile(args.estimate, keep);
  if (!estimate.ok()) return Fail(std::string(estimate.status().message()));
  auto truth = graph::ReadG2oFile(args.truth, keep);
  if (!truth.ok()) return Fail(std::string(truth.status().message()));
  auto error = eval::CompareToTruth(estimate->graph, truth->graph);
  if (!error.ok()) return Fail(std::string(error.status().message()));
  std::printf(
      "%zu nodes matched (%zu unmatched): translation RMSE %.4f m, max %.4f m; rotation RMSE "
      "%.4f deg, max %.4f deg\n",
      error->matched, error->unmatched, error->rmse_translation_m, error->max_translation_m,
      error->rmse_rotation_deg, error->max_rotation_deg);
  if (!args.json.empty()) {
    const nlohmann::json j = {{"matched", error->matched},
                              {"unmatched", error->unmatched},
                              {"rmse_translation_m", error->rmse_translation_m},
                              {"max_translation_m", error->max_translation_m},
                              {"rmse_rotation_deg", error->rmse_rotation_deg},
                              {"max_rotation_deg", error->max_rotation_deg}};
    if (auto s = graph::WriteTextFile(args.json, j.dump(2) + "\n"); !s.ok()) {
      return Fail(std::string(s.message()));
    }
  }
  return 0;
}

}  // namespace

void AddEmbeddedCommands(CLI::App* app, Action* action) {
  auto cmp = std::make_shared<CompareArgs>();
  CLI::App* compare = app->add_subcommand(
      "compare", "pose errors of a g2o estimate against a g2o ground truth (same node ids)");
  compare->add_option("estimate", cmp->estimate)->required();
  compare->add_option("truth", cmp->truth)->required();
  compare->add_option("--json", cmp->json, "also write the figures as JSON");
  compare->callback([cmp, action] { *action = [cmp] { return RunCompare(*cmp); }; });

  auto gen = std::make_shared<GenerateArgs>();
  CLI::App* generate = app->add_subcommand(
      "generate-graph", "write a seeded synthetic pose graph (and its ground truth) as g2o");
  generate->add_option("--shape", gen->shape)->check(CLI::IsMember({"sphere", "manhattan"}));
  generate->add_option("--nodes", gen->nodes)->check(CLI::Range(2, 10000000));
  generate->add_option("--seed", gen->seed);
  generate->add_option("--translation-sigma", gen->translation_sigma_m, "metres")
      ->check(CLI::PositiveNumber);
  generate->add_option("--rotation-sigma", gen->rotation_sigma_rad, "radians")
      ->check(CLI::PositiveNumber);
  generate->add_option("-o,--output", gen->output)->required();
  generate->add_option("--truth", gen->truth, "also write the ground-truth graph");
  generate->callback([gen, action] { *action = [gen] { return RunGenerate(*gen); }; });

  auto args = std::make_shared<OptimizeArgs>();
  CLI::App* cmd = app->add_subcommand("optimize", "relax a g2o pose graph here, no server");
  cmd->add_option("input", args->input, "g2o file (2D or 3D)")->required();
  cmd->add_option("-o,--output", args->output, "write the optimised graph as g2o");
  cmd->add_option("--init", args->init, "initial guess")
      ->check(CLI::IsMember({"chordal", "odometry", "file"}));
  cmd->add_option("--report", args->report, "write a JSON report");
  cmd->add_flag("--repair-information", args->repair_information,
                "project non-positive-definite information matrices to the nearest PD ones");
  cmd->add_option("--max-iterations", args->max_iterations)->check(CLI::Range(1, 10000));
  cmd->add_option("--threads", args->threads)->check(CLI::Range(1, 64));
  cmd->add_option("--robust", args->robust, "robust treatment of loop-closure edges")
      ->check(CLI::IsMember({"none", "huber", "cauchy", "gnc", "pcm+gnc"}));
  cmd->callback([args, action] { *action = [args] { return RunOptimize(*args); }; });
}

}  // namespace tether::cli
