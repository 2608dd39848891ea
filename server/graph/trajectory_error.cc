#include "server/graph/trajectory_error.h"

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

}  // namespace tether::graph
