#include "frontend/loops/loop_closer.h"

#include <gtest/gtest.h>

#include <cmath>
#include <optional>
#include <random>

#include "frontend/registration/registration.h"
#include "tests/test_util.h"

namespace tether::loops {
namespace {

using ::tether::testing::PlanarRoomFrom;

registration::RegistrationConfig Planar() {
  registration::RegistrationConfig c;
  c.planar = true;
  c.max_correspondence_m = 0.5;
  c.robust_kernel_m = 0.1;
  return c;
}

// The proximity search with registration from the estimates' guess (planar trajectories' loop
// closures come from the submap search by default).
LoopClosureConfig EstimateRegistration() {
  LoopClosureConfig c;
  c.planar_submaps_only = false;
  return c;
}

// Keyframes around a 14 m loop in the room; the odometry estimate of the last one has drifted.
struct Loop {
  std::vector<LoopKeyframe> keyframes;
  Pose3 true_last;
};

Loop MakeLoop(const Pose3& drift) {
  Loop loop;
  const std::vector<Eigen::Vector3d> path = {{0, 0, 0}, {3, 0, 0}, {4, 2, 0}, {1, 3, 0},
                                             {-3, 2, 0}, {-4, -2, 0}, {-1, -3, 0}, {0.3, 0.1, 0}};
  double travelled = 0;
  for (size_t k = 0; k < path.size(); ++k) {
    const Pose3 truth = PoseFromPlanar(path[k].x(), path[k].y(), 0.1 * static_cast<double>(k));
    if (k > 0) travelled += (path[k] - path[k - 1]).norm();
    LoopKeyframe kf;
    kf.id = 100 + k;
    kf.stamp_ns = static_cast<int64_t>(k) * 1'000'000'000;
    // Drift grows along the path: the last keyframe is off by all of it.
    kf.T_map_odometry = k + 1 == path.size() ? drift * truth : truth;
    kf.path_length_m = travelled;
    kf.points_base = PlanarRoomFrom(truth);
    loop.keyframes.push_back(std::move(kf));
    loop.true_last = truth;
  }
  return loop;
}

TEST(LoopCloser, FindsAndVerifiesTheRevisitDespiteDrift) {
  const Pose3 drift = PoseFromPlanar(0.4, -0.3, 0.05);
  Loop loop = MakeLoop(drift);
  LoopClosureConfig config = EstimateRegistration();
  config.max_distance_m = 3.0;
  LoopCloser closer(config, Planar());
  for (auto& k : loop.keyframes) closer.AddKeyframe(k);
  const auto candidates = closer.Search({});
  ASSERT_FALSE(candidates.empty());
  // The first keyframe (10 m of path back, 0.3 m away in truth) is the best view overlap.
  const LoopCandidate* first = nullptr;
  for (const auto& c : candidates) {
    if (c.from_id == 100) first = &c;
  }
  ASSERT_NE(first, nullptr);
  ASSERT_TRUE(first->verified) << first->reason;
  EXPECT_EQ(first->to_id, 107u);
  EXPECT_EQ(first->edge.kind, graph::EdgeKind::kLoop);
  EXPECT_EQ(first->edge.id, LoopEdgeId(100, 107));
  EXPECT_TRUE(graph::ValidateEdgeContent(first->edge).ok());
  // The measurement is the true relative pose, not the drifted estimate's.
  const Pose3 truth = loop.keyframes[0].T_map_odometry.Inverse() * loop.true_last;
  EXPECT_POSE_NEAR(first->edge.T_from_to, truth, 0.02, 0.2);
}

TEST(LoopCloser, TheProximityFiltersDecideWhatIsVerified) {
  Loop loop = MakeLoop(PoseFromPlanar(2.5, 0.0, 0.0));
  // E below the drift: the revisit is out of reach.
  {
    LoopClosureConfig config = EstimateRegistration();
    config.max_distance_m = 1.0;
    config.max_drift_per_m = 0.05;
    LoopCloser closer(config, Planar());
    for (auto& k : loop.keyframes) closer.AddKeyframe(k);
    for (const auto& c : closer.Search({})) EXPECT_NE(c.from_id, 100u);
    // 2.7 m off after 23 m of path: more than E + 5 % drift, so not even place recognition
    // (or the drift search) may close it with the first keyframe.
    EXPECT_EQ(closer.BeyondProximity({}).count(100), 0u);
  }
  {
    // With 20 % drift allowed it is left to place recognition: of the keyframes far enough
    // along the path (10 m), those farther than E by the current estimates.
    LoopClosureConfig config = EstimateRegistration();
    config.max_distance_m = 1.0;
    config.max_drift_per_m = 0.2;
    LoopCloser closer(config, Planar());
    for (auto& k : loop.keyframes) closer.AddKeyframe(k);
    const std::unordered_set<uint64_t> beyond = closer.BeyondProximity({});
    EXPECT_EQ(beyond.count(100), 1u);
    for (uint64_t id : beyond) {
      EXPECT_GE(loop.keyframes.back().path_length_m - loop.keyframes[id - 100].path_length_m,
                config.min_separation_m);
    }
    std::unordered_map<uint64_t, Pose3> optimized;
    optimized[107] = loop.true_last;
    EXPECT_EQ(closer.BeyondProximity(optimized).count(100), 0u) << "within E once the drift is removed";
  }
  // The backend's optimised poses remove the drift: then E = 1 m finds it.
  {
    LoopClosureConfig config = EstimateRegistration();
    config.max_distance_m = 1.0;
    LoopCloser closer(config, Planar());
    for (auto& k : loop.keyframes) closer.AddKeyframe(k);
    std::unordered_map<uint64_t, Pose3> optimized;
    optimized[107] = loop.true_last;
    bool found = false;
    for (const auto& c : closer.Search(optimized)) found |= c.from_id == 100 && c.verified;
    EXPECT_TRUE(found);
  }
  // S = 2: odd keyframes are never candidates; separation: nothing within 10 m of path.
  {
    LoopClosureConfig config = EstimateRegistration();
    config.max_distance_m = 20.0;
    config.min_view_overlap = 0.0;
    config.sample_every = 2;
    config.max_verified = 100;
    LoopCloser closer(config, Planar());
    for (auto& k : loop.keyframes) closer.AddKeyframe(k);
    for (const auto& c : closer.Search({})) {
      EXPECT_EQ((c.from_id - 100) % 2, 0u);
      EXPECT_GE(loop.keyframes.back().path_length_m -
                    loop.keyframes[c.from_id - 100].path_length_m,
                config.min_separation_m);
    }
  }
  // Disabled: nothing.
  LoopClosureConfig off;
  off.enabled = false;
  LoopCloser closer(off, Planar());
  for (auto& k : loop.keyframes) closer.AddKeyframe(k);
  EXPECT_TRUE(closer.Search({}).empty());
}

// The default for planar trajectories: two laps of a circle in the room, the second drifting
// away; at the end of the second lap the submap search matches the keyframe against the first
// lap's submaps (correlative, best score first) and verifies closures that measure the true
// relative pose, not the drifted estimate's.
TEST(LoopCloser, PlanarSubmapSearchClosesTheSecondLapOnTheFirst) {
  std::vector<LoopKeyframe> keyframes;
  std::vector<Pose3> truths;
  double travelled = 0.0;
  const int per_lap = 32;
  for (int k = 0; k <= 2 * per_lap; ++k) {
    const double a = 2 * M_PI * k / per_lap;
    const Pose3 truth = PoseFromPlanar(2.5 * std::cos(a), 2.0 * std::sin(a), a + M_PI / 2);
    if (k > 0) travelled += (truth.translation - truths.back().translation).norm();
    // The odometry drifts during the second lap: 1.2 m and 3 degrees by its end.
    const double f = std::max(0, k - per_lap) / static_cast<double>(per_lap);
    LoopKeyframe kf;
    kf.id = 1000 + k;
    kf.stamp_ns = int64_t{k} * 1'000'000'000;
    kf.T_map_odometry = PoseFromPlanar(1.0 * f, -0.7 * f, 0.05 * f) * truth;
    kf.path_length_m = travelled;
    kf.points_base = PlanarRoomFrom(truth);
    keyframes.push_back(std::move(kf));
    truths.push_back(truth);
  }
  LoopClosureConfig config;
  ASSERT_TRUE(config.planar_submaps_only);
  LoopCloser closer(config, Planar());
  for (auto& k : keyframes) closer.AddKeyframe(k);
  const std::vector<LoopCandidate> candidates = closer.Search({});
  size_t verified = 0;
  for (const LoopCandidate& c : candidates) {
    if (!c.verified) continue;
    ++verified;
    EXPECT_EQ(c.to_id, 1000u + 2 * per_lap);
    EXPECT_NE(c.reason.find("submap search"), std::string::npos) << c.reason;
    const size_t from = c.from_id - 1000;
    ASSERT_LT(from, static_cast<size_t>(per_lap)) << "a closure with the first lap";
    const Pose3 truth = truths[from].Inverse() * truths.back();
    EXPECT_POSE_NEAR(c.edge.T_from_to, truth, 0.05, 0.5) << "from keyframe " << from;
    EXPECT_TRUE(graph::ValidateEdgeContent(c.edge).ok());
  }
  EXPECT_GE(verified, 1u);
  EXPECT_LE(verified, static_cast<size_t>(config.max_verified));
}

// Place recognition gives closures without a proximity prior: one is a revisit only when the
// drift between the two keyframes explains how far it lies from the estimates.
TEST(LoopCloser, ARecognisedPlaceIsARevisitOnlyIfDriftExplainsHowFarItMovesTheEstimates) {
  const Pose3 drift = PoseFromPlanar(0.4, -0.3, 0.05);
  Loop loop = MakeLoop(drift);
  LoopClosureConfig config;  // max_drift_per_m 0.1: 2.3 m over the loop's 23.2 m of path
  LoopCloser closer(config, Planar());
  for (auto& k : loop.keyframes) closer.AddKeyframe(k);
  const double path_m = loop.keyframes.back().path_length_m - loop.keyframes.front().path_length_m;
  ASSERT_NEAR(path_m, 23.17, 0.01);
  const Pose3 revisit = loop.keyframes[0].T_map_odometry.Inverse() * loop.true_last;
  EXPECT_EQ(closer.UnexplainedByDrift(100, revisit, {}), std::nullopt) << "0.5 m of drift over 23.2 m";
  // A look-alike room 3 m beside the revisit registers as well as it would.
  const Pose3 look_alike = revisit * PoseFromPlanar(0.0, 3.0, 0.0);
  const std::optional<std::string> why = closer.UnexplainedByDrift(100, look_alike, {});
  ASSERT_TRUE(why.has_value());
  EXPECT_NE(why->find("drift over 23.2 m"), std::string::npos) << *why;
  // The same with the backend's poses, which have removed the drift: the revisit agrees with
  // them, the look-alike does not.
  std::unordered_map<uint64_t, Pose3> optimized;
  optimized[107] = loop.true_last;
  EXPECT_EQ(closer.UnexplainedByDrift(100, revisit, optimized), std::nullopt);
  EXPECT_TRUE(closer.UnexplainedByDrift(100, look_alike, optimized).has_value());
  // Over a shorter path less drift is allowed: 3 m of it over 3.4 m of path (keyframe 106, 20 m
  // along; 0.34 m allowed) is not explained; 0.2 m is.
  const Pose3 to_106 = loop.keyframes[6].T_map_odometry.Inverse() * loop.true_last;
  EXPECT_TRUE(closer.UnexplainedByDrift(106, to_106 * PoseFromPlanar(0.0, 3.0, 0.0), optimized).has_value());
  EXPECT_EQ(closer.UnexplainedByDrift(106, to_106 * PoseFromPlanar(0.2, 0.0, 0.0), optimized), std::nullopt);
  // Another trajectory's keyframe is not this closer's to judge.
  EXPECT_EQ(closer.UnexplainedByDrift(999, look_alike, {}), std::nullopt);
}

// A corridor 30 m long and 3 m wide: nothing fixes the motion along its axis (x).
std::vector<Eigen::Vector3d> CorridorFrom(const Pose3& T_world_base) {
  const Pose3 T_base_world = T_world_base.Inverse();
  std::vector<Eigen::Vector3d> base;
  for (double a = -15; a <= 15; a += 0.05) {
    base.push_back(T_base_world * Eigen::Vector3d(a, -1.5, 0));
    base.push_back(T_base_world * Eigen::Vector3d(a, 1.5, 0));
  }
  return base;
}

TEST(LoopCloser, ADegenerateClosureKeepsTheGuessAlongTheUnobservedAxisWithItsUncertainty) {
  const Pose3 T_world_candidate = PoseFromPlanar(0.0, 0.0, 0.0);
  const Pose3 T_world_query = PoseFromPlanar(0.6, 0.25, 0.04);
  const Pose3 truth = T_world_candidate.Inverse() * T_world_query;
  // The estimates put the query 0.8 m further along the corridor, 0.1 m to the side, turned.
  const Pose3 guess = truth * PoseFromPlanar(0.8, -0.1, 0.02);
  const registration::PreparedCloud query(CorridorFrom(T_world_query), Planar().covariance_neighbors, 1, true);
  const double max_correction_m = 5.0;
  LoopClosureConfig config;
  // Planar degenerate closures are refused by default (LoopClosureConfig::accept_degenerate_planar).
  const Verification by_default = VerifyClosure(query, 7, CorridorFrom(T_world_candidate), 3, guess,
                                                max_correction_m, graph::EdgeKind::kLoop, config, Planar());
  EXPECT_FALSE(by_default.verified);
  EXPECT_EQ(by_default.reason, "registration is degenerate");
  config.accept_degenerate_planar = true;
  const Verification v = VerifyClosure(query, 7, CorridorFrom(T_world_candidate), 3, guess, max_correction_m,
                                       graph::EdgeKind::kLoop, config, Planar());
  ASSERT_TRUE(v.verified) << v.reason;
  EXPECT_TRUE(v.registration.degenerate);
  EXPECT_TRUE(graph::ValidateEdgeContent(v.edge).ok());
  // Across the corridor and in yaw the registration measures the truth; along it the guess stands.
  const Pose3 error = truth.Inverse() * v.edge.T_from_to;
  const Eigen::Vector3d e = PlanarFromPose(error);
  const Eigen::Vector3d guess_error = PlanarFromPose(truth.Inverse() * guess);
  EXPECT_NEAR(e.z(), 0.0, 0.2 * M_PI / 180);
  const Eigen::Vector2d axis(1.0, 0.0);  // the corridor's axis, in the candidate's frame
  const Eigen::Vector2d offset = (v.edge.T_from_to.translation - truth.translation).head<2>();
  EXPECT_NEAR(offset.dot(Eigen::Vector2d(-axis.y(), axis.x())), 0.0, 0.02);
  EXPECT_NEAR(offset.dot(axis), (guess.translation - truth.translation).head<2>().dot(axis), 0.05)
      << "guess off by " << guess_error.transpose();
  // The information along the axis (in the query's frame, the perturbation's) is the guess's.
  const Eigen::Matrix3d& info = v.edge.information;
  const Eigen::Vector2d axis_query = (T_world_query.rotation.inverse() * Eigen::Vector3d(1, 0, 0)).head<2>();
  const double along = axis_query.dot(info.topLeftCorner<2, 2>() * axis_query);
  EXPECT_NEAR(along, 1.0 / (max_correction_m * max_correction_m), 1e-3);
  const Eigen::Vector2d across(-axis_query.y(), axis_query.x());
  EXPECT_GT(across.dot(info.topLeftCorner<2, 2>() * across), 1e4);

  // Refused when asked to (place recognition, whose guess has no translation, does).
  config.accept_degenerate_planar = false;
  const Verification refused = VerifyClosure(query, 7, CorridorFrom(T_world_candidate), 3, guess,
                                             max_correction_m, graph::EdgeKind::kLoop, config, Planar());
  EXPECT_FALSE(refused.verified);
  EXPECT_EQ(refused.reason, "registration is degenerate");
}

// A room (8 x 6 x 3 m) with a table whose top is a 0.1 m slab (0.7-0.8 m high, 3 x 2 m), in
// the base frame of a robot at `T_world_base`: a sensor mounted low sees the slab's underside
// only, one mounted high its top only. 1 cm noise.
std::vector<Eigen::Vector3d> RoomWithTableSeenFrom(const Pose3& T_world_base, bool from_above, uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> u(0.0, 1.0);
  std::normal_distribution<double> noise(0.0, 0.01);
  const Pose3 T_base_world = T_world_base.Inverse();
  std::vector<Eigen::Vector3d> points;
  const auto plane = [&](Eigen::Vector3d origin, Eigen::Vector3d a, Eigen::Vector3d b, int n) {
    for (int i = 0; i < n; ++i) {
      points.push_back(T_base_world * (origin + u(rng) * a + u(rng) * b + Eigen::Vector3d(noise(rng), noise(rng), noise(rng))));
    }
  };
  plane({-4, -3, 0}, {8, 0, 0}, {0, 6, 0}, 3000);  // floor
  plane({-4, -3, 3}, {8, 0, 0}, {0, 6, 0}, 3000);  // ceiling
  plane({-4, -3, 0}, {8, 0, 0}, {0, 0, 3}, 1500);  // walls
  plane({-4, 3, 0}, {8, 0, 0}, {0, 0, 3}, 1500);
  plane({-4, -3, 0}, {0, 6, 0}, {0, 0, 3}, 1500);
  plane({4, -3, 0}, {0, 6, 0}, {0, 0, 3}, 1500);
  plane({-1.5, -1, from_above ? 0.8 : 0.7}, {3, 0, 0}, {0, 2, 0}, 6000);  // the slab's face in view
  return points;
}

// Robots of a fleet may carry their sensors differently: the other robot's keyframe must be
// seen from its own sensor. Oriented towards the querying robot's low sensor instead, the top
// of the table it saw from above would face down like the underside the query saw, and the two
// faces would pair.
TEST(LoopCloser, TheCandidatesCloudIsSeenFromItsOwnRobotsSensor) {
  const Pose3 T_world_candidate = PoseFromPlanar(-1.0, -0.3, -0.2);
  const Pose3 T_world_query = PoseFromPlanar(1.0, 0.5, 0.3);
  const Pose3 truth = T_world_candidate.Inverse() * T_world_query;
  const Eigen::Vector3d low_sensor(0.0, 0.0, 0.4), high_sensor(0.0, 0.0, 2.2);
  registration::RegistrationConfig registration;
  registration.same_side_pairs_only = true;
  registration.viewpoint = low_sensor;  // the query's
  const registration::PreparedCloud query(
      registration::VoxelDownsample(RoomWithTableSeenFrom(T_world_query, false, 7), 0.1), registration.covariance_neighbors,
      2, false, low_sensor);
  const std::vector<Eigen::Vector3d> candidate =
      registration::VoxelDownsample(RoomWithTableSeenFrom(T_world_candidate, true, 8), 0.1);
  LoopClosureConfig config;
  const Pose3 guess = truth * PoseFromPlanar(0.15, -0.1, 0.03);
  const auto height_error = [&](const std::optional<Eigen::Vector3d>& candidate_viewpoint) {
    const Verification v = VerifyClosure(query, 7, candidate, 3, guess, 3.0, graph::EdgeKind::kInterRobot, config,
                                         registration, candidate_viewpoint);
    EXPECT_TRUE(v.verified) << v.reason;
    return std::abs(v.registration.T_target_source.translation.z() - truth.translation.z());
  };
  // Measured: 0.1 mm off in height from its own sensor, 19 mm from the query's.
  const double own_sensor = height_error(high_sensor);
  const double query_sensor = height_error(std::nullopt);
  EXPECT_LT(own_sensor, 0.005);
  EXPECT_GT(query_sensor, 0.01) << "the scene must show the faces' pull for the check to mean anything";
}

// A corridor turned end for end (a recognised place's guess may be): registered from there its
// long walls pair, and the overlap bar of place recognition lets it through; the share of the
// query on the candidate's surfaces does not.
TEST(LoopCloser, ALookAlikeTheOverlapBarLetsThroughIsRefusedOffTheCandidatesSurfaces) {
  const ::tether::testing::CorridorLookAlike corridor = ::tether::testing::MakeCorridorLookAlike(5, 6);
  const Pose3& truth = corridor.truth;
  const Pose3& turned = corridor.turned;
  registration::RegistrationConfig registration;
  const registration::PreparedCloud query(registration::VoxelDownsample(corridor.query_points, 0.15),
                                          registration.covariance_neighbors, 2);
  const std::vector<Eigen::Vector3d> candidate = registration::VoxelDownsample(corridor.candidate_points, 0.15);
  LoopClosureConfig config;
  config.min_verified_overlap = 0.85;
  const Verification look_alike = VerifyClosure(query, 7, candidate, 3, turned, 3.0, graph::EdgeKind::kInterRobot,
                                                config, registration);
  ASSERT_TRUE(look_alike.verified) << "the overlap bar alone must let it through: " << look_alike.reason;
  EXPECT_GT(look_alike.edge.T_from_to.rotation.angularDistance(truth.rotation), 3.0);
  EXPECT_LT(look_alike.surface_agreement, 0.0) << "not asked for";

  config.min_surface_agreement = 0.8;
  const Verification refused = VerifyClosure(query, 7, candidate, 3, turned, 3.0, graph::EdgeKind::kInterRobot,
                                             config, registration);
  EXPECT_FALSE(refused.verified);
  EXPECT_LT(refused.surface_agreement, 0.8);
  EXPECT_NE(refused.reason.find("on the candidate's surfaces, below 80 %"), std::string::npos) << refused.reason;
  // The true place passes both bars.
  const Verification place = VerifyClosure(query, 7, candidate, 3, truth * PoseFromPlanar(0.2, -0.1, 0.05), 3.0,
                                           graph::EdgeKind::kInterRobot, config, registration);
  ASSERT_TRUE(place.verified) << place.reason;
  EXPECT_GT(place.surface_agreement, 0.95);
  EXPECT_TRUE(::tether::testing::PoseNear(place.edge.T_from_to, truth, 0.02, 0.2));
}

// Point-to-line ICP on laser scans often ends creeping or cycling in sub-millimetre steps
// short of its tolerance; a planar closure is judged on where it ended (here: cut short at a
// single iteration a pass, already within 1 cm), a refusal for that alone only when asked.
TEST(LoopCloser, APlanarRegistrationThatRanOutOfIterationsIsJudgedOnItsResult) {
  const Pose3 T_world_candidate = PoseFromPlanar(0.0, 0.0, 0.0);
  const Pose3 T_world_query = PoseFromPlanar(0.7, -0.4, 0.1);
  const Pose3 truth = T_world_candidate.Inverse() * T_world_query;
  const Pose3 guess = truth * PoseFromPlanar(0.15, -0.1, 0.02);
  registration::RegistrationConfig few_iterations = Planar();
  few_iterations.max_iterations = 1;
  const registration::PreparedCloud query(PlanarRoomFrom(T_world_query), few_iterations.covariance_neighbors, 1, true);
  LoopClosureConfig config;
  const Verification v = VerifyClosure(query, 7, PlanarRoomFrom(T_world_candidate), 3, guess, 5.0, graph::EdgeKind::kLoop,
                                       config, few_iterations);
  EXPECT_FALSE(v.registration.converged);
  ASSERT_TRUE(v.verified) << v.reason;
  const Eigen::Vector3d error = PlanarFromPose(truth.Inverse() * v.edge.T_from_to);
  EXPECT_LT(error.head<2>().norm(), 0.01) << error.transpose();
  EXPECT_LT(std::abs(error.z()), 0.2 * M_PI / 180);

  config.accept_unconverged_planar = false;
  const Verification refused = VerifyClosure(query, 7, PlanarRoomFrom(T_world_candidate), 3, guess, 5.0,
                                             graph::EdgeKind::kLoop, config, few_iterations);
  EXPECT_FALSE(refused.verified);
  EXPECT_EQ(refused.reason, "registration did not converge");
}

}  // namespace
}  // namespace tether::loops
