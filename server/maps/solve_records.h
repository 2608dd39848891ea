#pragma once
// A solve as a map asks for it and as the map keeps it: the request's options (how to start,
// how many iterations, how robustly, when robots' maps merge), the solver's options they
// become, the record the store keeps of the result, and the solved poses with the update for
// the pose watchers.

#include <cstdint>
#include <map>
#include <memory>
#include <string>
#include <unordered_map>
#include <vector>

#include "common/graph/pose_graph.h"
#include "server/maps/pose_watch.h"
#include "server/solver/optimizer.h"
#include "server/store/sqlite_store.h"

namespace tether::maps {

// Mirrors tether.v1.Initialization.
enum class InitChoice : int {
  kDefault = 0,  // chordal for a map never optimised, else warm start
  kWarmStart = 1,
  kOdometry = 2,
  kChordal = 3,
  kInitialGuess = 4,
};

struct OptimizeOptions {
  InitChoice initialization = InitChoice::kDefault;
  int max_iterations = 0;  // 0: the manager's default
  solver::RobustMode robust = solver::RobustMode::kNone;
  // Mutually consistent inter-robot edges needed before two groups of trajectories merge;
  // 1: every inter-robot edge counts at once (merge_gate.h).
  int min_inter_robot_links = 3;
};

// The solver's options for a solve asked with `options`, started as `used` says.
solver::OptimizerOptions SolverOptionsFor(const OptimizeOptions& options, InitChoice used, int threads,
                                          int default_max_iterations);

// What the store keeps of a solve of revision `revision`.
store::OptimizationRecord RecordOfSolve(const solver::OptimizeSummary& summary, uint64_t revision, InitChoice used,
                                        const OptimizeOptions& options);

// The solved poses of `working`, each trajectory's latest solved node, and the update for the
// watchers: every pose after a cold start, those that moved after a warm one, every anchor.
struct SolvedPoses {
  std::unordered_map<uint64_t, Pose3> solved;
  std::unordered_map<std::string, uint64_t> latest_solved;
  std::shared_ptr<PoseUpdate> update;
};
SolvedPoses CollectSolved(const graph::PoseGraph& working, const std::vector<Pose3>& before, bool warm,
                          uint64_t revision, const std::map<std::string, bool>& trajectories,
                          const std::map<std::string, graph::Node>& first_node,
                          const std::vector<uint64_t>& held_edge_ids);

}  // namespace tether::maps
