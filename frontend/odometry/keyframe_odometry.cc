#include "frontend/odometry/keyframe_odometry.h"

#include <algorithm>

namespace tether::odometry {

Matrix6d ToG2oInformation(const Matrix6d& information_t_theta) {
  // e_g2o = D e with D = diag(1, 1, 1, 1/2, 1/2, 1/2), so Omega_g2o = D^-T Omega D^-1.
  Vector6d d_inv;
  d_inv << 1, 1, 1, 2, 2, 2;
  return d_inv.asDiagonal() * information_t_theta * d_inv.asDiagonal();
}

// Every default here was chosen by a study: docs/tuning.md, "Keyframe odometry".
KeyframeConfig DefaultConfig3d() {
  KeyframeConfig c;
  c.voxel_m = 0.15;
  c.registration.information_correlation_m = 1.5;
  // Keyframe clouds are seen from the sensor (the viewpoint KeyframeOdometry sets): a point
  // pairs only with a surface that faces the same way, so a thin wall's two faces stay apart.
  c.registration.same_side_pairs_only = true;
  return c;
}

KeyframeConfig DefaultConfigPlanar() {
  KeyframeConfig c;
  c.voxel_m = 0.05;
  c.registration.planar = true;
  c.registration.max_correspondence_m = 0.5;
  c.registration.robust_kernel_m = 0.1;
  c.keyframe_distance_m = 0.5;
  c.registration.information_correlation_m = 0.5;
  // Laser corridors: a weakly constrained axis the registration still resolves from doors and
  // corners is better taken from the wheels.
  c.degenerate_ratio = 0.05;
  // The laser's registration alone stalls or slides where a corridor or clutter leaves it
  // little, and the wheels are good over the half metre to a keyframe. The gate is
  // chi-squared's 1 - 1.6e-7 quantile (3 dof): 0.1 % over the ~6400 registrations of an
  // hour's log (Bonferroni, as the backend's bounds). Past the gate the scan decides which of
  // the two to keep (docs/tuning.md: wheels that slip in FR079's rooms, the registration that
  // slides in ACES's corridors).
  c.fuse_wheel_odometry = true;
  c.wheel_gate_chi2 = 34.5;
  // A single laser scan's line through a point is that of its nearest beams: 4 neighbours (20,
  // the loop closer's for submaps stitched from many scans, round off corners; docs/tuning.md).
  c.scan_covariance_neighbors = 4;
  return c;
}

KeyframeOdometry::KeyframeOdometry(const KeyframeConfig& config, const Pose3& T_base_sensor)
    : config_(config), T_base_sensor_(T_base_sensor) {
  // Keyframe clouds are in the base frame, seen from the sensor.
  config_.registration.viewpoint = T_base_sensor.translation;
}

KeyframeOdometry::~KeyframeOdometry() = default;

OdometryState KeyframeOdometry::State(bool with_points) const {
  OdometryState state;
  state.reference_id = reference_id_;
  state.T_map_reference = T_map_reference_;
  if (reference_ && with_points) state.reference_points = reference_->points();
  state.T_map_last = T_map_last_;
  state.T_map_before_last = T_map_before_last_;
  state.T_odom_last = T_odom_last_;
  state.T_odom_reference = T_odom_reference_;
  state.next_is_keyframe = next_is_keyframe_;
  state.last_stamp_ns = last_stamp_ns_;
  state.last_interval_s = last_interval_s_;
  return state;
}

void KeyframeOdometry::Restore(const OdometryState& state) {
  graph_ = graph::PoseGraph();
  reference_id_ = state.reference_id;
  T_map_reference_ = state.T_map_reference;
  reference_.reset();
  have_last_ = !state.reference_points.empty();
  if (have_last_) {
    reference_ = std::make_unique<registration::PreparedCloud>(
        state.reference_points, ScanCovarianceNeighbors(),
        config_.registration.num_threads, config_.registration.planar, config_.registration.viewpoint);
  }
  T_map_last_ = state.T_map_last;
  T_map_before_last_ = state.T_map_before_last;
  T_odom_last_ = state.T_odom_last;
  T_odom_reference_ = state.T_odom_reference;
  next_is_keyframe_ = state.next_is_keyframe;
  last_stamp_ns_ = state.last_stamp_ns;
  last_interval_s_ = state.last_interval_s;
}

void KeyframeOdometry::AddKeyframe(uint64_t id, int64_t stamp_ns, const Pose3& T_map_base,
                                   std::unique_ptr<registration::PreparedCloud> cloud) {
  graph::Node node;
  node.id = id;
  node.trajectory = config_.trajectory;
  node.stamp_ns = stamp_ns;
  node.T_map_node = T_map_base;
  node.planar = config_.registration.planar;
  graph_.AddNode(node);
  reference_ = std::move(cloud);
  T_map_reference_ = T_map_base;
  reference_id_ = node.id;
}

std::pair<double, double> KeyframeOdometry::WheelSigmas(double distance_m, double turn_rad) const {
  return {config_.wheel_sigma_floor_m + config_.wheel_sigma_fraction * distance_m,
          0.01 + config_.wheel_sigma_fraction * turn_rad};
}

Pose3 KeyframeOdometry::FuseWithWheels(const registration::PreparedCloud& cloud, const Pose3& T_reference_wheels,
                                       ScanOutput* out) const {
  const Eigen::Vector3d wheels = PlanarFromPose(T_reference_wheels);
  const Pose3 T_wheels = PoseFromPlanar(wheels[0], wheels[1], wheels[2]);
  if (!out->registration_accepted) return T_wheels;
  const auto [sigma_t, sigma_r] = WheelSigmas(wheels.head<2>().norm(), std::abs(wheels[2]));
  const Eigen::Matrix3d H_wheels =
      Eigen::Vector3d(1.0 / (sigma_t * sigma_t), 1.0 / (sigma_t * sigma_t), 1.0 / (sigma_r * sigma_r)).asDiagonal();
  Eigen::Matrix3d H_registration = registration::PlanarInformation(out->registration);
  if (out->registration.degenerate) {
    // Along the unobserved direction the registration knows nothing: the wheels decide there.
    const Eigen::Vector3d u =
        Eigen::Vector3d(out->registration.degenerate_direction.x(), out->registration.degenerate_direction.y(), 0.0)
            .normalized();
    const Eigen::Matrix3d Q = Eigen::Matrix3d::Identity() - u * u.transpose();
    H_registration = Q * H_registration * Q;
  }
  // delta: the wheels' pose in the registration's perturbation coordinates ([t; yaw], right).
  // The innovation test: delta^T (Sigma_r + Sigma_w)^-1 delta, with (Sigma_r + Sigma_w)^-1 =
  // H_r (H_r + H_w)^-1 H_w, well defined where H_r is singular. The fused pose is the
  // information-weighted mean, T_r * exp((H_r + H_w)^-1 H_w delta), its information H_r + H_w.
  const Pose3& T_registration = out->registration.T_target_source;
  const Eigen::Vector3d delta = PlanarFromPose(T_registration.Inverse() * T_wheels);
  const Eigen::Matrix3d H_fused = H_registration + H_wheels;
  const Eigen::LDLT<Eigen::Matrix3d> solver(H_fused);
  const Eigen::Vector3d step = solver.solve(H_wheels * delta);
  if (delta.dot(H_registration * step) > config_.wheel_gate_chi2) {
    // The two disagree: the scan decides. A registration that lies on the keyframe's surfaces
    // where the wheels' pose does not is right and the wheels slipped (kept as it is, unfused);
    // where both poses fit them about as well (a corridor's walls), the registration only
    // stalled or slid and the wheels overrule it.
    const double max_distance_m = config_.registration.max_correspondence_m;
    const double on_surface_registration = registration::SurfaceAgreement(
        cloud, *reference_, T_registration, config_.surface_tolerance_m, max_distance_m);
    const double on_surface_wheels = registration::SurfaceAgreement(
        cloud, *reference_, T_wheels, config_.surface_tolerance_m, max_distance_m);
    if (on_surface_registration > on_surface_wheels + config_.wheel_overrule_agreement_margin) return T_registration;
    out->registration_accepted = false;
    return T_wheels;
  }
  const int index[3] = {0, 1, 5};  // x, y, yaw in the [t; r] information
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 3; ++c) out->registration.information(index[r], index[c]) = H_fused(r, c);
  return T_registration * PoseFromPlanar(step[0], step[1], step[2]);
}

