#include "common/eval/trajectory_metrics.h"

#include <gtest/gtest.h>

#include <fstream>
#include <random>

#include "common/eval/plot_png.h"
#include "tests/test_util.h"

namespace tether::eval {
namespace {

// A wandering 3D trajectory, 0.1 s and about 1 m per step.
io::Trajectory Wander(size_t n, bool planar) {
  std::mt19937 rng(3);
  std::normal_distribution<double> turn(0.0, 0.05);
  io::Trajectory t;
  Pose3 T = Pose3::Identity();
  for (size_t i = 0; i < n; ++i) {
    t.push_back({0.1 * i, T});
    const Eigen::Vector3d w = planar ? Eigen::Vector3d(0, 0, turn(rng))
                                     : Eigen::Vector3d(turn(rng), turn(rng), turn(rng));
    T = T * Pose3{Eigen::Quaterniond(Eigen::AngleAxisd(w.norm(), w.normalized())),
                  Eigen::Vector3d(1.0, 0, 0)};
  }
  return t;
}

io::Trajectory Moved(const io::Trajectory& t, const Pose3& motion, double scale = 1.0) {
  io::Trajectory out = t;
  for (auto& p : out) {
    p.T_world_body.translation = scale * (motion.rotation * p.T_world_body.translation) +
                                 motion.translation;
    p.T_world_body.rotation = motion.rotation * p.T_world_body.rotation;
  }
  return out;
}

TEST(Ate, RigidlyMovedCopyHasZeroErrorInSe3AndSe2) {
  const io::Trajectory truth = Wander(300, false);
  const Pose3 motion{Eigen::Quaterniond(Eigen::AngleAxisd(0.8, Eigen::Vector3d(1, 2, 3).normalized())),
                     Eigen::Vector3d(5, -7, 2)};
  const io::Trajectory estimate = Moved(truth, motion);
  auto ate = ComputeAte(estimate, truth, AssociateByStamp(estimate, truth, 0.01), {});
  ASSERT_TRUE(ate.ok());
  EXPECT_EQ(ate->matched, 300u);
  EXPECT_LT(ate->translation_m.max, 1e-9);
  EXPECT_LT(ate->rotation_deg.max, 1e-6);

  const io::Trajectory flat = Wander(300, true);
  const io::Trajectory flat_moved = Moved(flat, PoseFromPlanar(3, 4, 1.2));
  auto ate2 = ComputeAte(flat_moved, flat, AssociateByStamp(flat_moved, flat, 0.01), {true, false});
  ASSERT_TRUE(ate2.ok());
  EXPECT_LT(ate2->translation_m.max, 1e-9);
}

TEST(Ate, ScaleIsRecoveredWhenAsked) {
  const io::Trajectory truth = Wander(200, false);
  const io::Trajectory scaled = Moved(truth, Pose3::Identity(), 0.5);
  auto rigid = ComputeAte(scaled, truth, AssociateByStamp(scaled, truth, 0.01), {});
  auto similar = ComputeAte(scaled, truth, AssociateByStamp(scaled, truth, 0.01), {false, true});
  ASSERT_TRUE(rigid.ok() && similar.ok());
  EXPECT_GT(rigid->translation_m.rmse, 1.0);
  EXPECT_NEAR(similar->scale, 2.0, 1e-9);
  EXPECT_LT(similar->translation_m.max, 1e-9);
}

TEST(Ate, KnownOffsetGivesKnownStatistics) {
  // Truth on a square; the estimate moves each pose by +-0.2 m in z alternately, which no
  // rigid motion removes (see TrajectoryError tests for the same construction).
  io::Trajectory truth, estimate;
  const double xy[4][2] = {{0, 0}, {10, 0}, {10, 10}, {0, 10}};
  for (int i = 0; i < 4; ++i) {
    Pose3 T;
    T.translation = Eigen::Vector3d(xy[i][0], xy[i][1], 0);
    truth.push_back({double(i), T});
    T.translation.z() = i % 2 ? 0.2 : -0.2;
    estimate.push_back({double(i) + 0.005, T});
  }
  estimate.push_back({99.0, Pose3::Identity()});  // no partner in time
  const Association a = AssociateByStamp(estimate, truth, 0.01);
  EXPECT_EQ(a.unmatched, 1u);
  auto ate = ComputeAte(estimate, truth, a, {});
  ASSERT_TRUE(ate.ok());
  EXPECT_NEAR(ate->translation_m.rmse, 0.2, 1e-9);
  EXPECT_NEAR(ate->translation_m.median, 0.2, 1e-9);
  EXPECT_NEAR(ate->translation_m.std_dev, 0.0, 1e-6);
}

TEST(Rpe, ScaledStraightLineHasOnePercentDrift) {
  io::Trajectory truth, estimate;
  for (int i = 0; i <= 1000; ++i) {
    Pose3 T;
    T.translation.x() = i;  // 1 m per step along x
    truth.push_back({double(i), T});
    T.translation.x() = 1.01 * i;
    estimate.push_back({double(i), T});
  }
  const RpeResult rpe = ComputeKittiRpe(estimate, truth, AssociateByStamp(estimate, truth, 0.01),
                                        {100, 200, 400});
  ASSERT_EQ(rpe.by_length.size(), 3u);
  EXPECT_NEAR(rpe.translation_percent, 1.0, 1e-9);
  EXPECT_NEAR(rpe.rotation_deg_per_100m, 0.0, 1e-9);
  EXPECT_GT(rpe.segments, 100u);
}

TEST(Rpe, ConstantYawRateErrorIsItsRate) {
  // Straight truth; the estimate turns by 0.01 deg per metre: rotation drift 1 deg / 100 m.
  io::Trajectory truth, estimate;
  Pose3 E = Pose3::Identity();
  const Pose3 step = PoseFromPlanar(1.0, 0.0, 0.01 * M_PI / 180.0);
  for (int i = 0; i <= 600; ++i) {
    truth.push_back({double(i), PoseFromPlanar(i, 0, 0)});
    estimate.push_back({double(i), E});
    E = E * step;
  }
  const RpeResult rpe = ComputeKittiRpe(estimate, truth, AssociateByStamp(estimate, truth, 0.01),
                                        {100, 200});
  EXPECT_NEAR(rpe.rotation_deg_per_100m, 1.0, 1e-6);
}

TEST(Relations, KnownRelativeErrorIsReported) {
  const io::Trajectory estimate = Wander(100, true);
  std::vector<io::Relation> relations;
  for (size_t i = 0; i + 5 < estimate.size(); i += 5) {
    io::Relation r;
    r.t1_s = estimate[i].stamp_s + 0.03;  // within the 0.1 s matching tolerance
    r.t2_s = estimate[i + 5].stamp_s;
    // The truth differs from the estimate's relative pose by 0.1 m in x and 2 degrees of yaw.
    const Pose3 rel = estimate[i].T_world_body.Inverse() * estimate[i + 5].T_world_body;
    const Eigen::Vector3d xyt = PlanarFromPose(rel);
    r.T_1_2 = PoseFromPlanar(xyt[0] + 0.1, xyt[1], xyt[2] + 2.0 * M_PI / 180.0);
    relations.push_back(r);
  }
  io::Relation unmatched;
  unmatched.t1_s = 1000.0;
  unmatched.t2_s = 1001.0;
  relations.push_back(unmatched);
  const RelationsResult result = ComputeRelationsError(estimate, relations, 0.1);
  EXPECT_EQ(result.total, relations.size());
  EXPECT_EQ(result.matched, relations.size() - 1);
  EXPECT_NEAR(result.translation_m.mean, 0.1, 1e-9);
  EXPECT_NEAR(result.translation_m.max, 0.1, 1e-9);
  EXPECT_NEAR(result.rotation_deg.mean, 2.0, 1e-9);
}

TEST(Stamps, OfPosesAtOneStampTheFirstIsKept) {
  io::Trajectory t = Wander(6, true);
  t[3].stamp_s = t[2].stamp_s;
  t[5].stamp_s = t[2].stamp_s;
  const io::Trajectory original = t;
  EXPECT_EQ(KeepFirstPoseAtEachStamp(&t), 2u);
  ASSERT_EQ(t.size(), 4u);
  EXPECT_EQ(t[2].stamp_s, original[2].stamp_s);
  EXPECT_EQ(t[2].T_world_body.translation, original[2].T_world_body.translation);
  EXPECT_EQ(t[3].stamp_s, original[4].stamp_s);
  io::Trajectory distinct = Wander(5, true);
  EXPECT_EQ(KeepFirstPoseAtEachStamp(&distinct), 0u);
  EXPECT_EQ(distinct.size(), 5u);
}

TEST(Plot, WritesAPngWithRoundGridSpacing) {
  testing::TempDir dir;
  PlotLayer layer;
  layer.polylines = {{Eigen::Vector2d(0, 0), Eigen::Vector2d(37, 12)}};
  auto spacing = WriteTopViewPng(dir.path() + "/p.png", {layer}, 200, 100);
  ASSERT_TRUE(spacing.ok()) << spacing.status();
  EXPECT_EQ(*spacing, 5.0);
  std::ifstream png(dir.path() + "/p.png", std::ios::binary);
  char magic[8];
  png.read(magic, 8);
  EXPECT_EQ(std::string(magic + 1, 3), "PNG");
  EXPECT_FALSE(WriteTopViewPng(dir.path() + "/q.png", {}, 10, 10).ok());
}

}  // namespace
}  // namespace tether::eval
