#include "server/maps/solve_records.h"

#include "server/maps/pose_views.h"

namespace tether::maps {

using graph::Node;

namespace {

bool PoseMoved(const Pose3& a, const Pose3& b) {
  return (a.translation - b.translation).norm() > 1e-9 || a.rotation.angularDistance(b.rotation) > 1e-9;
}

}  // namespace

solver::OptimizerOptions SolverOptionsFor(const OptimizeOptions& options, InitChoice used, int threads,
                                          int default_max_iterations) {
  solver::OptimizerOptions solver_options;
  solver_options.num_threads = threads;
  solver_options.max_iterations = options.max_iterations > 0 ? options.max_iterations : default_max_iterations;
  solver_options.initialization = used == InitChoice::kChordal    ? solver::Initialization::kChordal
                                  : used == InitChoice::kOdometry ? solver::Initialization::kOdometry
                                                                  : solver::Initialization::kNone;
  solver_options.robust = options.robust;
  solver_options.merge_gate.min_links = options.min_inter_robot_links;
  return solver_options;
}

store::OptimizationRecord RecordOfSolve(const solver::OptimizeSummary& summary, uint64_t revision, InitChoice used,
                                        const OptimizeOptions& options) {
  store::OptimizationRecord record;
  record.revision = revision;
  record.initial_chi2 = summary.initial_chi2;
  record.final_chi2 = summary.final_chi2;
  record.iterations = summary.iterations;
  record.seconds = summary.init_seconds + summary.solve_seconds;
  record.termination = summary.termination;
  record.converged = summary.converged;
  record.nodes = summary.nodes;
  record.edges = summary.edges;
  record.components = summary.components;
  record.initialization = static_cast<int>(used);
  record.robust = static_cast<int>(options.robust);
  record.inlier_chi2 = summary.inlier_chi2;
  record.rejected_edge_ids = summary.rejected_edge_ids;
  record.held_edge_ids = summary.held_edge_ids;
  record.min_inter_robot_links = options.min_inter_robot_links;
  for (const solver::ComponentLink& link : summary.merges) {
    record.merges.push_back({link.trajectories_a, link.trajectories_b, link.edges, link.consistent, link.merged, link.reason});
  }
  return record;
}

SolvedPoses CollectSolved(const graph::PoseGraph& working, const std::vector<Pose3>& before, bool warm,
                          uint64_t revision, const std::map<std::string, bool>& trajectories,
                          const std::map<std::string, Node>& first_node, const std::vector<uint64_t>& held_edge_ids) {
  SolvedPoses out;
  out.solved.reserve(working.nodes.size());
  out.update = std::make_shared<PoseUpdate>();
  out.update->cause = PoseUpdate::Cause::kSolved;
  out.update->solved_revision = revision;
  for (size_t i = 0; i < working.nodes.size(); ++i) {
    const Node& n = working.nodes[i];
    out.solved.emplace(n.id, n.T_map_node);
    out.latest_solved[n.trajectory] = n.id;
    if (!warm || PoseMoved(before[i], n.T_map_node)) {
      out.update->poses.push_back({n.id, n.trajectory, n.stamp_ns, n.T_map_node, true});
    }
  }
  out.update->anchors = Anchors(working, trajectories, first_node, held_edge_ids, [&](uint64_t id) -> const Pose3* {
    auto it = out.solved.find(id);
    return it == out.solved.end() ? nullptr : &it->second;
  });
  return out;
}

}  // namespace tether::maps