namespace {

// The increment `motion` as a twist, scaled by `factor` (rotation angle and translation alike:
// first order, as the deskew).
Pose3 ScaledMotion(const Pose3& motion, double factor) {
  if (factor == 1.0) return motion;
  const Eigen::AngleAxisd turn(motion.rotation);
  return Pose3{Eigen::Quaterniond(Eigen::AngleAxisd(factor * turn.angle(), turn.axis())),
               factor * motion.translation};
}

}  // namespace

// Prediction: wheel odometry's increment, else constant velocity in time; the last increment
// as it was and no motion are the alternatives.
KeyframeOdometry::Prediction KeyframeOdometry::Predict(const ScanInput& scan) const {
  Prediction prediction;
  if (scan.T_odom_base && T_odom_last_) {
    prediction.poses.push_back(T_map_last_ * (T_odom_last_->Inverse() * *scan.T_odom_base));
  } else {
    const Pose3 last_increment = T_map_before_last_.Inverse() * T_map_last_;
    const double interval_s = (scan.stamp_ns - last_stamp_ns_) * 1e-9;
    const double ratio = last_interval_s_ > 0 && interval_s > 0 ? interval_s / last_interval_s_ : 1.0;
    prediction.poses.push_back(
        T_map_last_ * ScaledMotion(last_increment, std::min(ratio, config_.max_extrapolation_ratio)));
    if (ratio != 1.0) prediction.poses.push_back(T_map_last_ * last_increment);
    prediction.poses.push_back(T_map_last_);
    const double bound = config_.interval_ratio_for_alternatives;
    prediction.interval_unlike_last = bound > 0 && (ratio > bound || ratio < 1.0 / bound);
  }
  if (config_.registration.planar) {
    for (Pose3& pose : prediction.poses) {
      const Eigen::Vector3d xyt = PlanarFromPose(pose);
      pose = PoseFromPlanar(xyt[0], xyt[1], xyt[2]);
    }
  }
  return prediction;
}

