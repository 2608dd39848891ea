// Pose-graph benchmark: for every .g2o file in a folder, one JSON line per objective.
//  - "isotropic": each edge's information replaced by SE-Sync's isotropic weights, so the final
//    chi2 is the SE-Sync objective F and can be compared to the certified optimum F* that
//    REFERENCE.md in the same folder lists: "relative_gap" = (F(x) - F*) / F* with F evaluated
//    exactly at the solution x; "chi2_relative_gap" uses the chi2 instead (equal to F in 3D,
//    equal to first order in 2D, where the wrapped angle replaces the chordal distance);
//  - "file": the file's own information matrices (repairing non-positive-definite ones), the
//    objective g2o and Ceres' example minimise.
// Times are wall-clock seconds of this process; "total_seconds" covers parse, init and solve.
//
// Usage: posegraph [--data DIR] [--only NAME] [--objective isotropic|file|both]
//                  [--init chordal|odometry|file] [--threads N] [--function-tolerance T]
// With TETHER_BENCH_SOLVER_REPORT set, Ceres' full report of each solve goes to stderr.

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <map>
#include <optional>
#include <regex>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "bench/flags.h"
#include "bench/g2o_files.h"
#include "common/graph/g2o_io.h"
#include "common/graph/information.h"
#include "server/solver/optimizer.h"

namespace fs = std::filesystem;
using namespace tether;

namespace {

double Seconds(std::chrono::steady_clock::time_point since) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - since).count();
}

// Reads the certified optima table of REFERENCE.md: "| file.g2o | poses | edges | published |
// F* recomputed |".
std::map<std::string, double> ReadReferenceOptima(const fs::path& reference) {
  std::map<std::string, double> optima;
  std::ifstream in(reference);
  std::string line;
  const std::regex row(R"(^\|\s*([A-Za-z0-9_\-]+)\.g2o\s*\|[^|]*\|[^|]*\|[^|]*\|\s*([0-9.eE+\-]+)\s*\|)");
  while (std::getline(in, line)) {
    std::smatch m;
    if (std::regex_search(line, m, row)) optima[m[1]] = std::stod(m[2]);
  }
  return optima;
}

// The SE-Sync objective F evaluated exactly at the graph's poses, for a graph whose information
// was replaced by SubstituteIsotropicInformation (tau = Omega(0,0); kappa = Omega_rot / 8 in 3D,
// / 2 in 2D):  F = sum kappa ||R_j - R_i R_ij||_F^2 + tau ||t_j - t_i - R_i t_ij||^2.
double SeSyncObjective(const graph::PoseGraph& g) {
  double F = 0.0;
  for (const graph::Edge& e : g.edges) {
    const Pose3& a = g.nodes[g.node_index.at(e.from_id)].T_map_node;
    const Pose3& b = g.nodes[g.node_index.at(e.to_id)].T_map_node;
    const double tau = e.information(0, 0);
    const int last = static_cast<int>(e.information.rows()) - 1;
    const double kappa = e.information(last, last) / (e.planar ? 2.0 : 8.0);
    const Eigen::Matrix3d Ra = a.rotation.toRotationMatrix();
    const Eigen::Matrix3d R_err =
        b.rotation.toRotationMatrix() - Ra * e.T_from_to.rotation.toRotationMatrix();
    // Planar rotations embed in SO(3) with a unit z row/column that cancels in R_err.
    F += kappa * R_err.squaredNorm();
    F += tau * (b.translation - a.translation - Ra * e.T_from_to.translation).squaredNorm();
  }
  return F;
}

}  // namespace

