#include "bridges/ros2/dds_bridge.h"

#include <algorithm>
#include <atomic>
#include <condition_variable>
#include <deque>
#include <map>
#include <mutex>
#include <optional>
#include <thread>
#include <utility>
#include <vector>

#include <dds/dds.h>
#include <spdlog/spdlog.h>

#include "absl/strings/str_cat.h"
#include "bridges/ros2/ros2_convert.h"
#include "client/pose_graph_client.h"
#include "rpc/wire.h"

namespace tether::dds {

uint64_t ScanIdForStamp(int64_t stamp_ns) {
  constexpr int64_t k2020Ms = 1577836800000;  // 2020-01-01T00:00:00Z
  const int64_t ms = std::max<int64_t>(0, stamp_ns / 1'000'000);
  return static_cast<uint64_t>(ms >= k2020Ms ? ms - k2020Ms : ms) + 1;
}

namespace {

std::string DdsError(const char* what, dds_return_t rc) { return absl::StrCat(what, ": ", dds_strretcode(rc)); }

struct PendingScan {
  int64_t stamp_ns = 0;
  std::vector<Eigen::Vector3f> points;
  std::optional<v1::LaserScan> laser;
};

}  // namespace

struct DdsBridge::Impl {
  DdsBridgeOptions options;
  dds_entity_t participant = 0, points_reader = 0, scan_reader = 0, odom_reader = 0;
  dds_entity_t path_writer = 0, transform_writer = 0, waitset = 0, stop_guard = 0;
  std::unique_ptr<v1::Frontend::Stub> frontend;
  std::unique_ptr<client::PoseGraphClient> backend;

  mutable std::mutex mutex;  // guards everything below
  std::condition_variable queue_changed;
  std::deque<PendingScan> queue;
  std::map<int64_t, Pose3> odometry;  // stamp -> T_odom_base, bounded
  DdsBridgeCounters counters;
  bool stopping = false;
  bool reading_stopped = false;  // Stop: no more scans are read; those queued still go out
  bool sending = false;          // a scan is on its way to the frontend
  grpc::ClientContext* watch_context = nullptr;

  std::thread dds_thread, send_thread, watch_thread;

  std::optional<Pose3> OdometryAt(int64_t stamp_ns) const {  // with `mutex` held
    const int64_t tolerance = static_cast<int64_t>(options.odometry_match_s * 1e9);
    std::optional<Pose3> best;
    int64_t best_gap = tolerance + 1;
    auto it = odometry.lower_bound(stamp_ns);
    for (auto c : {it, it == odometry.begin() ? odometry.end() : std::prev(it)}) {
      if (c == odometry.end()) continue;
      const int64_t gap = std::abs(c->first - stamp_ns);
      if (gap < best_gap) best_gap = gap, best = c->second;
    }
    return best;
  }