registration::RegistrationResult KeyframeOdometry::RegisterToReference(const registration::PreparedCloud& cloud,
                                                                       const Prediction& prediction) const {
  const auto trusted = [&](const registration::RegistrationResult& r) {
    return r.converged && r.overlap >= config_.min_overlap && r.alignability >= config_.degenerate_ratio;
  };
  const Pose3 T_reference_map = T_map_reference_.Inverse();
  registration::RegistrationResult best =
      registration::Align(cloud, *reference_, T_reference_map * prediction.poses.front(), config_.registration);
  if (!config_.try_alternative_predictions || (trusted(best) && !prediction.interval_unlike_last)) return best;
  // Only a trusted result replaces the first one, the one with the most inliers: along a
  // degenerate direction the inliers do not tell the hypotheses apart (a ring LiDAR's ground
  // rings favour no motion), and there the motion model's own prediction is the better one.
  double seconds = best.seconds;
  for (size_t i = 1; i < prediction.poses.size(); ++i) {
    registration::RegistrationResult tried =
        registration::Align(cloud, *reference_, T_reference_map * prediction.poses[i], config_.registration);
    seconds += tried.seconds;
    if (trusted(tried) && (!trusted(best) || tried.inlier_ratio > best.inlier_ratio)) best = std::move(tried);
  }
  best.seconds = seconds;
  return best;
}

// The scan's points in the base frame, deskewed when they carry capture times.
std::vector<Eigen::Vector3d> KeyframeOdometry::PointsInBase(const ScanInput& scan, const Pose3& predicted) const {
  const bool planar = config_.registration.planar;
  // Deskew: the base moves by `increment` from the last scan's stamp to this one's; a point
  // measured t seconds after the stamp is moved back by the fraction t / dt of it (rotation by
  // slerp, translation linearly: first order over one scan period; a negative t, before the
  // stamp, extrapolates the same motion backwards).
  const bool deskew = reference_ && !scan.time_offsets_s.empty() &&
                      scan.time_offsets_s.size() == scan.points_sensor.size() &&
                      scan.stamp_ns > last_stamp_ns_;
  const Pose3 increment = T_map_last_.Inverse() * predicted;
  const double dt = deskew ? (scan.stamp_ns - last_stamp_ns_) * 1e-9 : 1.0;

  std::vector<Eigen::Vector3d> base_points;
  base_points.reserve(scan.points_sensor.size());
  for (size_t i = 0; i < scan.points_sensor.size(); ++i) {
    Eigen::Vector3d q = T_base_sensor_ * scan.points_sensor[i];
    if (deskew) {
      const double f = scan.time_offsets_s[i] / dt;
      q = Eigen::Quaterniond::Identity().slerp(f, increment.rotation) * q +
          f * increment.translation;
    }
    if (planar) q.z() = 0.0;  // a 2D scan lives in the base's plane
    base_points.push_back(q);
  }
  return base_points;
}

