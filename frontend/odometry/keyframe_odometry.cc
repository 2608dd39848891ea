#include "frontend/odometry/keyframe_odometry.h"

namespace tether::odometry {

Matrix6d ToG2oInformation(const Matrix6d& information_t_theta) {
  // e_g2o = D e with D = diag(1, 1, 1, 1/2, 1/2, 1/2), so Omega_g2o = D^-T Omega D^-1.
  Vector6d d_inv;
  d_inv << 1, 1, 1, 2, 2, 2;
  return d_inv.asDiagonal() * information_t_theta * d_inv.asDiagonal();
}

KeyframeOdometry::KeyframeOdometry(const KeyframeConfig& config, const Pose3& T_base_sensor)
    : config_(config), T_base_sensor_(T_base_sensor) {}

KeyframeOdometry::~KeyframeOdometry() = default;

void KeyframeOdometry::AddKeyframe(int64_t stamp_ns, const Pose3& T_map_base,
                                   std::unique_ptr<registration::PreparedCloud> cloud) {
  graph::Node node;
  node.id = graph_.nodes.size();
  node.trajectory = config_.trajectory;
  node.stamp_ns = stamp_ns;
  node.T_map_node = T_map_base;
  graph_.AddNode(node);
  reference_ = std::move(cloud);
  T_map_reference_ = T_map_base;
  reference_id_ = node.id;
}

ScanOutput KeyframeOdometry::Process(const ScanInput& scan) {
  // Points in the base frame, downsampled.
  std::vector<Eigen::Vector3d> base_points;
  base_points.reserve(scan.points_sensor.size());
  for (const auto& p : scan.points_sensor) base_points.push_back(T_base_sensor_ * p);
  auto cloud = std::make_unique<registration::PreparedCloud>(
      registration::VoxelDownsample(base_points, config_.voxel_m),
      config_.registration.covariance_neighbors, config_.registration.num_threads);

  ScanOutput out;
  if (!reference_) {
    AddKeyframe(scan.stamp_ns, Pose3::Identity(), std::move(cloud));
    out.new_keyframe = true;
    out.keyframe_id = reference_id_;
    T_map_last_ = T_map_before_last_ = Pose3::Identity();
    T_odom_last_ = scan.T_odom_base;
    have_last_ = true;
    return out;
  }
  // Prediction: wheel odometry's increment, else the last increment again.
  Pose3 predicted;
  if (scan.T_odom_base && T_odom_last_) {
    predicted = T_map_last_ * (T_odom_last_->Inverse() * *scan.T_odom_base);
  } else {
    predicted = T_map_last_ * (T_map_before_last_.Inverse() * T_map_last_);
  }
  const Pose3 guess = T_map_reference_.Inverse() * predicted;
  out.registration = registration::Align(*cloud, *reference_, guess, config_.registration);
  const Pose3 T_reference_base = out.registration.T_target_source;
  out.T_map_base = T_map_reference_ * T_reference_base;
  out.keyframe_id = reference_id_;

  const double moved = T_reference_base.translation.norm();
  const double turned = T_reference_base.rotation.angularDistance(Eigen::Quaterniond::Identity());
  const bool unreliable = out.registration.overlap < config_.min_overlap ||
                          out.registration.degenerate || !out.registration.converged;
  if (next_is_keyframe_ || moved > config_.keyframe_distance_m ||
      turned > config_.keyframe_angle_rad) {
    graph::Edge edge;
    edge.id = graph_.edges.size();
    edge.from_id = reference_id_;
    edge.to_id = graph_.nodes.size();
    edge.kind = graph::EdgeKind::kOdometry;
    edge.T_from_to = T_reference_base;
    edge.information = ToG2oInformation(out.registration.information);
    AddKeyframe(scan.stamp_ns, out.T_map_base, std::move(cloud));
    graph_.edges.push_back(std::move(edge));
    out.new_keyframe = true;
    out.keyframe_id = reference_id_;
    next_is_keyframe_ = false;
  } else if (unreliable) {
    // The overlap is falling: make the next scan a keyframe before tracking is lost.
    next_is_keyframe_ = true;
  }
  T_map_before_last_ = T_map_last_;
  T_map_last_ = out.T_map_base;
  T_odom_last_ = scan.T_odom_base;
  return out;
}

}  // namespace tether::odometry
