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
  r.state.last_interval_s = 0.1;
  return r;
}

// Writes `written` into a fresh store in `dir`, cuts its state blob to its first `state_bytes`
// bytes when that is above 0 (as a store written by an earlier layout holds it), reopens the
// store and reads the trajectory back.
absl::StatusOr<std::optional<TrajectoryRecord>> StoredAndReadBack(const std::string& dir, const TrajectoryRecord& written,
                                                                  int state_bytes) {
  {
    auto store = ScanStore::Open(dir);
    if (!store.ok()) return store.status();
    if (auto s = (*store)->CreateTrajectory(written); !s.ok()) return s;
  }
  if (state_bytes > 0) {
    auto db = sqlite::Database::Open(dir, "frontend.db", "");
    if (!db.ok()) return db.status();
    sqlite::Statement q(**db, "UPDATE trajectories SET state = substr(state, 1, ?)");
    if (!q.ok()) return (*db)->PrepareError();
    q.Bind(1, int64_t{state_bytes});
    if (auto s = q.Run(); !s.ok()) return s;
  }
  auto store = ScanStore::Open(dir);
  if (!store.ok()) return store.status();
  return (*store)->LoadTrajectory(written.map, written.name);
}

// The parts of the state every layout holds.
void ExpectSameStateButTheWheelReference(const odometry::OdometryState& read, const odometry::OdometryState& written) {
  ExpectSamePose(read.T_map_reference, written.T_map_reference);
  ExpectSamePose(read.T_map_last, written.T_map_last);
  ExpectSamePose(read.T_map_before_last, written.T_map_before_last);
  ASSERT_TRUE(read.T_odom_last.has_value());
  ExpectSamePose(*read.T_odom_last, *written.T_odom_last);
  EXPECT_EQ(read.next_is_keyframe, written.next_is_keyframe);
}

TEST(ScanStore, TheOdometryStateRoundTripsWithTheWheelsAtTheKeyframe) {
  testing::TempDir dir;
  const TrajectoryRecord written = TrajectoryWithWheelState();
  auto read = StoredAndReadBack(dir.path(), written, 0);
  ASSERT_TRUE(read.ok()) << read.status();
  ASSERT_TRUE(read->has_value());
  ExpectSameStateButTheWheelReference((*read)->state, written.state);
  ASSERT_TRUE((*read)->state.T_odom_reference.has_value());
  ExpectSamePose(*(*read)->state.T_odom_reference, *written.state.T_odom_reference);
  EXPECT_EQ((*read)->state.last_interval_s, written.state.last_interval_s);
}

// A store written before the odometry predicted with constant velocity in time holds 38
// doubles: the wheels' reference reads back, the last interval reads as unknown.
TEST(ScanStore, AStateWrittenBeforeTheIntervalReadsWithTheIntervalUnknown) {
  testing::TempDir dir;
  const TrajectoryRecord written = TrajectoryWithWheelState();
  auto read = StoredAndReadBack(dir.path(), written, 38 * sizeof(double));
  ASSERT_TRUE(read.ok()) << read.status();
  ASSERT_TRUE(read->has_value());
  ExpectSameStateButTheWheelReference((*read)->state, written.state);
  ASSERT_TRUE((*read)->state.T_odom_reference.has_value());
  EXPECT_EQ((*read)->state.last_interval_s, 0.0);
}

// A store written before the odometry kept the wheels' pose at the keyframe holds 30 doubles
// of state: it still opens, everything it held reads back, and the wheels' reference is unset
// (they join at the next keyframe).
TEST(ScanStore, AStateWrittenBeforeTheWheelReferenceReadsWithTheReferenceUnset) {
  testing::TempDir dir;
  const TrajectoryRecord written = TrajectoryWithWheelState();
  auto read = StoredAndReadBack(dir.path(), written, 30 * sizeof(double));
  ASSERT_TRUE(read.ok()) << read.status();
  ASSERT_TRUE(read->has_value());
  ExpectSameStateButTheWheelReference((*read)->state, written.state);
  EXPECT_FALSE((*read)->state.T_odom_reference.has_value());
}