ScanOutput KeyframeOdometry::Process(const ScanInput& scan) {
  const bool planar = config_.registration.planar;
  const Prediction prediction = Predict(scan);
  const Pose3& predicted = prediction.poses.front();
  std::vector<Eigen::Vector3d> base_points = PointsInBase(scan, predicted);
  auto cloud = std::make_unique<registration::PreparedCloud>(
      registration::VoxelDownsample(base_points, config_.voxel_m), ScanCovarianceNeighbors(),
      config_.registration.num_threads, planar,
      config_.registration.viewpoint);

  ScanOutput out;
  if (scan.keep_points_base) out.points_base = std::move(base_points);
  if (!reference_) {
    AddKeyframe(scan.node_id.value_or(graph_.nodes.size()), scan.stamp_ns, Pose3::Identity(),
                std::move(cloud));
    out.new_keyframe = true;
    out.keyframe_id = reference_id_;
    T_map_last_ = T_map_before_last_ = Pose3::Identity();
    T_odom_last_ = T_odom_reference_ = scan.T_odom_base;
    last_stamp_ns_ = scan.stamp_ns;
    last_interval_s_ = 0.0;
    have_last_ = true;
    return out;
  }
  const Pose3 guess = T_map_reference_.Inverse() * predicted;
  out.registration = RegisterToReference(*cloud, prediction);
  out.registration_accepted = out.registration.overlap >= config_.min_accepted_overlap;
  Pose3 T_reference_base = out.registration_accepted ? out.registration.T_target_source : guess;
  const bool wheel_prediction = scan.T_odom_base.has_value() && T_odom_last_.has_value();
  out.registration.degenerate = out.registration.alignability < config_.degenerate_ratio;
  const bool fuse = planar && config_.fuse_wheel_odometry && scan.T_odom_base && T_odom_reference_;
  if (fuse) {
    T_reference_base = FuseWithWheels(*cloud, T_odom_reference_->Inverse() * *scan.T_odom_base, &out);
  } else if (out.registration_accepted && out.registration.degenerate && wheel_prediction) {
    // Along the unobserved direction (e.g. a corridor's axis) the registration only follows
    // the initial guess or noise; keep the wheel odometry's translation there (AICP). Without
    // wheel odometry the constant-velocity guess is no better than the registration.
    // The information along that direction is then the wheel odometry's, not the
    // registration's, sigma growing with the distance from the keyframe.
    T_reference_base = registration::GuessAlongDirection(T_reference_base, out.registration.degenerate_direction, guess);
    const double sigma = WheelSigmas(T_reference_base.translation.norm(), 0.0).first;
    out.registration.information = registration::InformationWithPriorAlong(
        out.registration.information, out.registration.degenerate_direction, sigma);
  }
  if (!out.registration_accepted) {
    // The prediction stands in: so does its uncertainty. Wheel odometry's, growing with the
    // distance and turn from the keyframe; a constant-velocity guess knows next to nothing.
    const auto [wheel_sigma_t, wheel_sigma_r] =
        WheelSigmas(T_reference_base.translation.norm(),
                    T_reference_base.rotation.angularDistance(Eigen::Quaterniond::Identity()));
    const double sigma_t = wheel_prediction ? wheel_sigma_t : 1.0;
    const double sigma_r = wheel_prediction ? wheel_sigma_r : 0.5;
    Vector6d diagonal;
    diagonal << Eigen::Vector3d::Constant(1.0 / (sigma_t * sigma_t)),
        Eigen::Vector3d::Constant(1.0 / (sigma_r * sigma_r));
    out.registration.information = diagonal.asDiagonal();
  }
  out.T_map_base = T_map_reference_ * T_reference_base;
  out.keyframe_id = reference_id_;
  out.T_keyframe_base = T_reference_base;

  const double moved = T_reference_base.translation.norm();
  const double turned = T_reference_base.rotation.angularDistance(Eigen::Quaterniond::Identity());
  const bool unreliable = out.registration.overlap < config_.min_overlap ||
                          out.registration.degenerate || !out.registration.converged;
  if (next_is_keyframe_ || moved > config_.keyframe_distance_m ||
      turned > config_.keyframe_angle_rad) {
    graph::Edge edge;
    edge.id = graph_.edges.size();
    edge.from_id = reference_id_;
    edge.to_id = scan.node_id.value_or(graph_.nodes.size());
    edge.kind = graph::EdgeKind::kOdometry;
    edge.T_from_to = T_reference_base;
    edge.planar = planar;
    // Planar: EDGE_SE2's error is [t; yaw] for a right perturbation, as the registration's.
    edge.information = planar ? Eigen::MatrixXd(registration::PlanarInformation(out.registration))
                              : Eigen::MatrixXd(ToG2oInformation(out.registration.information));
    AddKeyframe(edge.to_id, scan.stamp_ns, out.T_map_base, std::move(cloud));
    graph_.edges.push_back(edge);
    out.new_edge = std::move(edge);
    out.new_keyframe = true;
    out.keyframe_id = reference_id_;
    out.T_keyframe_base = Pose3::Identity();
    next_is_keyframe_ = false;
    T_odom_reference_ = scan.T_odom_base;
  } else if (unreliable) {
    // The overlap is falling: make the next scan a keyframe before tracking is lost.
    next_is_keyframe_ = true;
  }
  T_map_before_last_ = T_map_last_;
  T_map_last_ = out.T_map_base;
  T_odom_last_ = scan.T_odom_base;
  last_interval_s_ = (scan.stamp_ns - last_stamp_ns_) * 1e-9;
  last_stamp_ns_ = scan.stamp_ns;
  return out;
}

}  // namespace tether::odometry
