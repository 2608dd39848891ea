#include "frontend/engine/frontend_engine.h"

#include <algorithm>
#include <chrono>
#include <limits>
#include <set>
#include <utility>

#include <spdlog/spdlog.h>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"

namespace tether::frontend {

bool IsTransient(const absl::Status& status) {
  switch (status.code()) {
    case absl::StatusCode::kUnavailable:
    case absl::StatusCode::kDeadlineExceeded:
    case absl::StatusCode::kAborted:
    case absl::StatusCode::kResourceExhausted:
    case absl::StatusCode::kInternal:
    case absl::StatusCode::kUnknown:
    case absl::StatusCode::kCancelled:
      return true;
    default:
      return false;
  }
}

uint64_t NodeIdFor(const std::string& trajectory, uint64_t scan_id) {
  // FNV-1a, folded to 24 bits.
  uint64_t h = 1469598103934665603ull;
  for (unsigned char c : trajectory) {
    h ^= c;
    h *= 1099511628211ull;
  }
  const uint64_t folded = (h ^ (h >> 24) ^ (h >> 48)) & 0xFFFFFFull;
  return (folded << 40) | (scan_id & kMaxScanId);
}

struct FrontendEngine::Trajectory {
  TrajectoryRecord record;
  std::unique_ptr<odometry::KeyframeOdometry> odometry;
  std::unique_ptr<loops::LoopCloser> loops;
  registration::RegistrationConfig registration;  // for verifying recognised places
  double path_length_m = 0.0;  // along the keyframes' odometry estimates
  std::optional<Pose3> T_map_last_keyframe;
};

struct FrontendEngine::Worker {
  std::thread thread;
  std::mutex mutex;
  std::condition_variable wakeup;
  std::deque<std::pair<ScanRequest, Done>> queue;
  bool stop = false;
  // Touched only by this worker's thread.
  std::map<std::pair<std::string, std::string>, std::unique_ptr<Trajectory>> trajectories;
};

absl::StatusOr<std::unique_ptr<FrontendEngine>> FrontendEngine::Open(
    const std::string& data_dir, const EngineOptions& options,
    std::unique_ptr<BackendSink> sink) {
  if (options.workers < 1) return absl::InvalidArgumentError("workers must be at least 1");
  auto store = ScanStore::Open(data_dir);
  if (!store.ok()) return store.status();
  return std::unique_ptr<FrontendEngine>(
      new FrontendEngine(options, std::move(*store), std::move(sink)));
}

FrontendEngine::FrontendEngine(const EngineOptions& options, std::unique_ptr<ScanStore> store,
                               std::unique_ptr<BackendSink> sink)
    : options_(options), store_(std::move(store)), sink_(std::move(sink)) {
  for (int i = 0; i < options_.workers; ++i) {
    workers_.push_back(std::make_unique<Worker>());
    Worker* w = workers_.back().get();
    w->thread = std::thread([this, w] { WorkerLoop(w); });
  }
  delivery_thread_ = std::thread([this] { DeliveryLoop(); });
}

FrontendEngine::~FrontendEngine() {
  for (auto& w : workers_) {
    {
      std::lock_guard<std::mutex> lock(w->mutex);
      w->stop = true;
    }
    w->wakeup.notify_all();
    w->thread.join();
  }
  {
    std::lock_guard<std::mutex> lock(delivery_mutex_);
    stopping_ = true;
  }
  delivery_wakeup_.notify_all();
  delivery_thread_.join();
}

void FrontendEngine::Submit(ScanRequest scan, Done done) {
  const size_t h = std::hash<std::string>()(scan.map + '\n' + scan.trajectory);
  Worker* w = workers_[h % workers_.size()].get();
  ++in_flight_;
  {
    std::lock_guard<std::mutex> lock(w->mutex);
    w->queue.emplace_back(std::move(scan), std::move(done));
  }
  w->wakeup.notify_one();
}

void FrontendEngine::WorkerLoop(Worker* w) {
  while (true) {
    std::pair<ScanRequest, Done> item;
    {
      std::unique_lock<std::mutex> lock(w->mutex);
      w->wakeup.wait(lock, [w] { return w->stop || !w->queue.empty(); });
      if (w->queue.empty()) return;  // stopping, and every queued scan is done
      item = std::move(w->queue.front());
      w->queue.pop_front();
    }
    absl::StatusOr<ScanReply> reply = Process(w, item.first);
    --in_flight_;
    item.second(std::move(reply));
  }
}

absl::StatusOr<FrontendEngine::Trajectory*> FrontendEngine::FindOrCreateTrajectory(
    Worker* w, const ScanRequest& scan) {
  auto key = std::make_pair(scan.map, scan.trajectory);
  if (auto it = w->trajectories.find(key); it != w->trajectories.end()) return it->second.get();
  auto loaded = store_->LoadTrajectory(scan.map, scan.trajectory);
  if (!loaded.ok()) return loaded.status();
  auto t = std::make_unique<Trajectory>();
  if (loaded->has_value()) {
    t->record = std::move(**loaded);
  } else {
    t->record.map = scan.map;
    t->record.name = scan.trajectory;
    t->record.planar = scan.planar;
    t->record.T_base_sensor = scan.T_base_sensor;
    t->record.loop_closure = scan.loop_closure.value_or(options_.loops);
    if (auto s = store_->CreateTrajectory(t->record); !s.ok()) return s;
  }
  odometry::KeyframeConfig config =
      t->record.planar ? options_.config_planar : options_.config_3d;
  config.trajectory = scan.trajectory;
  config.registration.num_threads = options_.registration_threads;
  t->odometry = std::make_unique<odometry::KeyframeOdometry>(config, t->record.T_base_sensor);
  t->registration = t->odometry->registration();
  t->loops = std::make_unique<loops::LoopCloser>(t->record.loop_closure, t->registration);
  if (t->record.last_scan_id >= 0) {
    t->odometry->Restore(t->record.state);
    // The loop closer's keyframes, from the store.
    auto keyframes = store_->Keyframes(scan.map, scan.trajectory, /*with_points=*/true);
    if (!keyframes.ok()) return keyframes.status();
    for (KeyframeRecord& k : *keyframes) {
      AddLoopKeyframe(t.get(), k.node, k.points_base);
    }
  }
  t->record.state.reference_points.clear();
  Trajectory* raw = t.get();
  w->trajectories[key] = std::move(t);
  return raw;
}

struct FrontendEngine::MapPlaces {
  explicit MapPlaces(const loops::PlaceRecognitionConfig& config) : index(config) {}
  loops::PlaceIndex index;
  std::unordered_map<uint64_t, std::shared_ptr<const std::vector<Eigen::Vector3d>>> clouds;
  // Each trajectory's sensor position on its base: the viewpoint its keyframe clouds were seen
  // from (robots of a fleet may carry their sensors differently).
  std::unordered_map<std::string, Eigen::Vector3d> viewpoints;
};

namespace {

std::vector<Eigen::Vector3d> ToDouble(const std::vector<Eigen::Vector3f>& points) {
  std::vector<Eigen::Vector3d> out;
  out.reserve(points.size());
  for (const auto& p : points) out.push_back(p.cast<double>());
  return out;
}

}  // namespace

absl::StatusOr<FrontendEngine::MapPlaces*> FrontendEngine::PlacesOf(const std::string& map) {
  auto it = places_.find(map);
  if (it != places_.end()) return it->second.get();
  auto places = std::make_unique<MapPlaces>(options_.places);
  auto keyframes = store_->Keyframes(map, "", /*with_points=*/true);
  if (!keyframes.ok()) return keyframes.status();
  for (const KeyframeRecord& k : *keyframes) {
    auto points = std::make_shared<const std::vector<Eigen::Vector3d>>(ToDouble(k.points_base));
    places->index.Add(k.node.id, k.node.trajectory,
                      loops::MakeScanContext(*points, k.node.planar, options_.places));
    places->clouds[k.node.id] = std::move(points);
  }
  auto trajectories = store_->Trajectories(map);
  if (!trajectories.ok()) return trajectories.status();
  for (const TrajectoryRecord& record : *trajectories) places->viewpoints[record.name] = record.T_base_sensor.translation;
  return (places_[map] = std::move(places)).get();
}

std::vector<graph::Edge> FrontendEngine::RecognisePlace(const Trajectory& t, const KeyframeRecord& keyframe,
                                                        const std::vector<Eigen::Vector3d>& points_base,
                                                        const loops::ScanContext& descriptor,
                                                        std::vector<LoopRecord>* records) {
  std::vector<loops::PlaceMatch> matches;
  std::vector<std::shared_ptr<const std::vector<Eigen::Vector3d>>> clouds;
  std::vector<Eigen::Vector3d> viewpoints;
  const std::shared_ptr<const std::unordered_map<uint64_t, Pose3>> optimized = OptimizedPoses(t.record.map);
  const std::unordered_set<uint64_t> own_beyond_proximity = t.loops->BeyondProximity(*optimized);
  {
    std::lock_guard<std::mutex> lock(places_mutex_);
    auto places = PlacesOf(t.record.map);
    if (!places.ok()) {
      spdlog::warn("map {}: place index: {}", t.record.map, std::string(places.status().message()));
      return {};
    }
    // The best of the other trajectories' matches and, separately, of this one's: a robot's
    // own revisits look most alike and must not take the place of links to the others.
    const size_t budget = static_cast<size_t>(std::max(0, options_.places.max_verified));
    size_t others = 0, own = 0;
    std::vector<loops::PlaceMatch> kept;
    for (loops::PlaceMatch& m : (*places)->index.Query(descriptor, t.record.name, own_beyond_proximity)) {
      // One verdict per pair: the store keeps one record per (from, to), and a second
      // verification of a pair the proximity search checked would either hide its verdict or
      // send the backend a second edge of the same id.
      const bool checked = std::any_of(records->begin(), records->end(), [&](const LoopRecord& r) {
        return r.from_id == m.node_id && r.to_id == keyframe.node.id;
      });
      if (checked) continue;
      size_t& count = m.trajectory == t.record.name ? own : others;
      if (count < budget) {
        ++count;
        kept.push_back(std::move(m));
      }
    }
    matches = std::move(kept);
    for (const loops::PlaceMatch& m : matches) {
      clouds.push_back((*places)->clouds.at(m.node_id));
      const auto viewpoint = (*places)->viewpoints.find(m.trajectory);
      viewpoints.push_back(viewpoint != (*places)->viewpoints.end() ? viewpoint->second : t.registration.viewpoint);
    }
  }
  std::vector<graph::Edge> edges;
  if (matches.empty()) return edges;
  const registration::PreparedCloud query(points_base, t.registration.covariance_neighbors,
                                          t.registration.num_threads, t.registration.planar,
                                          t.registration.viewpoint);
  loops::LoopClosureConfig check = t.record.loop_closure;
  check.min_verified_overlap = std::max(check.min_verified_overlap, options_.places.min_verified_overlap);
  check.min_surface_agreement = std::max(check.min_surface_agreement, options_.places.min_surface_agreement);
  // The guess below has no translation: along a degenerate direction it knows nothing.
  check.accept_degenerate = check.accept_degenerate_planar = false;
  for (size_t k = 0; k < matches.size(); ++k) {
    const loops::PlaceMatch& m = matches[k];
    // Within one trajectory a recognised place is a loop closure the backend's robust stage
    // judges like any other; across trajectories it is an inter-robot link for the merge gate.
    const graph::EdgeKind kind = m.trajectory == t.record.name ? graph::EdgeKind::kLoop : graph::EdgeKind::kInterRobot;
    // Same place, turned by the descriptor's yaw: the registration finds the offset.
    loops::Verification v =
        loops::VerifyClosure(query, keyframe.node.id, *clouds[k], m.node_id, PoseFromPlanar(0, 0, m.yaw_rad),
                             options_.places.max_correction_m, kind, check, t.registration, viewpoints[k]);
    if (v.verified && kind == graph::EdgeKind::kLoop) {
      if (std::optional<std::string> why = t.loops->UnexplainedByDrift(m.node_id, v.edge.T_from_to, *optimized)) {
        v.verified = false;
        v.reason = *why;
      }
    }
    LoopRecord l;
    l.trajectory = t.record.name;
    l.from_id = m.node_id;
    l.to_id = keyframe.node.id;
    l.verified = v.verified;
    l.reason = absl::StrCat("place recognition (", m.trajectory, ", scan context ",
                            absl::StrFormat("%.2f", m.distance), ")", v.verified ? "" : ": ", v.reason);
    l.registered_overlap = v.registration.overlap;
    l.rmse_m = v.registration.rmse_m;
    l.surface_agreement = v.surface_agreement;
    l.edge_id = v.verified ? v.edge.id : 0;
    records->push_back(std::move(l));
    if (v.verified) edges.push_back(v.edge);
  }
  return edges;
}

void FrontendEngine::AddLoopKeyframe(Trajectory* t, const graph::Node& node,
                                     const std::vector<Eigen::Vector3f>& points) {
  if (t->T_map_last_keyframe) {
    t->path_length_m += (node.T_map_node.translation - t->T_map_last_keyframe->translation).norm();
  }
  t->T_map_last_keyframe = node.T_map_node;
  loops::LoopKeyframe k;
  k.id = node.id;
  k.stamp_ns = node.stamp_ns;
  k.T_map_odometry = node.T_map_node;
  k.path_length_m = t->path_length_m;
  k.points_base = ToDouble(points);
  t->loops->AddKeyframe(std::move(k));
}

namespace {

bool SamePose(const Pose3& a, const Pose3& b) {
  return (a.translation - b.translation).norm() < 1e-6 &&
         a.rotation.angularDistance(b.rotation) < 1e-6;
}

ScanQuality QualityOf(const odometry::ScanOutput& out, bool has_registration) {
  ScanQuality q;
  if (!has_registration) return q;
  const registration::RegistrationResult& r = out.registration;
  q.has_registration = true;
  q.converged = r.converged;
  q.iterations = r.iterations;
  q.inlier_ratio = r.inlier_ratio;
  q.overlap = r.overlap;
  q.rmse_m = r.rmse_m;
  q.alignability = r.alignability;
  q.degenerate = r.degenerate;
  q.degenerate_direction = r.degenerate_direction;
  q.information = r.information;
  q.accepted = out.registration_accepted;
  q.seconds = r.seconds;
  return q;
}


// The scan against the trajectory it continues: the same planar-ness and extrinsic, enough
// points. A stamp that steps back is kept: real logs' stamps jitter (the Intel log's by up to
// 0.9 s while its odometry runs in file order), and the order is scan_id's. The odometry
// deskews only across a positive interval.
absl::Status CheckContinues(const TrajectoryRecord& record, const ScanRequest& scan, const std::string& name,
                            size_t min_points) {
  if (record.planar != scan.planar) {
    return absl::FailedPreconditionError(absl::StrCat(name, " is ", record.planar ? "planar" : "3D", "; this scan is ",
                                                      scan.planar ? "planar" : "3D"));
  }
  if (!SamePose(record.T_base_sensor, scan.T_base_sensor)) {
    return absl::InvalidArgumentError(absl::StrCat("scan ", scan.scan_id, ": T_base_sensor differs from the one ", name,
                                                   " started with (the extrinsic is fixed per trajectory)"));
  }
  if (scan.points_sensor.size() < min_points) {
    return absl::InvalidArgumentError(absl::StrCat("scan ", scan.scan_id, " has ", scan.points_sensor.size(),
                                                   " valid points; at least ", min_points, " are needed"));
  }
  return absl::OkStatus();
}

// What the odometry's answer to a scan changes: the scan's record, and when it started a
// keyframe, the keyframe (with its cloud) and its odometry edge.
ScanCommit CommitOfOdometry(const ScanRequest& scan, const TrajectoryRecord& record, const odometry::ScanOutput& out,
                            const odometry::KeyframeOdometry& odometry, bool first, bool keep_scans) {
  ScanCommit commit;
  ScanRecord& s = commit.scan;
  s.map = scan.map;
  s.trajectory = scan.trajectory;
  s.scan_id = scan.scan_id;
  s.stamp_ns = scan.stamp_ns;
  s.keyframe_id = out.keyframe_id;
  s.T_keyframe_base = out.T_keyframe_base;
  s.T_map_base = out.T_map_base;
  s.new_keyframe = out.new_keyframe;
  s.quality = QualityOf(out, !first);
  // The keyframe cloud is needed only when this scan started a keyframe.
  commit.state_after = odometry.State(/*with_points=*/out.new_keyframe);
  if (out.new_keyframe) {
    KeyframeRecord k;
    k.node.id = out.keyframe_id;
    k.node.trajectory = scan.trajectory;
    k.node.stamp_ns = scan.stamp_ns;
    k.node.T_map_node = out.T_map_base;
    k.node.planar = record.planar;
    k.scan_id = scan.scan_id;
    k.points_base.reserve(commit.state_after.reference_points.size());
    for (const auto& p : commit.state_after.reference_points) k.points_base.push_back(p.cast<float>());
    commit.keyframe = std::move(k);
  }
  commit.state_after.reference_points.clear();
  if (keep_scans) {
    std::vector<Eigen::Vector3f> kept;
    kept.reserve(out.points_base.size());
    for (const auto& p : out.points_base) kept.push_back(p.cast<float>());
    commit.scan_points_base = std::move(kept);
  }
  if (out.new_edge) {
    commit.edge = *out.new_edge;
    commit.edge->id = out.new_edge->to_id;
  }
  return commit;
}

// A proximity candidate as the store and the API keep it.
LoopRecord RecordOfCandidate(const loops::LoopCandidate& c, const std::string& trajectory) {
  LoopRecord l;
  l.trajectory = trajectory;
  l.from_id = c.from_id;
  l.to_id = c.to_id;
  l.verified = c.verified;
  l.reason = c.reason;
  l.distance_m = c.distance_m;
  l.view_overlap = c.view_overlap;
  l.registered_overlap = c.registration.overlap;
  l.rmse_m = c.registration.rmse_m;
  l.edge_id = c.verified ? c.edge.id : 0;
  return l;
}

}  // namespace

absl::StatusOr<ScanReply> FrontendEngine::Process(Worker* w, const ScanRequest& scan) {
  if (scan.scan_id > kMaxScanId) {
    return absl::InvalidArgumentError(absl::StrCat("scan_id ", scan.scan_id, " is above the limit 2^40 - 1"));
  }
  auto found = FindOrCreateTrajectory(w, scan);
  if (!found.ok()) return found.status();
  Trajectory* t = *found;
  TrajectoryRecord& record = t->record;
  const std::string name = absl::StrCat("trajectory '", scan.trajectory, "' of map '", scan.map, "'");
  if (static_cast<int64_t>(scan.scan_id) <= record.last_scan_id) {  // a retry: the stored answer
    auto stored = store_->FindScan(scan.map, scan.trajectory, scan.scan_id);
    if (!stored.ok()) return stored.status();
    if (!stored->has_value()) {
      return absl::FailedPreconditionError(absl::StrCat("scan ", scan.scan_id, " of ", name, " arrived after scan ",
                                                        record.last_scan_id,
                                                        ": scans must arrive in increasing scan_id order"));
    }
    return ScanReply{std::move(**stored), true, {}};
  }
  if (auto s = CheckContinues(record, scan, name, options_.min_points); !s.ok()) return s;

  // Odometry.
  odometry::ScanInput input;
  input.stamp_ns = scan.stamp_ns;
  input.points_sensor = scan.points_sensor;
  input.time_offsets_s = scan.time_offsets_s;
  input.T_odom_base = scan.T_odom_base;
  input.node_id = NodeIdFor(scan.trajectory, scan.scan_id);
  input.keep_points_base = options_.keep_scans;
  const bool first = record.last_scan_id < 0;
  const odometry::ScanOutput out = t->odometry->Process(input);
  ScanCommit commit = CommitOfOdometry(scan, record, out, *t->odometry, first, options_.keep_scans);

  // A new keyframe: the loop search, then place recognition among the other trajectories.
  std::optional<loops::ScanContext> descriptor;
  std::shared_ptr<const std::vector<Eigen::Vector3d>> keyframe_points;
  if (commit.keyframe) {
    SearchLoops(t, scan, &commit);
    if (options_.places.enabled) {
      // The keyframe cloud in double precision, once: descriptor, verification and the index.
      keyframe_points = std::make_shared<const std::vector<Eigen::Vector3d>>(ToDouble(commit.keyframe->points_base));
      descriptor = loops::MakeScanContext(*keyframe_points, record.planar, options_.places);
      for (graph::Edge& e : RecognisePlace(*t, *commit.keyframe, *keyframe_points, *descriptor, &commit.loop_records)) {
        commit.loop_edges.push_back(std::move(e));
      }
    }
  }

  // Commit, then what depends on it being durable.
  if (auto st = store_->Commit(commit); !st.ok()) {
    // The odometry moved on but the store did not: reload the trajectory from the store.
    w->trajectories.erase(std::make_pair(scan.map, scan.trajectory));
    return st;
  }
  record.last_scan_id = static_cast<int64_t>(scan.scan_id);
  record.last_stamp_ns = scan.stamp_ns;
  if (!commit.loop_edges.empty()) {
    std::lock_guard<std::mutex> lock(settle_mutex_);
    ++loop_commits_[scan.map];
  }
  if (descriptor) IndexPlace(scan, record, commit.keyframe->node.id, std::move(*descriptor), std::move(keyframe_points));
  if (out.new_keyframe) {  // delivery
    {
      std::lock_guard<std::mutex> lock(delivery_mutex_);
      ++work_generation_;
    }
    delivery_wakeup_.notify_all();
  }
  return ScanReply{std::move(commit.scan), false, std::move(commit.loop_records)};
}

void FrontendEngine::SearchLoops(Trajectory* t, const ScanRequest& scan, ScanCommit* commit) {
  WaitForSettledEstimates(scan.map);
  AddLoopKeyframe(t, commit->keyframe->node, commit->keyframe->points_base);
  for (const loops::LoopCandidate& c : t->loops->Search(*OptimizedPoses(scan.map))) {
    if (c.verified) commit->loop_edges.push_back(c.edge);
    commit->loop_records.push_back(RecordOfCandidate(c, scan.trajectory));
  }
}

// Indexed once durable: a match must name a node the backend will receive.
void FrontendEngine::IndexPlace(const ScanRequest& scan, const TrajectoryRecord& record, uint64_t node_id,
                                loops::ScanContext descriptor,
                                std::shared_ptr<const std::vector<Eigen::Vector3d>> keyframe_points) {
  std::lock_guard<std::mutex> lock(places_mutex_);
  if (auto places = PlacesOf(scan.map); places.ok() && !(*places)->index.Contains(node_id)) {
    (*places)->index.Add(node_id, scan.trajectory, std::move(descriptor));
    (*places)->clouds[node_id] = std::move(keyframe_points);
    (*places)->viewpoints[scan.trajectory] = record.T_base_sensor.translation;
  }
}

absl::StatusOr<ScanStore::DeliveryCounts> FrontendEngine::Deliveries() { return store_->CountDeliveries(""); }

bool FrontendEngine::BackendReachable() {
  std::lock_guard<std::mutex> lock(delivery_mutex_);
  return last_delivery_error_.ok();
}

void FrontendEngine::DeliveryLoop() {
  double backoff_s = options_.retry_initial_s;
  std::unique_lock<std::mutex> lock(delivery_mutex_);
  while (!stopping_) {
    const uint64_t generation = work_generation_;
    lock.unlock();
    bool delivered_any = false;
    const absl::Status status = DeliverOnce(&delivered_any);
    lock.lock();
    if (!status.ok() && last_delivery_error_.ok()) {
      spdlog::warn("delivery to the backend failed, retrying: {}", std::string(status.message()));
    } else if (status.ok() && !last_delivery_error_.ok()) {
      spdlog::info("delivery to the backend resumed");
    }
    last_delivery_error_ = status;
    delivery_progress_.notify_all();
    if (!status.ok()) {
      delivery_wakeup_.wait_for(lock, std::chrono::duration<double>(backoff_s),
                                [this] { return stopping_; });
      backoff_s = std::min(2.0 * backoff_s, options_.retry_max_s);
      continue;
    }
    backoff_s = options_.retry_initial_s;
    if (delivered_any) continue;  // there may be more
    delivery_wakeup_.wait(lock,
                          [&] { return stopping_ || work_generation_ != generation; });
  }
}

absl::Status FrontendEngine::DeliverOnce(bool* delivered_any) {
  // Read before the pending deliveries: every commit counted here is in them or delivered.
  std::map<std::string, uint64_t> committed;
  {
    std::lock_guard<std::mutex> lock(settle_mutex_);
    committed = loop_commits_;
  }
  auto pending = store_->PendingDeliveries(options_.delivery_batch);
  if (!pending.ok()) return pending.status();
  absl::Status transient;
  for (const Pending& p : *pending) {
    {
      std::lock_guard<std::mutex> lock(delivery_mutex_);
      if (permanent_errors_.count(p.map)) continue;
    }
    // A permanent error (the backend refuses the data) stops this map's delivery and is
    // reported by Flush; a transient one is retried with backoff.
    auto fail = [&](const absl::Status& s, const std::string& what) {
      const absl::Status annotated(s.code(), absl::StrCat(what, ": ", s.message()));
      if (IsTransient(s) || s.code() == absl::StatusCode::kNotFound) {
        transient = annotated;
      } else {
        spdlog::error("map {}: {}; its delivery stops", p.map, std::string(annotated.message()));
        {
          std::lock_guard<std::mutex> lock(delivery_mutex_);
          permanent_errors_[p.map] = annotated;
        }
        // No solve will come: searches waiting for one go on.
        {
          std::lock_guard<std::mutex> lock(settle_mutex_);
          solved_loop_commits_[p.map] = std::numeric_limits<uint64_t>::max();
        }
        settled_.notify_all();
      }
    };
    std::set<std::pair<std::string, bool>> trajectories;
    for (const graph::Node& n : p.nodes) trajectories.emplace(n.trajectory, n.planar);
    bool ok = true;
    for (const auto& [trajectory, planar] : trajectories) {
      if (auto s = sink_->EnsureTrajectory(p.map, trajectory, planar); !s.ok()) {
        fail(s, absl::StrCat("creating trajectory ", trajectory, " of map ", p.map));
        ok = false;
        break;
      }
    }
    if (!ok) continue;
    std::vector<uint64_t> node_ids, edge_ids;
    if (!p.nodes.empty()) {
      if (auto s = sink_->AddNodes(p.map, p.nodes); !s.ok()) {
        fail(s, absl::StrCat("adding ", p.nodes.size(), " nodes to map ", p.map));
        continue;
      }
      for (const graph::Node& n : p.nodes) node_ids.push_back(n.id);
    }
    // Edges only once every pending node is delivered, so that their endpoints exist.
    if (p.nodes.size() < options_.delivery_batch && !p.edges.empty()) {
      if (auto s = sink_->AddEdges(p.map, p.edges); !s.ok()) {
        fail(s, absl::StrCat("adding ", p.edges.size(), " edges to map ", p.map));
      } else {
        for (const graph::Edge& e : p.edges) edge_ids.push_back(e.id);
      }
    }
    if (node_ids.empty() && edge_ids.empty()) continue;
    if (auto s = store_->MarkDelivered(p.map, node_ids, edge_ids); !s.ok()) return s;
    *delivered_any = true;
    const bool loops = std::any_of(p.edges.begin(), p.edges.end(), [](const graph::Edge& e) {
      return e.kind == graph::EdgeKind::kLoop || e.kind == graph::EdgeKind::kInterRobot;
    });
    if (loops && !edge_ids.empty() && !options_.settled_loop_search) {
      // A failed relaxation only leaves the searches on older estimates: no reason to stop.
      if (auto s = RefreshOptimizedPoses(p.map); !s.ok()) {
        spdlog::warn("map {}: relaxing after loop closures: {}", p.map, std::string(s.message()));
      }
    }
  }
  if (options_.settled_loop_search && transient.ok()) SettleMaps(committed);
  return transient;
}

void FrontendEngine::SettleMaps(const std::map<std::string, uint64_t>& committed) {
  for (const auto& [map, count] : committed) {
    {
      std::lock_guard<std::mutex> lock(settle_mutex_);
      if (solved_loop_commits_[map] >= count) continue;
    }
    {
      std::lock_guard<std::mutex> lock(delivery_mutex_);
      if (permanent_errors_.count(map)) continue;  // the waiting searches see the error
    }
    // Only once all of the map is delivered: the solve then holds exactly what was committed
    // before the searches that wait for it.
    auto counts = store_->CountDeliveries(map);
    if (!counts.ok() || counts->nodes_pending > 0 || counts->edges_pending > 0) continue;
    if (auto s = RefreshOptimizedPoses(map); !s.ok()) {
      // The searches go on with the older estimates rather than wait for a solve that failed.
      spdlog::warn("map {}: relaxing after loop closures: {}", map, std::string(s.message()));
    }
    {
      std::lock_guard<std::mutex> lock(settle_mutex_);
      solved_loop_commits_[map] = std::max(solved_loop_commits_[map], count);
    }
    settled_.notify_all();
  }
}

void FrontendEngine::WaitForSettledEstimates(const std::string& map) {
  if (!options_.settled_loop_search) return;
  uint64_t needed = 0;
  {
    std::lock_guard<std::mutex> lock(settle_mutex_);
    needed = loop_commits_[map];
    if (solved_loop_commits_[map] >= needed) return;
  }
  {
    std::lock_guard<std::mutex> lock(delivery_mutex_);
    if (permanent_errors_.count(map)) return;
    ++work_generation_;  // the delivery thread may be waiting for work
  }
  delivery_wakeup_.notify_all();
  std::unique_lock<std::mutex> lock(settle_mutex_);
  const bool settled =
      settled_.wait_for(lock, std::chrono::duration<double>(options_.settle_timeout_s),
                        [&] { return solved_loop_commits_[map] >= needed; });
  if (!settled) {
    ++unsettled_searches_;
    spdlog::warn("map {}: a loop search waited {} s for the backend's relaxation and goes on "
                 "with older estimates", map, options_.settle_timeout_s);
  }
}

absl::Status FrontendEngine::RefreshOptimizedPoses(const std::string& map) {
  auto optimized = sink_->Optimize(map, /*robust=*/true);
  if (!optimized.ok()) return optimized.status();
  auto poses = sink_->Poses(map, "");
  if (!poses.ok()) return poses.status();
  auto shared = std::make_shared<const std::unordered_map<uint64_t, Pose3>>(
      std::move(poses->optimized));
  std::lock_guard<std::mutex> lock(optimized_mutex_);
  optimized_[map] = std::move(shared);
  rejected_[map] = std::set<uint64_t>(optimized->rejected_edge_ids.begin(),
                                      optimized->rejected_edge_ids.end());
  return absl::OkStatus();
}

absl::StatusOr<FrontendEngine::LoopClosures> FrontendEngine::GetLoopClosures(
    const std::string& map, const std::string& trajectory) {
  auto candidates = store_->Loops(map, trajectory);
  if (!candidates.ok()) return candidates.status();
  LoopClosures out;
  out.candidates = std::move(*candidates);
  std::lock_guard<std::mutex> lock(optimized_mutex_);
  if (auto it = rejected_.find(map); it != rejected_.end()) out.rejected_by_backend = it->second;
  return out;
}

std::shared_ptr<const std::unordered_map<uint64_t, Pose3>> FrontendEngine::OptimizedPoses(
    const std::string& map) {
  static const auto kNone = std::make_shared<const std::unordered_map<uint64_t, Pose3>>();
  std::lock_guard<std::mutex> lock(optimized_mutex_);
  auto it = optimized_.find(map);
  return it != optimized_.end() ? it->second : kNone;
}

absl::StatusOr<FlushResult> FrontendEngine::Flush(const std::string& map, double timeout_s,
                                                  bool optimize) {
  const auto deadline = std::chrono::steady_clock::now() + std::chrono::duration<double>(timeout_s);
  FlushResult result;
  while (true) {
    auto counts = store_->CountDeliveries(map);
    if (!counts.ok()) return counts.status();
    result.nodes_delivered = counts->nodes_delivered;
    result.edges_delivered = counts->edges_delivered;
    if (counts->nodes_pending == 0 && counts->edges_pending == 0) break;
    std::unique_lock<std::mutex> lock(delivery_mutex_);
    if (auto it = permanent_errors_.find(map); it != permanent_errors_.end()) {
      return absl::FailedPreconditionError(
          absl::StrCat("the backend refused map ", map, "'s data: ", it->second.message()));
    }
    if (std::chrono::steady_clock::now() > deadline) {
      return absl::DeadlineExceededError(absl::StrCat(
          counts->nodes_pending, " keyframes and ", counts->edges_pending,
          " edges of map ", map, " are not delivered to the backend yet",
          last_delivery_error_.ok() ? std::string()
                                    : absl::StrCat("; last error: ", last_delivery_error_.message())));
    }
    ++work_generation_;  // wake the delivery thread in case it waits for work
    delivery_wakeup_.notify_all();
    delivery_progress_.wait_for(lock, std::chrono::milliseconds(100));
  }
  if (optimize) {
    auto optimized = sink_->Optimize(map, /*robust=*/true);
    if (!optimized.ok()) return optimized.status();
    result.optimization = *optimized;
    std::lock_guard<std::mutex> lock(optimized_mutex_);
    rejected_[map] = std::set<uint64_t>(optimized->rejected_edge_ids.begin(),
                                        optimized->rejected_edge_ids.end());
  }
  return result;
}

namespace {

// A scan's pose: its keyframe's optimised pose composed with the scan's registration to it, or
// the odometry estimate while the keyframe has not been optimised.
ScanPoseEntry ComposeScanPose(const ScanRecord& s, const BackendPoses& backend) {
  ScanPoseEntry e;
  e.scan_id = s.scan_id;
  e.stamp_ns = s.stamp_ns;
  if (auto it = backend.optimized.find(s.keyframe_id); it != backend.optimized.end()) {
    e.T_map_base = it->second * s.T_keyframe_base;
    e.optimized = true;
  } else {
    e.T_map_base = s.T_map_base;
  }
  return e;
}

}  // namespace

absl::StatusOr<ScanPoses> FrontendEngine::GetScanPoses(const std::string& map,
                                                       const std::string& trajectory) {
  auto record = store_->LoadTrajectory(map, trajectory);
  if (!record.ok()) return record.status();
  if (!record->has_value()) {
    return absl::NotFoundError(
        absl::StrCat("no trajectory '", trajectory, "' of map '", map, "' in this frontend"));
  }
  auto scans = store_->Scans(map, trajectory);
  if (!scans.ok()) return scans.status();
  auto backend = sink_->Poses(map, trajectory);
  if (!backend.ok()) return backend.status();
  ScanPoses out;
  out.revision = backend->revision;
  out.poses.reserve(scans->size());
  for (const ScanRecord& s : *scans) out.poses.push_back(ComposeScanPose(s, *backend));
  return out;
}

absl::Status FrontendEngine::ExportScans(const std::string& map, const std::string& trajectory,
                                         bool all_scans,
                                         const std::function<absl::Status(const ExportedScan&)>& emit) {
  auto trajectories = store_->Trajectories(map);
  if (!trajectories.ok()) return trajectories.status();
  std::vector<TrajectoryRecord> chosen;
  for (TrajectoryRecord& t : *trajectories) {
    if (trajectory.empty() || t.name == trajectory) chosen.push_back(std::move(t));
  }
  if (chosen.empty()) {
    return absl::NotFoundError(trajectory.empty()
                                   ? absl::StrCat("map '", map, "' has no trajectory in this frontend")
                                   : absl::StrCat("no trajectory '", trajectory, "' of map '", map,
                                                  "' in this frontend"));
  }
  auto backend = sink_->Poses(map, trajectory);
  if (!backend.ok()) return backend.status();
  for (const TrajectoryRecord& t : chosen) {
    auto scans = store_->Scans(map, t.name);
    if (!scans.ok()) return scans.status();
    const Pose3 T_sensor_base = t.T_base_sensor.Inverse();
    for (const ScanRecord& s : *scans) {
      if (!all_scans && !s.new_keyframe) continue;
      std::vector<Eigen::Vector3f> points_base;
      if (all_scans) {
        auto cloud = store_->ScanCloud(map, t.name, s.scan_id);
        if (!cloud.ok()) return cloud.status();
        if (!cloud->has_value()) {
          return absl::FailedPreconditionError(absl::StrCat(
              "scan ", s.scan_id, " of '", t.name,
              "' was not kept: start tether-frontend with --keep-scans to export every scan, or "
              "export the keyframes"));
        }
        points_base = std::move(**cloud);
      } else {
        auto cloud = store_->KeyframeCloud(map, s.keyframe_id);
        if (!cloud.ok()) return cloud.status();
        points_base = std::move(*cloud);
      }
      const ScanPoseEntry pose = ComposeScanPose(s, *backend);
      ExportedScan e;
      e.trajectory = t.name;
      e.scan_id = s.scan_id;
      e.stamp_ns = s.stamp_ns;
      e.keyframe = s.new_keyframe;
      e.T_map_base = pose.T_map_base;
      e.optimized = pose.optimized;
      e.T_base_sensor = t.T_base_sensor;
      e.planar = t.planar;
      e.downsampled = !all_scans;
      e.revision = backend->revision;
      const Eigen::Matrix3f R = T_sensor_base.rotation.toRotationMatrix().cast<float>();
      const Eigen::Vector3f translation = T_sensor_base.translation.cast<float>();
      e.points_sensor.reserve(points_base.size());
      for (const Eigen::Vector3f& p : points_base) e.points_sensor.push_back(R * p + translation);
      if (auto st = emit(e); !st.ok()) return st;
    }
  }
  return absl::OkStatus();
}

}  // namespace tether::frontend
