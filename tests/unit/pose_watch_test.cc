#include "server/maps/pose_watch.h"

#include <gtest/gtest.h>

#include <vector>

namespace tether::maps {
namespace {

// A sink that records what it was asked to send and finishes only when told.
class RecordingSink final : public PoseUpdateSink {
 public:
  void Send(const PoseUpdate& update) override { sent.push_back(update); }
  void End(const absl::Status& why) override { ended = why; }
  std::vector<PoseUpdate> sent;
  std::optional<absl::Status> ended;
};

PoseUpdate Update(PoseUpdate::Cause cause, uint64_t sequence, uint64_t revision,
                  std::vector<std::pair<uint64_t, double>> poses, const std::string& trajectory = "a") {
  PoseUpdate u;
  u.cause = cause;
  u.sequence = sequence;
  u.map_revision = revision;
  for (auto [id, x] : poses) {
    PoseRecord p;
    p.id = id;
    p.trajectory = trajectory;
    p.T_map_node.translation.x() = x;
    u.poses.push_back(p);
  }
  return u;
}

TEST(PoseSubscription, ASlowReaderGetsOneMergedUpdateWithTheNewestPoses) {
  RecordingSink sink;
  PoseSubscription sub("", &sink);
  sub.Offer(Update(PoseUpdate::Cause::kSnapshot, 1, 10, {{1, 0.0}, {2, 0.0}}));
  EXPECT_TRUE(sink.sent.empty()) << "nothing is sent before Start";
  sub.Start();
  ASSERT_EQ(sink.sent.size(), 1u) << "idle: sent at once";
  // While the snapshot is being sent, three changes arrive: they merge.
  sub.Offer(Update(PoseUpdate::Cause::kComposed, 2, 11, {{3, 3.0}}));
  sub.Offer(Update(PoseUpdate::Cause::kSolved, 3, 11, {{1, 1.0}, {3, 3.5}}));
  sub.Offer(Update(PoseUpdate::Cause::kComposed, 4, 12, {{4, 4.0}}));
  EXPECT_EQ(sink.sent.size(), 1u) << "nothing queues behind an update in flight";
  sub.Sent();
  ASSERT_EQ(sink.sent.size(), 2u);
  const PoseUpdate& merged = sink.sent[1];
  EXPECT_EQ(merged.cause, PoseUpdate::Cause::kSolved);
  EXPECT_EQ(merged.sequence, 4u);
  EXPECT_EQ(merged.map_revision, 12u);
  ASSERT_EQ(merged.poses.size(), 3u);  // nodes 1, 3, 4 once each, newest pose
  EXPECT_EQ(merged.poses[0].id, 1u);
  EXPECT_EQ(merged.poses[0].T_map_node.translation.x(), 1.0);
  EXPECT_EQ(merged.poses[1].T_map_node.translation.x(), 3.5);
  EXPECT_EQ(merged.poses[2].T_map_node.translation.x(), 4.0);
  sub.Sent();
  EXPECT_EQ(sink.sent.size(), 2u) << "nothing pending: idle again";
}

TEST(PoseSubscription, OlderUpdatesNeitherOverwriteNewerPosesNorTheSnapshot) {
  RecordingSink sink;
  PoseSubscription sub("", &sink);
  sub.Start();
  sub.Offer(Update(PoseUpdate::Cause::kSnapshot, 5, 10, {{1, 5.0}}));
  sub.Offer(Update(PoseUpdate::Cause::kComposed, 4, 9, {{1, 4.0}}));  // queued before the snapshot
  sub.Offer(Update(PoseUpdate::Cause::kComposed, 7, 11, {{2, 7.0}}));
  sub.Offer(Update(PoseUpdate::Cause::kComposed, 6, 11, {{2, 6.0}}));  // offered late
  sub.Sent();
  ASSERT_EQ(sink.sent.size(), 2u);
  ASSERT_EQ(sink.sent[1].poses.size(), 1u);
  EXPECT_EQ(sink.sent[1].poses[0].T_map_node.translation.x(), 7.0);
}

TEST(PoseSubscription, FiltersByTrajectoryAndEndsAfterTheUpdateInFlight) {
  RecordingSink sink;
  PoseSubscription sub("b", &sink);
  sub.Start();
  sub.Offer(Update(PoseUpdate::Cause::kComposed, 1, 2, {{1, 1.0}}, "a"));
  EXPECT_TRUE(sink.sent.empty()) << "another trajectory's change is not news";
  sub.Offer(Update(PoseUpdate::Cause::kComposed, 2, 3, {{2, 2.0}}, "b"));
  ASSERT_EQ(sink.sent.size(), 1u);
  sub.End(absl::UnavailableError("stopping"));
  EXPECT_FALSE(sink.ended) << "ends once the update in flight is out";
  sub.Sent();
  ASSERT_TRUE(sink.ended);
  EXPECT_EQ(sink.ended->code(), absl::StatusCode::kUnavailable);
  sub.Offer(Update(PoseUpdate::Cause::kComposed, 3, 4, {{2, 3.0}}, "b"));
  EXPECT_EQ(sink.sent.size(), 1u);
  EXPECT_TRUE(sub.closed());
}

}  // namespace
}  // namespace tether::maps