  void ReadDds();
  void SendScans();
  void WatchPoses();
  void Publish(const std::map<uint64_t, std::pair<int64_t, Pose3>>& poses, const std::optional<Pose3>& anchor);
};

namespace {

// Takes every sample `reader` holds, in batches, and hands each valid one to `use` as a
// `Message`; the loans go back after each batch.
template <typename Message, typename Use>
void TakeAll(dds_entity_t reader, Use use) {
  constexpr int kBatch = 8;
  void* samples[kBatch];
  dds_sample_info_t infos[kBatch];
  for (;;) {
    std::fill(std::begin(samples), std::end(samples), nullptr);
    const int n = dds_take(reader, samples, infos, kBatch, kBatch);
    if (n <= 0) return;
    for (int i = 0; i < n; ++i) {
      if (infos[i].valid_data) use(*static_cast<const Message*>(samples[i]));
    }
    dds_return_loan(reader, samples, n);
  }
}

}  // namespace

void DdsBridge::Impl::ReadDds() {
  const auto enqueue = [&](PendingScan scan) {
    std::lock_guard<std::mutex> lock(mutex);
    ++counters.scans_received;
    if (queue.size() >= options.queue_scans) {
      queue.pop_front();
      ++counters.scans_dropped;
    }
    queue.push_back(std::move(scan));
    queue_changed.notify_all();
  };
  for (;;) {
    {
      std::lock_guard<std::mutex> lock(mutex);
      if (stopping || reading_stopped) return;
    }
    dds_waitset_wait(waitset, nullptr, 0, DDS_MSECS(200));
    // Odometry first: a scan taken in the same round finds its pose.
    TakeAll<nav_msgs_msg_dds__Odometry_>(odom_reader, [&](const nav_msgs_msg_dds__Odometry_& m) {
      std::lock_guard<std::mutex> lock(mutex);
      odometry[StampNs(m.header.stamp)] = FromRos(m.pose.pose);
      ++counters.odometry_received;
      while (odometry.size() > 4096) odometry.erase(odometry.begin());
    });
    TakeAll<sensor_msgs_msg_dds__PointCloud2_>(points_reader, [&](const sensor_msgs_msg_dds__PointCloud2_& m) {
      auto points = PointsFromCloud(m);
      if (!points.ok()) {
        spdlog::warn("{}: {}", options.points_topic, std::string(points.status().message()));
        std::lock_guard<std::mutex> lock(mutex);
        ++counters.scans_refused;
        return;
      }
      enqueue({StampNs(m.header.stamp), std::move(*points), std::nullopt});
    });
    TakeAll<sensor_msgs_msg_dds__LaserScan_>(scan_reader, [&](const sensor_msgs_msg_dds__LaserScan_& m) {
      v1::LaserScan laser;
      laser.set_angle_min(m.angle_min);
      laser.set_angle_increment(m.angle_increment);
      laser.set_range_min(m.range_min);
      laser.set_range_max(m.range_max);
      for (uint32_t k = 0; k < m.ranges._length; ++k) laser.add_ranges(m.ranges._buffer[k]);
      enqueue({StampNs(m.header.stamp), {}, std::move(laser)});
    });
  }
}

void DdsBridge::Impl::SendScans() {
  for (;;) {
    PendingScan scan;
    std::optional<Pose3> odom;
    {
      std::unique_lock<std::mutex> lock(mutex);
      sending = false;
      queue_changed.notify_all();  // Stop waits for the queue to drain
      queue_changed.wait(lock, [&] { return stopping || !queue.empty(); });
      if (stopping) return;
      scan = std::move(queue.front());
      queue.pop_front();
      sending = true;
      odom = OdometryAt(scan.stamp_ns);
    }
    v1::Scan request;
    request.set_map(options.map);
    request.set_trajectory(options.trajectory);
    request.set_scan_id(ScanIdForStamp(scan.stamp_ns));
    request.set_stamp_ns(scan.stamp_ns);
    if (scan.laser) {
      *request.mutable_laser() = std::move(*scan.laser);
      request.set_planar(true);
    } else if (auto s = wire::PackPointCloud(scan.points, {}, false, request.mutable_points()); !s.ok()) {
      spdlog::warn("scan at {} ns: {}", scan.stamp_ns, std::string(s.message()));
      continue;
    }
    if (odom) {
      wire::ToProto(*odom, request.mutable_t_odom_base());
      request.set_has_odometry(true);
    }
    wire::ToProto(options.T_base_sensor, request.mutable_t_base_sensor());
    // Unavailable frontends are retried; what the frontend refuses is counted and skipped.
    for (double backoff_s = 0.1;; backoff_s = std::min(2.0, 2 * backoff_s)) {
      grpc::ClientContext ctx;
      ctx.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(30));
      v1::ScanResult result;
      const grpc::Status status = frontend->SubmitScan(&ctx, request, &result);
      std::unique_lock<std::mutex> lock(mutex);
      if (status.ok()) {
        ++counters.scans_sent;
        break;
      }
      if (status.error_code() != grpc::StatusCode::UNAVAILABLE && status.error_code() != grpc::StatusCode::DEADLINE_EXCEEDED) {
        spdlog::warn("frontend refused the scan at {} ns: {}", scan.stamp_ns, status.error_message());
        ++counters.scans_refused;
        break;
      }
      if (queue_changed.wait_for(lock, std::chrono::duration<double>(backoff_s), [&] { return stopping; })) return;
    }
  }
}

