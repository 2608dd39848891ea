#include "common/eval/trajectory_error.h"

#include <algorithm>
#include <cmath>

#include <Eigen/Geometry>

namespace tether::graph {

absl::StatusOr<TrajectoryError> CompareToTruth(const PoseGraph& estimate, const PoseGraph& truth) {
  std::vector<const Node*> est, gt;
  TrajectoryError error;
  for (const Node& n : estimate.nodes) {
    if (const Node* t = truth.FindNode(n.id)) {
      est.push_back(&n);
      gt.push_back(t);
    } else {
      ++error.unmatched;
    }
  }
  if (est.size() < 3) {
    return absl::InvalidArgumentError("fewer than 3 nodes match the ground truth by id");
  }
  error.matched = est.size();
  Eigen::Matrix3Xd src(3, est.size()), dst(3, est.size());
  for (size_t i = 0; i < est.size(); ++i) {
    src.col(i) = est[i]->T_map_node.translation;
    dst.col(i) = gt[i]->T_map_node.translation;
  }
  const Eigen::Matrix4d align = Eigen::umeyama(src, dst, /*with_scaling=*/false);
  Pose3 T_truth_estimate{Eigen::Quaterniond(Eigen::Matrix3d(align.topLeftCorner<3, 3>())),
                         align.topRightCorner<3, 1>()};
  T_truth_estimate.rotation.normalize();
  double sum_t = 0.0, sum_r = 0.0;
  for (size_t i = 0; i < est.size(); ++i) {
    const Pose3 aligned = T_truth_estimate * est[i]->T_map_node;
    const double dt = (aligned.translation - gt[i]->T_map_node.translation).norm();
    const double dr =
        aligned.rotation.angularDistance(gt[i]->T_map_node.rotation) * 180.0 / M_PI;
    sum_t += dt * dt;
    sum_r += dr * dr;
    error.max_translation_m = std::max(error.max_translation_m, dt);
    error.max_rotation_deg = std::max(error.max_rotation_deg, dr);
  }
  error.rmse_translation_m = std::sqrt(sum_t / est.size());
  error.rmse_rotation_deg = std::sqrt(sum_r / est.size());
  return error;
}

EdgeConsistency EdgeNees(const PoseGraph& graph,
                         const std::unordered_map<uint64_t, Pose3>& true_T_map_node) {
  EdgeConsistency out;
  std::vector<double> nees;
  bool planar = false;
  for (const Edge& e : graph.edges) {
    if (e.kind == EdgeKind::kPrior) continue;
    auto from = true_T_map_node.find(e.from_id), to = true_T_map_node.find(e.to_id);
    if (from == true_T_map_node.end() || to == true_T_map_node.end()) continue;
    // g2o's error: the measurement's inverse composed with the true relative pose.
    const Pose3 delta = e.T_from_to.Inverse() * (from->second.Inverse() * to->second);
    Eigen::VectorXd error;
    if (e.planar) {
      const Eigen::Vector3d xyt = PlanarFromPose(delta);
      error = xyt;
      planar = true;
    } else {
      error = G2oSe3Error(delta);
    }
    if (e.information.rows() != error.size()) continue;
    nees.push_back(error.dot(e.information * error));
  }
  out.edges = nees.size();
  out.dof = planar ? 3 : 6;
  if (nees.empty()) return out;
  // chi2 95 % quantiles for 3 and 6 degrees of freedom.
  const double bound = planar ? 7.8147 : 12.5916;
  double sum = 0.0;
  size_t within = 0;
  for (double v : nees) {
    sum += v;
    within += v <= bound ? 1 : 0;
  }
  out.mean_nees = sum / static_cast<double>(nees.size());
  std::vector<double> sorted = nees;
  std::nth_element(sorted.begin(), sorted.begin() + sorted.size() / 2, sorted.end());
  out.median_nees = sorted[sorted.size() / 2];
  out.fraction_within_95 = static_cast<double>(within) / static_cast<double>(nees.size());
  return out;
}

}  // namespace tether::graph
