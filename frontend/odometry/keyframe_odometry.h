#pragma once
// LiDAR odometry against keyframes: each scan is registered to the current reference keyframe
// (initial guess from wheel odometry when given, else constant velocity); a new keyframe starts
// when the robot has moved far enough from the reference, or when overlap or alignability say
// the next registration would be unreliable (AICP's rule, rather than every N scans). Keyframes
// become graph nodes and consecutive keyframes odometry edges whose information comes from
// the registration, in g2o's EDGE_SE3:QUAT error units.

#include <cstdint>
#include <memory>
#include <optional>
#include <utility>
#include <vector>

#include "common/geometry.h"
#include "common/graph/pose_graph.h"
#include "frontend/registration/registration.h"

namespace tether::odometry {

struct KeyframeConfig {
  // 16-ring scans are sparse across rings: covariances from 20 neighbours (10 suit dense
  // clouds; docs/tuning.md).
  registration::RegistrationConfig registration = [] {
    registration::RegistrationConfig c;
    c.covariance_neighbors = 20;
    return c;
  }();
  // Neighbours for the normals and covariances of the scans and keyframes the odometry
  // registers (0: registration.covariance_neighbors, which the loop closer uses).
  int scan_covariance_neighbors = 0;
  double voxel_m = 0.25;
  double keyframe_distance_m = 1.0;
  double keyframe_angle_rad = 0.3;
  double min_overlap = 0.7;  // below it, the scan that follows starts a new keyframe
  // A registration whose overlap is below this is not trusted: the prediction (wheel odometry
  // or constant velocity) stands in for it. (One that ran out of iterations is usually still
  // better than the prediction, so convergence alone does not reject it.)
  double min_accepted_overlap = 0.5;
  // Wheel odometry's translation noise, for the information along a degenerate direction that
  // the wheels fill in: sigma = floor + fraction * distance from the keyframe.
  double wheel_sigma_floor_m = 0.01;
  double wheel_sigma_fraction = 0.05;
  // The odometry's own degeneracy bar (translation alignability, the registration's smallest
  // over largest Hessian eigenvalue; the registration's degenerate_ratio decides for loop
  // verification): below it, with wheel odometry, the wheels' translation along the weakest
  // direction replaces the registration's. 0.02 as the registration's in 3D. Planar: 0.05 (see
  // DefaultConfigPlanar).
  double degenerate_ratio = 0.02;
  // Planar scans with wheel odometry: the registration is fused with the wheels' motion since
  // the keyframe (information form, the wheel sigmas above; 0.01 rad + the fraction of the turn
  // for the heading), after an innovation test: a registration that disagrees with the wheels
  // beyond `wheel_gate_chi2` (chi-squared, 3 degrees of freedom, on the two covariances summed)
  // is replaced by the wheels. See DefaultConfigPlanar for the study. Off in 3D (not measured).
  // A registration that fails the test is kept, unfused, when the scan lies on the keyframe's
  // surfaces (registration::SurfaceAgreement within surface_tolerance_m) for a share of its
  // points more than `wheel_overrule_agreement_margin` above the share at the wheels' pose:
  // the wheels slipped. Otherwise the wheels replace it.
  bool fuse_wheel_odometry = false;
  double wheel_gate_chi2 = 34.5;
  double wheel_overrule_agreement_margin = 0.2;
  double surface_tolerance_m = 0.05;
  // Without wheel odometry the prediction is constant velocity in time: the last increment,
  // as a twist, over this scan's interval; the last increment as it was and no motion are the
  // alternatives. With `try_alternative_predictions`, a registration from the prediction that
  // is not trusted (not converged, overlap below min_overlap, or degenerate), or one after an
  // interval more than `interval_ratio_for_alternatives` times the last or less than its
  // inverse (a stop; a recording that keeps only keyframes), is tried from the alternatives as
  // well: fast turns of a handheld narrow field of view, speed changes between keyframes.
  bool try_alternative_predictions = true;
  double interval_ratio_for_alternatives = 2.0;
  // The last increment is extrapolated to at most this many times its own interval: over a
  // burst (two scans a millisecond apart in a log of scans 90 ms apart) it is registration
  // noise, which a hundredfold extrapolation turns into metres (docs/tuning.md).
  double max_extrapolation_ratio = 5.0;
  std::string trajectory = "lidar";
};

// Defaults for 16-beam indoor 3D LiDAR: a 0.15 m voxel keeps walls and edges.
KeyframeConfig DefaultConfig3d();
// Defaults for planar laser scans: kept nearly whole (5 cm voxel), point-to-line with tight
// correspondence gating, a keyframe every 0.5 m.
KeyframeConfig DefaultConfigPlanar();

struct ScanInput {
  int64_t stamp_ns = 0;
  std::vector<Eigen::Vector3d> points_sensor;
  std::optional<Pose3> T_odom_base;  // wheel odometry at the scan, when the robot has it
  // The node id this scan gets if it becomes a keyframe (default: the next index).
  std::optional<uint64_t> node_id;
  // Empty, or per point the seconds after stamp_ns at which it was measured (negative: before
  // it, for a scan stamped at its end), in the sensor frame of that moment: the scan is then
  // deskewed to the stamp's instant with the predicted motion.
  std::vector<float> time_offsets_s;
  // Hand back the whole scan, deskewed, in the base frame (ScanOutput::points_base).
  bool keep_points_base = false;
};

struct ScanOutput {
  Pose3 T_map_base;
  bool registration_accepted = false;  // false: the prediction was used
  bool new_keyframe = false;
  uint64_t keyframe_id = 0;
  Pose3 T_keyframe_base;  // the scan in the frame of keyframe `keyframe_id`
  // When the scan started a keyframe after the first: the odometry edge to it.
  std::optional<graph::Edge> new_edge;
  registration::RegistrationResult registration;
  // With ScanInput::keep_points_base: every point, deskewed, base frame (before downsampling).
  std::vector<Eigen::Vector3d> points_base;
};

// Everything the odometry carries from one scan to the next, so that a restarted service
// continues a trajectory where it stopped.
struct OdometryState {
  uint64_t reference_id = 0;
  Pose3 T_map_reference;
  std::vector<Eigen::Vector3d> reference_points;  // the keyframe's cloud, base frame, downsampled
  Pose3 T_map_last, T_map_before_last;
  std::optional<Pose3> T_odom_last;
  std::optional<Pose3> T_odom_reference;  // wheel odometry at the keyframe
  bool next_is_keyframe = false;
  int64_t last_stamp_ns = 0;
  double last_interval_s = 0.0;  // between the last two scans (0: unknown)
};

// The information of a registration result (right perturbation, [t; theta]) in the units of
// g2o's EDGE_SE3:QUAT error ([t; vec(q)], vec(q) ~ theta / 2): rows and columns of the
// rotation scale by 2.
Matrix6d ToG2oInformation(const Matrix6d& information_t_theta);

class KeyframeOdometry {
 public:
  KeyframeOdometry(const KeyframeConfig& config, const Pose3& T_base_sensor);
  ~KeyframeOdometry();