// Any other length is damage, reported as such rather than read as a state.
TEST(ScanStore, AStateOfAnyOtherLengthIsReportedAsDataLoss) {
  testing::TempDir dir;
  auto read = StoredAndReadBack(dir.path(), TrajectoryWithWheelState(), 29 * sizeof(double));
  ASSERT_FALSE(read.ok());
  EXPECT_EQ(read.status().code(), absl::StatusCode::kDataLoss);
  EXPECT_NE(read.status().message().find("rover state"), std::string::npos) << read.status();
}

// Loop candidates keep the surface agreement of a recognised place, -1 where none was
// measured; a store written before the column existed opens with its candidates "not
// measured", and takes new ones with theirs.
TEST(ScanStore, LoopCandidatesKeepTheirSurfaceAgreementAndOlderStoresGainTheColumn) {
  testing::TempDir dir;
  TrajectoryRecord trajectory = TrajectoryWithWheelState();
  const auto commit_with_loops = [&](uint64_t scan_id, std::vector<LoopRecord> loops) {
    auto store = ScanStore::Open(dir.path());
    if (!store.ok()) return store.status();
    ScanCommit c;
    c.scan.map = trajectory.map;
    c.scan.trajectory = trajectory.name;
    c.scan.scan_id = scan_id;
    c.state_after = trajectory.state;
    c.loop_records = std::move(loops);
    return (*store)->Commit(c);
  };
  const auto read_back = [&]() -> absl::StatusOr<std::vector<LoopRecord>> {
    auto store = ScanStore::Open(dir.path());
    if (!store.ok()) return store.status();
    return (*store)->Loops(trajectory.map, "");
  };
  {
    auto store = ScanStore::Open(dir.path());
    ASSERT_TRUE(store.ok()) << store.status();
    ASSERT_TRUE((*store)->CreateTrajectory(trajectory).ok());
  }
  LoopRecord recognised;
  recognised.trajectory = trajectory.name;
  recognised.from_id = 3;
  recognised.to_id = 9;
  recognised.surface_agreement = 0.91;
  LoopRecord proximity = recognised;
  proximity.from_id = 4;
  proximity.surface_agreement = -1.0;
  ASSERT_TRUE(commit_with_loops(0, {recognised, proximity}).ok());
  auto loops = read_back();
  ASSERT_TRUE(loops.ok()) << loops.status();
  ASSERT_EQ(loops->size(), 2u);
  EXPECT_DOUBLE_EQ((*loops)[0].surface_agreement, 0.91);
  EXPECT_DOUBLE_EQ((*loops)[1].surface_agreement, -1.0);

  // The layout before the column: dropped again, as an older store lacks it.
  {
    auto db = sqlite::Database::Open(dir.path(), "frontend.db", "");
    ASSERT_TRUE(db.ok()) << db.status();
    ASSERT_TRUE((*db)->Exec("ALTER TABLE loop_candidates DROP COLUMN surface_agreement").ok());
  }
  loops = read_back();
  ASSERT_TRUE(loops.ok()) << loops.status();
  ASSERT_EQ(loops->size(), 2u);
  EXPECT_DOUBLE_EQ((*loops)[0].surface_agreement, -1.0);
  EXPECT_DOUBLE_EQ((*loops)[1].surface_agreement, -1.0);
  recognised.from_id = 5;
  ASSERT_TRUE(commit_with_loops(1, {recognised}).ok());
  loops = read_back();
  ASSERT_TRUE(loops.ok()) << loops.status();
  ASSERT_EQ(loops->size(), 3u);
  EXPECT_DOUBLE_EQ((*loops)[2].surface_agreement, 0.91);
}

}  // namespace
}  // namespace tether::frontend