void DdsBridge::Impl::Publish(const std::map<uint64_t, std::pair<int64_t, Pose3>>& poses,
                              const std::optional<Pose3>& anchor) {
  std::vector<std::pair<int64_t, Pose3>> by_stamp;
  by_stamp.reserve(poses.size());
  for (const auto& [id, entry] : poses) by_stamp.push_back(entry);
  std::sort(by_stamp.begin(), by_stamp.end(), [](const auto& a, const auto& b) { return a.first < b.first; });
  if (by_stamp.empty()) return;
  std::string map_frame = options.map_frame, odom_frame = options.odom_frame;
  std::vector<geometry_msgs_msg_dds__PoseStamped_> stamped(by_stamp.size());
  for (size_t i = 0; i < by_stamp.size(); ++i) {
    stamped[i].header.stamp = ToStamp(by_stamp[i].first);
    stamped[i].header.frame_id = map_frame.data();
    stamped[i].pose = ToRos(by_stamp[i].second);
  }
  nav_msgs_msg_dds__Path_ path{};
  path.header.stamp = ToStamp(by_stamp.back().first);
  path.header.frame_id = map_frame.data();
  path.poses._buffer = stamped.data();
  path.poses._length = path.poses._maximum = static_cast<uint32_t>(stamped.size());
  path.poses._release = false;
  if (dds_write(path_writer, &path) == DDS_RETCODE_OK) {
    std::lock_guard<std::mutex> lock(mutex);
    ++counters.paths_published;
  }
  // map -> odom: the latest keyframe's pose in the map after its odometry pose at the same
  // time (ROS's convention), or the backend's anchor when the robot publishes no odometry.
  const auto& [stamp_ns, T_map_base] = by_stamp.back();
  std::optional<Pose3> T_map_odom;
  {
    std::lock_guard<std::mutex> lock(mutex);
    if (auto T_odom_base = OdometryAt(stamp_ns)) T_map_odom = T_map_base * T_odom_base->Inverse();
  }
  if (!T_map_odom) T_map_odom = anchor;
  if (!T_map_odom) return;
  geometry_msgs_msg_dds__TransformStamped_ transform{};
  transform.header.stamp = ToStamp(stamp_ns);
  transform.header.frame_id = map_frame.data();
  transform.child_frame_id = odom_frame.data();
  const geometry_msgs_msg_dds__Pose_ p = ToRos(*T_map_odom);
  transform.transform.translation = {p.position.x, p.position.y, p.position.z};
  transform.transform.rotation = p.orientation;
  if (dds_write(transform_writer, &transform) == DDS_RETCODE_OK) {
    std::lock_guard<std::mutex> lock(mutex);
    ++counters.transforms_published;
  }
}

void DdsBridge::Impl::WatchPoses() {
  std::map<uint64_t, std::pair<int64_t, Pose3>> poses;  // node id -> (stamp, T_map_base)
  for (;;) {
    grpc::ClientContext ctx;
    {
      std::lock_guard<std::mutex> lock(mutex);
      if (stopping) return;
      watch_context = &ctx;
    }
    v1::WatchPosesRequest request;
    request.set_map(options.map);
    request.set_trajectory(options.trajectory);
    auto reader = backend->stub().WatchPoses(&ctx, request);
    v1::PoseUpdate update;
    while (reader->Read(&update)) {
      if (update.cause() == v1::PoseUpdate::CAUSE_SNAPSHOT) poses.clear();
      for (const v1::PoseEntry& p : update.poses()) {
        auto pose = wire::FromProto(p.t_map_node(), "pose");
        if (pose.ok()) poses[p.id()] = {p.stamp_ns(), *pose};
      }
      std::optional<Pose3> anchor;
      for (const v1::TrajectoryAnchor& a : update.anchors()) {
        if (a.trajectory() != options.trajectory) continue;
        if (auto T = wire::FromProto(a.t_map_odom(), "anchor"); T.ok()) anchor = *T;
      }
      Publish(poses, anchor);
    }
    const grpc::Status status = reader->Finish();
    std::unique_lock<std::mutex> lock(mutex);
    watch_context = nullptr;
    if (stopping) return;
    // The map or the trajectory may not exist until the first keyframe reaches the backend.
    if (status.error_code() != grpc::StatusCode::NOT_FOUND) {
      spdlog::info("pose stream ended ({}), reconnecting", status.error_message());
    }
    queue_changed.wait_for(lock, std::chrono::milliseconds(500), [&] { return stopping; });
  }
}