int main(int argc, char** argv) {
  std::string data_dir = "../shared/data/posegraph";
  std::string only, objective = "both", init = "chordal";
  int threads = 2;
  double function_tolerance = solver::OptimizerOptions().function_tolerance;
  CLI::App app{"Shared pose-graph benchmarks against their certified optima: time, cost and gap per file"};
  app.add_option("--data", data_dir, "folder of .g2o files and REFERENCE.md");
  app.add_option("--only", only, "only the files whose name contains this");
  app.add_option("--objective", objective, "the file's information, isotropic, or both")
      ->check(CLI::IsMember({"both", "file", "isotropic"}));
  app.add_option("--init", init, "initial poses")->check(CLI::IsMember({"chordal", "odometry", "file"}));
  app.add_option("--threads", threads)->check(bench::Positive());
  app.add_option("--function-tolerance", function_tolerance)->check(CLI::PositiveNumber);
  tether::ParseCommandLineOrExit(app, argc, argv);
  if (!fs::is_directory(data_dir)) {
    std::fprintf(stderr, "posegraph: data folder %s not found\n", data_dir.c_str());
    return 2;
  }
  const auto optima = ReadReferenceOptima(fs::path(data_dir) / "REFERENCE.md");
  const std::vector<fs::path> files = bench::G2oFiles(data_dir, only);
  solver::OptimizerOptions options;
  options.num_threads = threads;
  options.function_tolerance = function_tolerance;
  options.keep_solver_report = std::getenv("TETHER_BENCH_SOLVER_REPORT") != nullptr;
  options.initialization = init == "odometry" ? solver::Initialization::kOdometry
                           : init == "file"   ? solver::Initialization::kNone
                                              : solver::Initialization::kChordal;
  std::vector<std::string> objectives;
  if (objective == "both" || objective == "isotropic") objectives.push_back("isotropic");
  if (objective == "both" || objective == "file") objectives.push_back("file");

  int failures = 0;
  for (const fs::path& file : files) {
    for (const std::string& obj : objectives) {
      const auto start = std::chrono::steady_clock::now();
      graph::G2oReadOptions read_options;
      read_options.information_policy = obj == "isotropic" ? graph::InformationPolicy::kKeep
                                                           : graph::InformationPolicy::kRepair;
      auto g2o = graph::ReadG2oFile(file.string(), read_options);
      if (!g2o.ok()) {
        std::fprintf(stderr, "posegraph: %s\n", g2o.status().ToString().c_str());
        ++failures;
        continue;
      }
      if (obj == "isotropic") graph::SubstituteIsotropicInformation(&g2o->graph);
      const double read_seconds = Seconds(start);
      auto run_options = options;
      // Files without vertices have no initial guess to start from.
      if (init == "file" && g2o->report.nodes_without_vertex > 0) {
        run_options.initialization = solver::Initialization::kOdometry;
      }
      run_options.fixed_ids = g2o->fixed_ids;
      auto summary = solver::Optimize(&g2o->graph, run_options);
      if (!summary.ok()) {
        std::fprintf(stderr, "posegraph: %s: %s\n", file.c_str(),
                     summary.status().ToString().c_str());
        ++failures;
        continue;
      }
      nlohmann::json line = {
          {"bench", "posegraph"},
          {"dataset", file.stem().string()},
          {"objective", obj},
          {"nodes", summary->nodes},
          {"edges", summary->edges},
          {"init", init == "file" && run_options.initialization != options.initialization
                       ? "odometry"
                       : init},
          {"threads", threads},
          {"iterations", summary->iterations},
          {"read_seconds", read_seconds},
          {"init_seconds", summary->init_seconds},
          {"solve_seconds", summary->solve_seconds},
          {"total_seconds", Seconds(start)},
          {"initial_chi2", summary->initial_chi2},
          {"final_chi2", summary->final_chi2},
          {"converged", summary->converged},
          {"repaired_information", g2o->report.repaired_information},
      };
      if (obj == "isotropic") {
        auto it = optima.find(file.stem().string());
        if (it != optima.end()) {
          const double F = SeSyncObjective(g2o->graph);
          line["reference_F"] = it->second;
          line["sesync_F"] = F;
          line["relative_gap"] = (F - it->second) / it->second;
          line["chi2_relative_gap"] = (summary->final_chi2 - it->second) / it->second;
        }
      }
      if (options.keep_solver_report) std::fprintf(stderr, "%s\n", summary->solver_report.c_str());
      std::printf("%s\n", line.dump().c_str());
      std::fflush(stdout);
    }
  }
  return failures == 0 ? 0 : 1;
}
