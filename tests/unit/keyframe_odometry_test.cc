#include "frontend/odometry/keyframe_odometry.h"

#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <sstream>

#include <Eigen/Eigenvalues>

#include "common/eval/trajectory_metrics.h"
#include "common/io/point_cloud_io.h"
#include "common/io/scan_source.h"
#include "common/io/trajectory_io.h"
#include "common/sim/simulator.h"
#include "tests/test_util.h"

namespace tether::odometry {
namespace {

namespace fs = std::filesystem;

TEST(KeyframeOdometry, TracksASimulatedOfficeRunAndBuildsAConsistentGraph) {
  testing::TempDir dir;
  sim::SimulationConfig config;
  config.max_scans = 80;
  auto run = sim::Simulate(config, dir.path());
  ASSERT_TRUE(run.ok()) << run.status();
  const fs::path robot = run->robots[0].folder;
  std::ifstream truth_file(robot / "groundtruth.tum");
  std::stringstream truth_text;
  truth_text << truth_file.rdbuf();
  auto truth = io::ReadTum(truth_text.str(), "truth");
  ASSERT_TRUE(truth.ok());

  KeyframeConfig kf;
  kf.voxel_m = 0.15;
  KeyframeOdometry pipeline(kf, config.lidar.T_base_sensor);
  auto scans = io::ListScans((robot / "scans").string());
  ASSERT_TRUE(scans.ok());
  io::Trajectory estimate;
  for (const std::string& file : *scans) {
    auto cloud = io::ReadPointCloud(file);
    ASSERT_TRUE(cloud.ok());
    ScanInput input;
    input.stamp_ns = cloud->stamp_ns;
    for (const auto& p : cloud->points) input.points_sensor.push_back(p.cast<double>());
    const ScanOutput out = pipeline.Process(input);  // no wheel odometry: LiDAR alone
    estimate.push_back({cloud->stamp_ns * 1e-9, out.T_map_base});
  }
  // The map frame is the first scan's base: compare with the truth relative to its start (an
  // alignment fitted to a nearly straight path would leave its roll free).
  ASSERT_EQ(estimate.size(), truth->size());
  double worst_m = 0.0, worst_deg = 0.0;
  for (size_t k = 0; k < estimate.size(); ++k) {
    const Pose3 expected = (*truth)[0].T_world_body.Inverse() * (*truth)[k].T_world_body;
    const Pose3& actual = estimate[k].T_world_body;
    worst_m = std::max(worst_m, (actual.translation - expected.translation).norm());
    worst_deg = std::max(worst_deg, actual.rotation.angularDistance(expected.rotation) * 180 / M_PI);
  }
  // Over these 8 m the LiDAR alone keeps within 5 cm; rotation within 1 degree (what remains is
  // roll and pitch drift of a few tenths of a degree from the 16 rings on floor and ceiling).
  EXPECT_LT(worst_m, 0.05);
  EXPECT_LT(worst_deg, 1.0);

  const graph::PoseGraph& g = pipeline.graph();
  ASSERT_GE(g.nodes.size(), 3u);
  EXPECT_EQ(g.edges.size(), g.nodes.size() - 1);
  for (const graph::Edge& e : g.edges) {
    EXPECT_EQ(e.to_id, e.from_id + 1);
    EXPECT_TRUE(graph::ValidateEdgeContent(e).ok()) << graph::ValidateEdgeContent(e);
  }
}

// Runs the planar odometry over a simulated run; every scan's pose, and the degenerate flags
// with their direction in the world frame (through the true orientation).
struct PlanarRun {
  io::Trajectory estimate, truth, wheel;
  size_t degenerate = 0;
  size_t along_axis = 0;  // degenerate directions within 25 degrees of the corridor's axis
  size_t scans = 0;
};

PlanarRun RunCorridor(const std::string& dir, bool use_wheel) {
  sim::SimulationConfig config;
  config.preset = "corridor";
  config.lidar = sim::Default2dLidar();
  config.max_scans = 300;
  auto run = sim::Simulate(config, dir);
  EXPECT_TRUE(run.ok()) << run.status();
  const fs::path robot = run->robots[0].folder;
  PlanarRun out;
  out.truth = *io::LoadTrajectory((robot / "groundtruth.tum").string());
  out.wheel = *io::LoadTrajectory((robot / "odometry.tum").string());
  // The corridor's axis: the principal direction of the true path.
  Eigen::Vector2d mean = Eigen::Vector2d::Zero();
  for (const auto& p : out.truth) mean += p.T_world_body.translation.head<2>();
  mean /= static_cast<double>(out.truth.size());
  Eigen::Matrix2d scatter = Eigen::Matrix2d::Zero();
  for (const auto& p : out.truth) {
    const Eigen::Vector2d d = p.T_world_body.translation.head<2>() - mean;
    scatter += d * d.transpose();
  }
  Eigen::SelfAdjointEigenSolver<Eigen::Matrix2d> eig(scatter);
  const Eigen::Vector2d axis = eig.eigenvectors().col(1);

  KeyframeOdometry pipeline(DefaultConfigPlanar(), config.lidar.T_base_sensor);
  auto scans = io::ListScans((robot / "scans").string());
  for (size_t k = 0; k < scans->size(); ++k) {
    auto cloud = io::ReadPointCloud((*scans)[k]);
    ScanInput input;
    input.stamp_ns = cloud->stamp_ns;
    for (const auto& p : cloud->points) input.points_sensor.push_back(p.cast<double>());
    if (use_wheel) input.T_odom_base = out.wheel[k].T_world_body;
    const ScanOutput result = pipeline.Process(input);
    out.estimate.push_back({cloud->stamp_ns * 1e-9, result.T_map_base});
    if (k == 0) continue;
    ++out.scans;
    if (!result.registration.degenerate) continue;
    ++out.degenerate;
    const Eigen::Vector3d d = out.truth[k].T_world_body.rotation *
                              result.registration.degenerate_direction;
    out.along_axis += std::abs(d.head<2>().normalized().dot(axis)) > std::cos(25 * M_PI / 180);
  }
  return out;
}

double PlanarAte(const io::Trajectory& estimate, const io::Trajectory& truth) {
  auto ate = eval::ComputeAte(estimate, truth, eval::AssociateByStamp(estimate, truth, 0.01),
                              {/*planar=*/true, /*with_scale=*/false});
  EXPECT_TRUE(ate.ok()) << ate.status();
  return ate.ok() ? ate->translation_m.rmse : 1e9;
}

TEST(KeyframeOdometry, ACorridorIsFlaggedDegenerateAndTheWheelsCarryItsAxis) {
  testing::TempDir dir, other;
  const PlanarRun with_wheels = RunCorridor(dir.path(), true);
  // Most registrations in the corridor see no motion along it, and say so, with its direction.
  EXPECT_GT(with_wheels.degenerate, with_wheels.scans / 2);
  EXPECT_GT(with_wheels.along_axis, with_wheels.degenerate * 9 / 10);
  // The wheels fill in the axis: better than either alone (measured 0.016 m against the wheel
  // odometry's 0.038 m on this seed).
  const double ate = PlanarAte(with_wheels.estimate, with_wheels.truth);
  EXPECT_LT(ate, 0.5 * PlanarAte(with_wheels.wheel, with_wheels.truth));
  // Without wheel odometry the LiDAR alone cannot hold the axis (metres of drift), and every
  // such scan is flagged: the drift is not silent.
  const PlanarRun lidar_only = RunCorridor(other.path(), false);
  EXPECT_GT(PlanarAte(lidar_only.estimate, lidar_only.truth), 10 * ate);
  EXPECT_GT(lidar_only.degenerate, lidar_only.scans / 2);
}

using ::tether::testing::PlanarRoomFrom;

ScanInput PlanarScan(int k, const std::vector<Eigen::Vector3d>& points, const Pose3& T_odom_base) {
  ScanInput input;
  input.stamp_ns = int64_t{100'000'000} * k;
  input.points_sensor = points;
  input.T_odom_base = T_odom_base;
  return input;
}

// A planar corridor 2 m wide along x, 60 m long, with a pillar 1 m wide and 0.3 m deep every 4 m
// against its north wall, seen from `T_world_base` within 10 m: its walls fit the scan wherever
// along the axis it is placed, the pillars tie it down.
std::vector<Eigen::Vector3d> PlanarCorridorFrom(const Pose3& T_world_base) {
  std::vector<Eigen::Vector3d> world;
  for (double a = -30; a <= 30; a += 0.05) {
    world.emplace_back(a, -1, 0);
    world.emplace_back(a, 1, 0);
  }
  for (double x = -30; x <= 30; x += 4) {
    for (double b = -0.5; b <= 0.5; b += 0.05) world.emplace_back(x + b, 0.7, 0);
    for (double b = 0.7; b < 1.0; b += 0.05) {
      world.emplace_back(x - 0.5, b, 0);
      world.emplace_back(x + 0.5, b, 0);
    }
  }
  const Pose3 T_base_world = T_world_base.Inverse();
  std::vector<Eigen::Vector3d> base;
  for (const auto& p : world) {
    const Eigen::Vector3d q = T_base_world * p;
    if (q.head<2>().norm() <= 10.0) base.push_back(q);
  }
  return base;
}

// Where the laser sees no motion along a corridor (here the same scan over and over: the
// registration stalls at its keyframe, confident) while the wheels travel 2 m, both poses lie on
// the corridor's walls: the scan cannot tell them apart, and the wheels overrule the stall.
TEST(KeyframeOdometry, PlanarWheelsOverruleARegistrationStalledInACorridor) {
  const std::vector<Eigen::Vector3d> frozen = PlanarCorridorFrom(Pose3::Identity());
  KeyframeOdometry odometry(DefaultConfigPlanar(), Pose3::Identity());
  ScanOutput last;
  size_t overruled = 0;
  for (int k = 0; k <= 20; ++k) {
    last = odometry.Process(PlanarScan(k, frozen, PoseFromPlanar(0.1 * k, 0.0, 0.0)));
    if (k > 0 && !last.registration_accepted) ++overruled;
  }
  EXPECT_NEAR(last.T_map_base.translation.x(), 2.0, 0.05);
  EXPECT_GT(overruled, 10u);
  // Without the fusion the registration's standstill stands.
  KeyframeConfig unfused = DefaultConfigPlanar();
  unfused.fuse_wheel_odometry = false;
  KeyframeOdometry lidar_first(unfused, Pose3::Identity());
  for (int k = 0; k <= 20; ++k) last = lidar_first.Process(PlanarScan(k, frozen, PoseFromPlanar(0.1 * k, 0.0, 0.0)));
  EXPECT_LT(std::abs(last.T_map_base.translation.x()), 0.05);
}

// Wheels that slip (here they count 2.5 times the distance travelled, as FR079's do over
// stretches of a metre) disagree with a registration that the room fixes to millimetres: the
// scan lies on the keyframe's walls at the registration's pose and off them at the wheels',
// and the registration stays.
TEST(KeyframeOdometry, PlanarRegistrationOverrulesWheelsThatSlip) {
  KeyframeOdometry odometry(DefaultConfigPlanar(), Pose3::Identity());
  ScanOutput out;
  for (int k = 0; k <= 30; ++k) {
    const Pose3 truth = PoseFromPlanar(0.05 * k, 0.01 * k, 0.004 * k);
    out = odometry.Process(PlanarScan(k, PlanarRoomFrom(truth), PoseFromPlanar(0.125 * k, 0.025 * k, 0.004 * k)));
    if (k == 0) continue;
    EXPECT_TRUE(out.registration_accepted) << "scan " << k;
    const Eigen::Vector3d error = PlanarFromPose(truth.Inverse() * out.T_map_base);
    EXPECT_LT(error.head<2>().norm(), 0.01) << "scan " << k << ": " << error.transpose();
  }
}

// Every scan of a recording through the odometry, its wheel odometry left out: each scan's pose.
io::Trajectory EstimateWithoutWheels(const io::ScanSource& source, const KeyframeConfig& config) {
  KeyframeOdometry pipeline(config, source.T_base_sensor());
  io::Trajectory estimate;
  for (size_t k = 0; k < source.size(); ++k) {
    auto scan = source.Read(k);
    EXPECT_TRUE(scan.ok()) << scan.status();
    if (!scan.ok()) break;
    ScanInput input;
    input.stamp_ns = scan->stamp_ns;
    for (const auto& p : scan->points) input.points_sensor.push_back(p.cast<double>());
    estimate.push_back({scan->stamp_ns * 1e-9, pipeline.Process(input).T_map_base});
  }
  return estimate;
}

// Without wheels the prediction extrapolates the last increment over the next interval. The
// Intel log's stamps come in bursts (3760 of its 13630 intervals under 5 ms, the median 88 ms):
// the last increment is then a millisecond's registration error, a hundredfold extrapolation
// turns it into metres, and in the lab's corridors the registration settled there (mean error
// 0.38 m on the relations under 2 s apart, median 0.011 m). Extrapolated 5 times at most, the
// laser alone stays within 0.0131 m, near the 0.0122 m it has with the wheels.
TEST(KeyframeOdometry, PlanarLaserAloneKeepsItsTrackThroughBurstsOfScans) {
  REQUIRE_SHARED_DATA(shared);
  const std::string log = shared + "/laser2d/intel.clf.bz2";
  auto source = io::ScanSource::Open(log, io::ScanSourceOptions{});
  ASSERT_TRUE(source.ok()) << source.status();
  ASSERT_TRUE((*source)->planar());
  const io::Trajectory estimate = EstimateWithoutWheels(**source, DefaultConfigPlanar());
  auto text = io::ReadFileMaybeCompressed(shared + "/laser2d/intel.relations");
  ASSERT_TRUE(text.ok()) << text.status();
  auto relations = io::ReadRelations(*text, "intel.relations");
  ASSERT_TRUE(relations.ok()) << relations.status();
  std::vector<io::Relation> local;
  for (const io::Relation& r : *relations)
    if (r.t2_s - r.t1_s <= 2.0) local.push_back(r);
  const eval::RelationsResult error = eval::ComputeRelationsError(estimate, local, 0.1);
  EXPECT_GT(error.matched, local.size() * 9 / 10);
  EXPECT_LT(error.translation_m.mean, 0.02);
}

// A restarted frontend restores the odometry's state: the continued trajectory is the one an
// uninterrupted odometry produces, wheel fusion included (the wheels' pose at the keyframe is
// part of the state).
TEST(KeyframeOdometry, ARestoredStateContinuesExactlyWhereTheOdometryStopped) {
  const std::vector<Eigen::Vector3d> frozen = PlanarRoomFrom(Pose3::Identity());
  const auto scan = [&](int k) { return PlanarScan(k, frozen, PoseFromPlanar(0.1 * k, 0.02 * k, 0.01 * k)); };
  KeyframeOdometry uninterrupted(DefaultConfigPlanar(), Pose3::Identity());
  KeyframeOdometry stopped(DefaultConfigPlanar(), Pose3::Identity());
  for (int k = 0; k <= 13; ++k) {
    uninterrupted.Process(scan(k));
    stopped.Process(scan(k));
  }
  KeyframeOdometry restarted(DefaultConfigPlanar(), Pose3::Identity());
  restarted.Restore(stopped.State());
  for (int k = 14; k <= 20; ++k) {
    const ScanOutput expected = uninterrupted.Process(scan(k));
    const ScanOutput actual = restarted.Process(scan(k));
    EXPECT_POSE_NEAR(actual.T_map_base, expected.T_map_base, 1e-9, 1e-7) << "scan " << k;
    EXPECT_EQ(actual.registration_accepted, expected.registration_accepted) << "scan " << k;
  }
}

// In a room the registration fixes the pose to millimetres: wheels that over-count by 10 %
// pass the innovation test but barely move the fused pose, and the fused information is the
// registration's plus the wheels'.
TEST(KeyframeOdometry, PlanarFusionWeighsTheWheelsByTheirUncertainty) {
  KeyframeOdometry odometry(DefaultConfigPlanar(), Pose3::Identity());
  ScanOutput out;
  for (int k = 0; k <= 12; ++k) {
    const Pose3 truth = PoseFromPlanar(0.04 * k, 0.01 * k, 0.005 * k);
    out = odometry.Process(PlanarScan(k, PlanarRoomFrom(truth), PoseFromPlanar(0.044 * k, 0.011 * k, 0.005 * k)));
    if (k == 0) continue;
    EXPECT_TRUE(out.registration_accepted) << "scan " << k;
    const Eigen::Vector3d error = PlanarFromPose(truth.Inverse() * out.T_map_base);
    EXPECT_LT(error.head<2>().norm(), 0.01) << "scan " << k << ": " << error.transpose();
    // The wheels' information (sigma 1 cm + 5 % of the distance per axis) is part of it.
    const Eigen::Matrix3d info = registration::PlanarInformation(out.registration);
    const double sigma_t = 0.01 + 0.05 * out.T_keyframe_base.translation.norm();
    EXPECT_GT(info(0, 0), 1.0 / (sigma_t * sigma_t));
  }
}

// ATE of the odometry over a 3D run whose points are at their capture time. With
// `stamped_at_end` every scan is stamped at its last point, as some drivers do: its points'
// offsets are then before the stamp (negative), and the estimate is of that instant.
double RawRunAte(const fs::path& robot, const sim::SimulationConfig& config, bool deskew,
                 bool stamped_at_end = false) {
  auto truth = io::LoadTrajectory((robot / "groundtruth.tum").string());
  auto wheel = io::LoadTrajectory((robot / "odometry.tum").string());
  auto scans = io::ListScans((robot / "scans").string());
  KeyframeOdometry pipeline(DefaultConfig3d(), config.lidar.T_base_sensor);
  io::Trajectory estimate;
  for (size_t k = 0; k < scans->size(); ++k) {
    auto cloud = io::ReadPointCloud((*scans)[k]);
    ScanInput input;
    input.stamp_ns = cloud->stamp_ns;
    for (const auto& p : cloud->points) input.points_sensor.push_back(p.cast<double>());
    if (deskew) input.time_offsets_s = cloud->time_offsets_s;
    if (stamped_at_end) {
      const float last = *std::max_element(cloud->time_offsets_s.begin(), cloud->time_offsets_s.end());
      input.stamp_ns += static_cast<int64_t>(std::llround(last * 1e9));
      for (float& t : input.time_offsets_s) t -= last;
    }
    input.T_odom_base = (*wheel)[k].T_world_body;
    estimate.push_back({input.stamp_ns * 1e-9, pipeline.Process(input).T_map_base});
  }
  auto ate = eval::ComputeAte(estimate, *truth, eval::AssociateByStamp(estimate, *truth, 0.01), {});
  EXPECT_TRUE(ate.ok());
  return ate.ok() ? ate->translation_m.rmse : 1e9;
}

TEST(KeyframeOdometry, ScansMeasuredWhileMovingAreDeskewedWithThePredictedMotion) {
  testing::TempDir dir;
  sim::SimulationConfig config;
  config.lidar.motion_compensated = false;  // each point in the sensor frame of its own time
  config.max_scans = 200;
  auto run = sim::Simulate(config, dir.path());
  ASSERT_TRUE(run.ok()) << run.status();
  const fs::path robot = run->robots[0].folder;
  const double raw = RawRunAte(robot, config, false);
  const double deskewed = RawRunAte(robot, config, true);
  // Measured on this run: 0.126 m as measured, 0.062 m deskewed (over 400 scans of the same
  // route 0.145 / 0.054 m, and 0.015 m when the simulator deskews with the true motion).
  EXPECT_LT(deskewed, 0.75 * raw) << "raw " << raw << " m, deskewed " << deskewed << " m";
  // The same scans stamped at their end: the points lie before the stamp, and are moved by
  // the motion predicted back over their offsets (RawRunAte matches the end stamps to the
  // truth's next scan start, within a sweep's last point). Measured: 0.138 m as measured,
  // 0.022 m deskewed.
  const double raw_end = RawRunAte(robot, config, false, true);
  const double deskewed_end = RawRunAte(robot, config, true, true);
  EXPECT_LT(deskewed_end, 0.75 * raw_end) << "raw " << raw_end << " m, deskewed " << deskewed_end << " m";
}

// LiDAR alone over a real keyframe sequence (no wheels, no IMU): every scan's pose, and the
// source's own reference (another system's LiDAR-inertial result with loop closures).
struct RealSequenceRun {
  io::Trajectory estimate, reference;
};

RealSequenceRun RunRealSequence(const std::string& folder) {
  RealSequenceRun run;
  auto source = io::ScanSource::Open(folder, io::ScanSourceOptions{});
  EXPECT_TRUE(source.ok()) << source.status();
  if (!source.ok()) return run;
  run.estimate = EstimateWithoutWheels(**source, DefaultConfig3d());
  auto reference = io::LoadTrajectory(folder + "/optimized_poses.txt", io::TrajectoryFormat::kKitti,
                                      folder + "/times.txt");
  EXPECT_TRUE(reference.ok()) << reference.status();
  if (reference.ok()) run.reference = std::move(*reference);
  return run;
}

double PathLengthM(const io::Trajectory& trajectory) {
  double length = 0.0;
  for (size_t k = 1; k < trajectory.size(); ++k)
    length += (trajectory[k].T_world_body.translation - trajectory[k - 1].T_world_body.translation).norm();
  return length;
}

// Keyframe-only recordings: scans 0.1-21 s apart (stops, then metres between keyframes at
// speed), a handheld narrow field of view turning 10 degrees between keyframes, a ring LiDAR
// along a road that leaves the motion along it unobserved. Repeating the last increment there
// ended 15 and 7 % of the path away (ATE RMSE over 95 and 938 m); constant velocity in time
// with the last increment and no motion as alternatives keeps within 1.5 and 1.0 %
// (docs/tuning.md, "Keyframe odometry on real sequences").
TEST(KeyframeOdometry, RealKeyframeSequencesStayNearTheReference) {
  REQUIRE_SHARED_DATA(shared);
  for (const auto& [name, bound_fraction] : {std::pair<std::string, double>{"hku_mb", 0.03},
                                             std::pair<std::string, double>{"riverside02", 0.015}}) {
    SCOPED_TRACE(name);
    const RealSequenceRun run = RunRealSequence(shared + "/lidar3d/" + name);
    ASSERT_FALSE(run.reference.empty());
    const eval::Association association = eval::AssociateByStamp(run.estimate, run.reference, 0.02);
    ASSERT_EQ(association.pairs.size(), run.reference.size());
    auto ate = eval::ComputeAte(run.estimate, run.reference, association, eval::AlignOptions{});
    ASSERT_TRUE(ate.ok()) << ate.status();
    const double path_m = PathLengthM(run.reference);
    EXPECT_LT(ate->translation_m.rmse, bound_fraction * path_m) << "path " << path_m << " m";
  }
}

TEST(KeyframeOdometry, G2oInformationScalesTheRotationByTwo) {
  Matrix6d info = Matrix6d::Identity();
  info(0, 3) = info(3, 0) = 0.5;
  const Matrix6d g2o = ToG2oInformation(info);
  EXPECT_EQ(g2o(0, 0), 1.0);
  EXPECT_EQ(g2o(3, 3), 4.0);
  EXPECT_EQ(g2o(0, 3), 1.0);
}

}  // namespace
}  // namespace tether::odometry
