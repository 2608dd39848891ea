#include "frontend/store/scan_store.h"

#include <gtest/gtest.h>

#include "common/store/sqlite_db.h"
#include "tests/test_util.h"

namespace tether::frontend {
namespace {

Pose3 PoseAlongX(double x, double yaw) {
  return Pose3{Eigen::Quaterniond(Eigen::AngleAxisd(yaw, Eigen::Vector3d::UnitZ())), Eigen::Vector3d(x, 0.5, 0.0)};
}

void ExpectSamePose(const Pose3& a, const Pose3& b) {
  EXPECT_TRUE(a.translation.isApprox(b.translation)) << a.translation.transpose() << " vs " << b.translation.transpose();
  EXPECT_TRUE(a.rotation.isApprox(b.rotation));
}

// A trajectory without scans whose odometry state carries every optional part.
TrajectoryRecord TrajectoryWithWheelState() {
  TrajectoryRecord r;
  r.map = "site";
  r.name = "rover";
  r.planar = true;
  r.state.T_map_reference = PoseAlongX(1.0, 0.1);
  r.state.T_map_last = PoseAlongX(2.0, 0.2);
  r.state.T_map_before_last = PoseAlongX(1.5, 0.15);
  r.state.T_odom_last = PoseAlongX(2.1, 0.25);
  r.state.T_odom_reference = PoseAlongX(1.1, 0.12);
  r.state.next_is_keyframe = true;
  return r;
}

// Cuts every trajectory's state blob to its first `bytes` bytes, as a store written by an
// earlier layout would hold it.
void TruncateStates(const std::string& dir, int bytes) {
  auto db = sqlite::Database::Open(dir, "frontend.db", "");
  ASSERT_TRUE(db.ok()) << db.status();
  sqlite::Statement q(**db, "UPDATE trajectories SET state = substr(state, 1, ?)");
  ASSERT_TRUE(q.ok());
  q.Bind(1, int64_t{bytes});
  ASSERT_TRUE(q.Run().ok());
}

TEST(ScanStore, TheOdometryStateRoundTripsWithTheWheelsAtTheKeyframe) {
  testing::TempDir dir;
  const TrajectoryRecord written = TrajectoryWithWheelState();
  {
    auto store = ScanStore::Open(dir.path());
    ASSERT_TRUE(store.ok()) << store.status();
    ASSERT_TRUE((*store)->CreateTrajectory(written).ok());
  }
  auto store = ScanStore::Open(dir.path());
  ASSERT_TRUE(store.ok()) << store.status();
  auto read = (*store)->LoadTrajectory("site", "rover");
  ASSERT_TRUE(read.ok()) << read.status();
  ASSERT_TRUE(read->has_value());
  const odometry::OdometryState& s = (*read)->state;
  ExpectSamePose(s.T_map_reference, written.state.T_map_reference);
  ExpectSamePose(s.T_map_last, written.state.T_map_last);
  ExpectSamePose(s.T_map_before_last, written.state.T_map_before_last);
  ASSERT_TRUE(s.T_odom_last.has_value());
  ExpectSamePose(*s.T_odom_last, *written.state.T_odom_last);
  ASSERT_TRUE(s.T_odom_reference.has_value());
  ExpectSamePose(*s.T_odom_reference, *written.state.T_odom_reference);
  EXPECT_TRUE(s.next_is_keyframe);
}

// A store written before the odometry kept the wheels' pose at the keyframe holds 30 doubles
// of state: it still opens, everything it held reads back, and the wheels' reference is unset
// (they join at the next keyframe).
TEST(ScanStore, AStateWrittenBeforeTheWheelReferenceReadsWithTheReferenceUnset) {
  testing::TempDir dir;
  const TrajectoryRecord written = TrajectoryWithWheelState();
  {
    auto store = ScanStore::Open(dir.path());
    ASSERT_TRUE(store.ok()) << store.status();
    ASSERT_TRUE((*store)->CreateTrajectory(written).ok());
  }
  TruncateStates(dir.path(), 30 * sizeof(double));
  auto store = ScanStore::Open(dir.path());
  ASSERT_TRUE(store.ok()) << store.status();
  auto read = (*store)->LoadTrajectory("site", "rover");
  ASSERT_TRUE(read.ok()) << read.status();
  ASSERT_TRUE(read->has_value());
  const odometry::OdometryState& s = (*read)->state;
  ExpectSamePose(s.T_map_reference, written.state.T_map_reference);
  ExpectSamePose(s.T_map_last, written.state.T_map_last);
  ExpectSamePose(s.T_map_before_last, written.state.T_map_before_last);
  ASSERT_TRUE(s.T_odom_last.has_value());
  ExpectSamePose(*s.T_odom_last, *written.state.T_odom_last);
  EXPECT_FALSE(s.T_odom_reference.has_value());
  EXPECT_TRUE(s.next_is_keyframe);
}

// Any other length is damage, reported as such rather than read as a state.
TEST(ScanStore, AStateOfAnyOtherLengthIsReportedAsDataLoss) {
  testing::TempDir dir;
  {
    auto store = ScanStore::Open(dir.path());
    ASSERT_TRUE(store.ok()) << store.status();
    ASSERT_TRUE((*store)->CreateTrajectory(TrajectoryWithWheelState()).ok());
  }
  TruncateStates(dir.path(), 29 * sizeof(double));
  auto store = ScanStore::Open(dir.path());
  ASSERT_TRUE(store.ok()) << store.status();
  auto read = (*store)->LoadTrajectory("site", "rover");
  ASSERT_FALSE(read.ok());
  EXPECT_EQ(read.status().code(), absl::StatusCode::kDataLoss);
  EXPECT_NE(read.status().message().find("rover state"), std::string::npos) << read.status();
}

}  // namespace
}  // namespace tether::frontend
