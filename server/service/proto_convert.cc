#include "server/service/proto_convert.h"

#include <algorithm>

#include <cmath>

#include "absl/strings/str_cat.h"

namespace tether::service {

void ToProto(const store::OptimizationRecord& record, v1::OptimizeSummary* out) {
  out->set_revision(record.revision);
  out->set_initial_chi2(record.initial_chi2);
  out->set_final_chi2(record.final_chi2);
  out->set_iterations(static_cast<uint32_t>(record.iterations));
  out->set_seconds(record.seconds);
  out->set_termination(record.termination);
  out->set_converged(record.converged);
  out->set_nodes(record.nodes);
  out->set_edges(record.edges);
  out->set_components(static_cast<uint32_t>(record.components));
  out->set_initialization(static_cast<v1::Initialization>(record.initialization));
  out->set_robust(static_cast<v1::RobustMode>(record.robust));
  out->mutable_rejected_edge_ids()->Add(record.rejected_edge_ids.begin(),
                                        record.rejected_edge_ids.end());
  out->set_inlier_chi2(record.inlier_chi2);
  out->mutable_held_edge_ids()->Add(record.held_edge_ids.begin(), record.held_edge_ids.end());
  for (const auto& m : record.merges) {
    v1::Merge* merge = out->add_merges();
    for (const std::string& t : m.trajectories_a) merge->add_trajectories_a(t);
    for (const std::string& t : m.trajectories_b) merge->add_trajectories_b(t);
    merge->set_edges(m.edges);
    merge->set_consistent(m.consistent);
    merge->set_merged(m.merged);
    merge->set_reason(m.reason);
  }
}

void ToProto(const maps::MapSummary& summary, v1::MapInfo* out) {
  out->set_name(summary.name);
  out->set_revision(summary.revision);
  out->set_node_count(summary.node_count);
  out->set_edge_count(summary.edge_count);
  for (const auto& t : summary.trajectories) {
    auto* info = out->add_trajectories();
    info->set_name(t.name);
    info->set_planar(t.planar);
    info->set_node_count(t.node_count);
  }
  out->set_optimized_revision(summary.last_optimization.revision);
  if (summary.last_optimization.revision != 0) {
    ToProto(summary.last_optimization, out->mutable_last_optimization());
  }
  v1::LiveRelaxation* live = out->mutable_settings()->mutable_live();
  live->set_enabled(summary.live.enabled);
  live->set_robust(static_cast<v1::RobustMode>(summary.live.robust));
  live->set_max_iterations(static_cast<uint32_t>(summary.live.max_iterations));
  live->set_min_inter_robot_links(static_cast<uint32_t>(summary.live.min_inter_robot_links));
}

void ToProto(const maps::PoseRecord& pose, v1::PoseEntry* out) {
  out->set_id(pose.id);
  out->set_trajectory(pose.trajectory);
  out->set_stamp_ns(pose.stamp_ns);
  out->set_optimized(pose.optimized);
  ToProto(pose.T_map_node, out->mutable_t_map_node());
}

void ToProto(const maps::TrajectoryAnchor& anchor, v1::TrajectoryAnchor* out) {
  out->set_trajectory(anchor.trajectory);
  ToProto(anchor.T_map_odom, out->mutable_t_map_odom());
  for (const std::string& name : anchor.linked) out->add_linked(name);
}

void ToProto(const maps::PoseUpdate& update, v1::PoseUpdate* out) {
  switch (update.cause) {
    case maps::PoseUpdate::Cause::kComposed: out->set_cause(v1::PoseUpdate::CAUSE_COMPOSED); break;
    case maps::PoseUpdate::Cause::kSolved: out->set_cause(v1::PoseUpdate::CAUSE_SOLVED); break;
    case maps::PoseUpdate::Cause::kSnapshot: out->set_cause(v1::PoseUpdate::CAUSE_SNAPSHOT); break;
  }
  out->set_sequence(update.sequence);
  out->set_map_revision(update.map_revision);
  out->set_solved_revision(update.solved_revision);
  out->mutable_poses()->Reserve(static_cast<int>(update.poses.size()));
  for (const maps::PoseRecord& p : update.poses) ToProto(p, out->add_poses());
  for (const maps::TrajectoryAnchor& a : update.anchors) ToProto(a, out->add_anchors());
}

absl::StatusOr<maps::LiveSettings> FromProto(const v1::LiveRelaxation& live) {
  if (!v1::RobustMode_IsValid(live.robust())) {
    return absl::InvalidArgumentError(absl::StrCat("live relaxation: unknown robust mode ", live.robust()));
  }
  maps::LiveSettings out;
  out.enabled = live.enabled();
  out.robust = live.robust();
  out.max_iterations = static_cast<int>(std::min<uint32_t>(live.max_iterations(), 100000));
  out.min_inter_robot_links =
      live.min_inter_robot_links() == 0 ? 3 : static_cast<int>(std::min<uint32_t>(live.min_inter_robot_links(), 1000));
  return out;
}

}  // namespace tether::service