  ScanOutput Process(const ScanInput& scan);

  // The state after the last scan (empty reference_points before the first; also empty
  // without `with_points`, which spares copying the keyframe cloud after every scan).
  OdometryState State(bool with_points = true) const;
  // Continues from a saved state; the keyframe graph starts empty.
  void Restore(const OdometryState& state);

  // The keyframe registration's settings, its viewpoint the sensor's position in the base frame:
  // those of every registration against the keyframe clouds.
  const registration::RegistrationConfig& registration() const { return config_.registration; }

  // Keyframe nodes (T_map_node = the odometry estimate) and the edges between them.
  const graph::PoseGraph& graph() const { return graph_; }

 private:
  struct Prediction {
    std::vector<Pose3> poses;  // T_map_base, the most likely first
    bool interval_unlike_last = false;  // see KeyframeConfig::interval_ratio_for_alternatives
  };
  Prediction Predict(const ScanInput& scan) const;
  // The registration against the reference keyframe from the first prediction, and from the
  // others when it is not trusted or the interval is unlike the last.
  registration::RegistrationResult RegisterToReference(const registration::PreparedCloud& cloud,
                                                       const Prediction& prediction) const;
  std::vector<Eigen::Vector3d> PointsInBase(const ScanInput& scan, const Pose3& predicted) const;
  void AddKeyframe(uint64_t id, int64_t stamp_ns, const Pose3& T_map_base,
                   std::unique_ptr<registration::PreparedCloud> cloud);
  // Wheel odometry's standard deviations (translation per axis, heading) for a motion of
  // `distance_m` and `turn_rad` from the keyframe.
  std::pair<double, double> WheelSigmas(double distance_m, double turn_rad) const;
  int ScanCovarianceNeighbors() const {
    return config_.scan_covariance_neighbors > 0 ? config_.scan_covariance_neighbors
                                                 : config_.registration.covariance_neighbors;
  }
  // Planar: the scan's pose in the keyframe from the registration in `out` of `cloud` and the
  // wheels' motion since the keyframe (KeyframeConfig::fuse_wheel_odometry); sets out's
  // information to the fused one, or clears registration_accepted when the wheels overrule it.
  Pose3 FuseWithWheels(const registration::PreparedCloud& cloud, const Pose3& T_reference_wheels,
                       ScanOutput* out) const;

  KeyframeConfig config_;
  Pose3 T_base_sensor_;
  graph::PoseGraph graph_;
  std::unique_ptr<registration::PreparedCloud> reference_;
  Pose3 T_map_reference_;
  uint64_t reference_id_ = 0;
  bool have_last_ = false;
  Pose3 T_map_last_, T_map_before_last_;
  std::optional<Pose3> T_odom_last_;
  std::optional<Pose3> T_odom_reference_;
  bool next_is_keyframe_ = false;
  int64_t last_stamp_ns_ = 0;
  double last_interval_s_ = 0.0;
};

}  // namespace tether::odometry