absl::StatusOr<std::unique_ptr<DdsBridge>> DdsBridge::Start(const DdsBridgeOptions& options) {
  auto impl = std::make_unique<Impl>();
  impl->options = options;
  impl->frontend = client::ConnectFrontend(options.frontend);
  if (!impl->frontend) return absl::UnavailableError(absl::StrCat("no tether-frontend answers at ", options.frontend));
  auto backend = client::PoseGraphClient::Connect(options.backend);
  if (!backend.ok()) return backend.status();
  impl->backend = std::move(*backend);

  impl->participant = dds_create_participant(static_cast<dds_domainid_t>(options.domain), nullptr, nullptr);
  if (impl->participant < 0) return absl::UnavailableError(DdsError("DDS participant", impl->participant));
  // From here on the participant (and everything under it) is deleted by ~Impl's owner.
  std::unique_ptr<DdsBridge> bridge(new DdsBridge(std::move(impl)));
  Impl& d = *bridge->impl_;
  dds_qos_t* reader_qos = dds_create_qos();
  dds_qset_reliability(reader_qos, DDS_RELIABILITY_BEST_EFFORT, 0);
  dds_qset_history(reader_qos, DDS_HISTORY_KEEP_LAST, 32);
  dds_qos_t* writer_qos = dds_create_qos();
  dds_qset_reliability(writer_qos, DDS_RELIABILITY_RELIABLE, DDS_SECS(1));
  dds_qset_history(writer_qos, DDS_HISTORY_KEEP_LAST, 10);
  const auto topic = [&](const dds_topic_descriptor_t* type, const std::string& name) {
    return dds_create_topic(d.participant, type, name.c_str(), nullptr, nullptr);
  };
  struct Made {
    const char* what;
    dds_entity_t entity;
  };
  std::vector<Made> made;
  made.push_back({"points reader", d.points_reader = dds_create_reader(d.participant, topic(&sensor_msgs_msg_dds__PointCloud2__desc, options.points_topic), reader_qos, nullptr)});
  made.push_back({"scan reader", d.scan_reader = dds_create_reader(d.participant, topic(&sensor_msgs_msg_dds__LaserScan__desc, options.scan_topic), reader_qos, nullptr)});
  made.push_back({"odometry reader", d.odom_reader = dds_create_reader(d.participant, topic(&nav_msgs_msg_dds__Odometry__desc, options.odom_topic), reader_qos, nullptr)});
  made.push_back({"path writer", d.path_writer = dds_create_writer(d.participant, topic(&nav_msgs_msg_dds__Path__desc, options.path_topic), writer_qos, nullptr)});
  made.push_back({"transform writer", d.transform_writer = dds_create_writer(d.participant, topic(&geometry_msgs_msg_dds__TransformStamped__desc, options.map_to_odom_topic), writer_qos, nullptr)});
  dds_delete_qos(reader_qos);
  dds_delete_qos(writer_qos);
  made.push_back({"waitset", d.waitset = dds_create_waitset(d.participant)});
  made.push_back({"guard condition", d.stop_guard = dds_create_guardcondition(d.participant)});
  for (const Made& m : made) {
    if (m.entity < 0) return absl::UnavailableError(DdsError(m.what, m.entity));
  }
  for (dds_entity_t reader : {d.points_reader, d.scan_reader, d.odom_reader}) {
    const dds_entity_t condition = dds_create_readcondition(reader, DDS_ANY_STATE);
    if (condition < 0) return absl::UnavailableError(DdsError("read condition", condition));
    dds_waitset_attach(d.waitset, condition, reader);
  }
  dds_waitset_attach(d.waitset, d.stop_guard, d.stop_guard);
  d.dds_thread = std::thread([&d] { d.ReadDds(); });
  d.send_thread = std::thread([&d] { d.SendScans(); });
  d.watch_thread = std::thread([&d] { d.WatchPoses(); });
  return bridge;
}

DdsBridge::DdsBridge(std::unique_ptr<Impl> impl) : impl_(std::move(impl)) {}

DdsBridge::~DdsBridge() { Stop(); }

void DdsBridge::Stop(double drain_timeout_s) {
  Impl& d = *impl_;
  // First no more reading, then the scans already received go to the frontend (they were
  // accepted from the robot), then everything stops.
  {
    std::lock_guard<std::mutex> lock(d.mutex);
    d.reading_stopped = true;
  }
  if (d.stop_guard > 0) dds_set_guardcondition(d.stop_guard, true);
  if (d.dds_thread.joinable()) d.dds_thread.join();
  {
    std::unique_lock<std::mutex> lock(d.mutex);
    if (d.send_thread.joinable()) {
      d.queue_changed.wait_for(lock, std::chrono::duration<double>(drain_timeout_s),
                               [&] { return d.queue.empty() && !d.sending; });
    }
    d.stopping = true;
    if (d.watch_context) d.watch_context->TryCancel();
  }
  d.queue_changed.notify_all();
  for (std::thread* t : {&d.send_thread, &d.watch_thread}) {
    if (t->joinable()) t->join();
  }
  if (d.participant > 0) {
    dds_delete(d.participant);
    d.participant = 0;
  }
}

DdsBridgeCounters DdsBridge::counters() const {
  std::lock_guard<std::mutex> lock(impl_->mutex);
  return impl_->counters;
}

}  // namespace tether::dds
