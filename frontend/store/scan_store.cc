#include "frontend/store/scan_store.h"

#include <cstring>
#include <map>

#include "absl/strings/str_cat.h"
#include "common/io/zstd_codec.h"
#include "common/store/edge_row.h"

namespace tether::frontend {
namespace {

using sqlite::FromSql;
using sqlite::Statement;
using sqlite::ToSql;

constexpr const char* kSchema = R"sql(
CREATE TABLE IF NOT EXISTS trajectories(
  map TEXT NOT NULL, name TEXT NOT NULL, planar INTEGER NOT NULL,
  base_sensor BLOB NOT NULL,
  last_scan_id INTEGER NOT NULL, last_stamp_ns INTEGER NOT NULL,
  reference_id INTEGER NOT NULL, state BLOB NOT NULL, loop_closure BLOB NOT NULL,
  PRIMARY KEY(map, name)) WITHOUT ROWID;
CREATE TABLE IF NOT EXISTS scans(
  map TEXT NOT NULL, trajectory TEXT NOT NULL, scan_id INTEGER NOT NULL,
  stamp_ns INTEGER NOT NULL, keyframe_id INTEGER NOT NULL, new_keyframe INTEGER NOT NULL,
  poses BLOB NOT NULL, quality BLOB NOT NULL,
  PRIMARY KEY(map, trajectory, scan_id)) WITHOUT ROWID;
CREATE TABLE IF NOT EXISTS keyframes(
  map TEXT NOT NULL, id INTEGER NOT NULL, trajectory TEXT NOT NULL, scan_id INTEGER NOT NULL,
  stamp_ns INTEGER NOT NULL, planar INTEGER NOT NULL,
  x REAL, y REAL, z REAL, qx REAL, qy REAL, qz REAL, qw REAL,
  points BLOB NOT NULL, delivered INTEGER NOT NULL,
  PRIMARY KEY(map, id)) WITHOUT ROWID;
CREATE INDEX IF NOT EXISTS keyframes_pending ON keyframes(delivered, map);
CREATE TABLE IF NOT EXISTS edges(
  map TEXT NOT NULL, id INTEGER NOT NULL, from_id INTEGER NOT NULL, to_id INTEGER NOT NULL,
  kind INTEGER NOT NULL, planar INTEGER NOT NULL,
  x REAL, y REAL, z REAL, qx REAL, qy REAL, qz REAL, qw REAL,
  information BLOB NOT NULL, delivered INTEGER NOT NULL,
  PRIMARY KEY(map, id)) WITHOUT ROWID;
CREATE INDEX IF NOT EXISTS edges_pending ON edges(delivered, map);
CREATE TABLE IF NOT EXISTS loop_candidates(
  map TEXT NOT NULL, trajectory TEXT NOT NULL, from_id INTEGER NOT NULL, to_id INTEGER NOT NULL,
  verified INTEGER NOT NULL, reason TEXT NOT NULL, distance_m REAL, view_overlap REAL,
  registered_overlap REAL, rmse_m REAL, edge_id INTEGER NOT NULL,
  surface_agreement REAL NOT NULL DEFAULT -1,
  PRIMARY KEY(map, from_id, to_id)) WITHOUT ROWID;
-- Whole scans, kept for export: packed float32 x y z (base frame), zstd.
CREATE TABLE IF NOT EXISTS scan_clouds(
  map TEXT NOT NULL, trajectory TEXT NOT NULL, scan_id INTEGER NOT NULL,
  point_count INTEGER NOT NULL, points BLOB NOT NULL,
  PRIMARY KEY(map, trajectory, scan_id)) WITHOUT ROWID;
)sql";

// Poses and small records travel as packed doubles.
void AppendPose(const Pose3& p, std::vector<double>* out) {
  out->insert(out->end(), {p.translation.x(), p.translation.y(), p.translation.z(),
                           p.rotation.x(), p.rotation.y(), p.rotation.z(), p.rotation.w()});
}

Pose3 PoseAt(const double* v) {
  return Pose3{Eigen::Quaterniond(v[6], v[3], v[4], v[5]), Eigen::Vector3d(v[0], v[1], v[2])};
}

std::vector<double> ReadDoubles(const Statement& q, int col) {
  std::vector<double> v(q.BlobBytes(col) / sizeof(double));
  if (!v.empty()) std::memcpy(v.data(), q.Blob(col), v.size() * sizeof(double));
  return v;
}

Statement& BindDoubles(Statement& q, int col, const std::vector<double>& v) {
  return q.BindBlob(col, v.data(), v.size() * sizeof(double));
}

// State blob: T_map_reference, T_map_last, T_map_before_last, has_odom, T_odom_last,
// next_is_keyframe, then has_odom_reference, T_odom_reference (absent from stores written
// before the odometry fused the wheels: read as unset, the wheels join at the next keyframe),
// then the last interval in seconds (absent before constant velocity in time: read as unknown,
// the next prediction repeats the last increment).
constexpr size_t kStateDoublesBeforeWheelReference = 7 * 4 + 2;
constexpr size_t kStateDoublesBeforeInterval = kStateDoublesBeforeWheelReference + 8;
constexpr size_t kStateDoubles = kStateDoublesBeforeInterval + 1;

std::vector<double> PackState(const odometry::OdometryState& s) {
  std::vector<double> v;
  AppendPose(s.T_map_reference, &v);
  AppendPose(s.T_map_last, &v);
  AppendPose(s.T_map_before_last, &v);
  v.push_back(s.T_odom_last ? 1.0 : 0.0);
  AppendPose(s.T_odom_last.value_or(Pose3::Identity()), &v);
  v.push_back(s.next_is_keyframe ? 1.0 : 0.0);
  v.push_back(s.T_odom_reference ? 1.0 : 0.0);
  AppendPose(s.T_odom_reference.value_or(Pose3::Identity()), &v);
  v.push_back(s.last_interval_s);
  return v;
}

odometry::OdometryState UnpackState(const std::vector<double>& v) {
  odometry::OdometryState s;
  s.T_map_reference = PoseAt(&v[0]);
  s.T_map_last = PoseAt(&v[7]);
  s.T_map_before_last = PoseAt(&v[14]);
  if (v[21] != 0.0) s.T_odom_last = PoseAt(&v[22]);
  s.next_is_keyframe = v[29] != 0.0;
  if (v.size() >= kStateDoublesBeforeInterval && v[30] != 0.0) s.T_odom_reference = PoseAt(&v[31]);
  if (v.size() >= kStateDoubles) s.last_interval_s = v[kStateDoublesBeforeInterval];
  return s;
}

// Quality blob: 13 scalars, then the 36 information values.
constexpr size_t kQualityDoubles = 13 + 36;

std::vector<double> PackQuality(const ScanQuality& q) {
  std::vector<double> v = {q.has_registration ? 1.0 : 0.0,
                           q.converged ? 1.0 : 0.0,
                           static_cast<double>(q.iterations),
                           q.inlier_ratio,
                           q.overlap,
                           q.rmse_m,
                           q.alignability,
                           q.degenerate ? 1.0 : 0.0,
                           q.degenerate_direction.x(),
                           q.degenerate_direction.y(),
                           q.degenerate_direction.z(),
                           q.accepted ? 1.0 : 0.0};
  v.push_back(q.seconds);
  v.insert(v.end(), q.information.data(), q.information.data() + 36);
  return v;
}

ScanQuality UnpackQuality(const std::vector<double>& v) {
  ScanQuality q;
  q.has_registration = v[0] != 0.0;
  q.converged = v[1] != 0.0;
  q.iterations = static_cast<int>(v[2]);
  q.inlier_ratio = v[3];
  q.overlap = v[4];
  q.rmse_m = v[5];
  q.alignability = v[6];
  q.degenerate = v[7] != 0.0;
  q.degenerate_direction = Eigen::Vector3d(v[8], v[9], v[10]);
  q.accepted = v[11] != 0.0;
  q.seconds = v[12];
  std::memcpy(q.information.data(), &v[13], 36 * sizeof(double));
  return q;
}

// Loop-closure blob: enabled, S, E, O, separation, overlap voxel, max verified, verified
// overlap, coarse correspondence distance.
std::vector<double> PackLoops(const loops::LoopClosureConfig& c) {
  return {c.enabled ? 1.0 : 0.0, static_cast<double>(c.sample_every), c.max_distance_m,
          c.min_view_overlap, c.min_separation_m, c.overlap_voxel_m,
          static_cast<double>(c.max_verified), c.min_verified_overlap,
          c.coarse_correspondence_m};
}

loops::LoopClosureConfig UnpackLoops(const std::vector<double>& v) {
  loops::LoopClosureConfig c;
  c.enabled = v[0] != 0.0;
  c.sample_every = static_cast<int>(v[1]);
  c.max_distance_m = v[2];
  c.min_view_overlap = v[3];
  c.min_separation_m = v[4];
  c.overlap_voxel_m = v[5];
  c.max_verified = static_cast<int>(v[6]);
  c.min_verified_overlap = v[7];
  c.coarse_correspondence_m = v[8];
  return c;
}

// Packed float32 x y z records as points.
std::vector<Eigen::Vector3f> UnpackPoints(const void* data, size_t bytes) {
  const size_t n = bytes / (3 * sizeof(float));
  const auto* f = static_cast<const float*>(data);
  std::vector<Eigen::Vector3f> points;
  points.reserve(n);
  for (size_t i = 0; i < n; ++i) points.emplace_back(f[3 * i], f[3 * i + 1], f[3 * i + 2]);
  return points;
}

absl::Status Corrupt(const std::string& what) {
  return absl::DataLossError(absl::StrCat("frontend store: ", what, " has the wrong size"));
}

// A row of "SELECT scan_id, stamp_ns, keyframe_id, new_keyframe, poses, quality FROM scans".
absl::StatusOr<ScanRecord> ReadScan(const Statement& q, const std::string& map,
                                    const std::string& trajectory) {
  ScanRecord r;
  r.map = map;
  r.trajectory = trajectory;
  r.scan_id = FromSql(q.Int(0));
  r.stamp_ns = q.Int(1);
  r.keyframe_id = FromSql(q.Int(2));
  r.new_keyframe = q.Int(3) != 0;
  const std::vector<double> poses = ReadDoubles(q, 4);
  const std::vector<double> quality = ReadDoubles(q, 5);
  if (poses.size() != 14 || quality.size() != kQualityDoubles) return Corrupt("scan record");
  r.T_keyframe_base = PoseAt(&poses[0]);
  r.T_map_base = PoseAt(&poses[7]);
  r.quality = UnpackQuality(quality);
  return r;
}

}  // namespace

absl::StatusOr<std::unique_ptr<ScanStore>> ScanStore::Open(const std::string& data_dir) {
  auto db = sqlite::Database::Open(data_dir, "frontend.db", kSchema);
  if (!db.ok()) return db.status();
  // A store written before loop candidates kept their surface agreement gets the column, its
  // candidates "not measured".
  bool has_surface_agreement = false;
  {
    Statement columns(**db, "SELECT name FROM pragma_table_info('loop_candidates')");
    if (!columns.ok()) return (*db)->PrepareError();
    while (columns.Step()) has_surface_agreement = has_surface_agreement || columns.Text(0) == "surface_agreement";
  }
  if (!has_surface_agreement) {
    if (auto st = (*db)->Exec("ALTER TABLE loop_candidates ADD COLUMN surface_agreement REAL NOT NULL DEFAULT -1");
        !st.ok()) {
      return st;
    }
  }
  return std::unique_ptr<ScanStore>(new ScanStore(std::move(*db)));
}

absl::StatusOr<std::optional<TrajectoryRecord>> ScanStore::LoadTrajectory(
    const std::string& map, const std::string& name) {
  std::lock_guard<std::mutex> lock(mutex_);
  Statement q(*db_,
              "SELECT planar, base_sensor, last_scan_id, last_stamp_ns, reference_id, state, "
              "loop_closure FROM trajectories WHERE map = ? AND name = ?");
  if (!q.ok()) return db_->PrepareError();
  q.Bind(1, map).Bind(2, name);
  if (!q.Step()) return std::optional<TrajectoryRecord>();
  TrajectoryRecord r;
  r.map = map;
  r.name = name;
  r.planar = q.Int(0) != 0;
  const std::vector<double> base_sensor = ReadDoubles(q, 1);
  const std::vector<double> state = ReadDoubles(q, 5);
  if (base_sensor.size() != 7) return Corrupt("trajectory " + name + " extrinsic");
  if (state.size() != kStateDoubles && state.size() != kStateDoublesBeforeInterval &&
      state.size() != kStateDoublesBeforeWheelReference) {
    return Corrupt("trajectory " + name + " state");
  }
  r.T_base_sensor = PoseAt(base_sensor.data());
  r.last_scan_id = q.Int(2);
  r.last_stamp_ns = q.Int(3);
  r.state = UnpackState(state);
  r.state.reference_id = FromSql(q.Int(4));
  r.state.last_stamp_ns = r.last_stamp_ns;
  const std::vector<double> loop_closure = ReadDoubles(q, 6);
  if (loop_closure.size() != 9) return Corrupt("trajectory " + name + " loop-closure options");
  r.loop_closure = UnpackLoops(loop_closure);
  if (r.last_scan_id >= 0) {
    Statement k(*db_, "SELECT points FROM keyframes WHERE map = ? AND id = ?");
    if (!k.ok()) return db_->PrepareError();
    k.Bind(1, map).Bind(2, ToSql(r.state.reference_id));
    if (!k.Step()) {
      return absl::DataLossError(absl::StrCat("frontend store: reference keyframe ",
                                              r.state.reference_id, " of ", name, " is missing"));
    }
    const size_t n = k.BlobBytes(0) / (3 * sizeof(float));
    const auto* f = static_cast<const float*>(k.Blob(0));
    r.state.reference_points.reserve(n);
    for (size_t i = 0; i < n; ++i) {
      r.state.reference_points.emplace_back(f[3 * i], f[3 * i + 1], f[3 * i + 2]);
    }
  }
  return std::optional<TrajectoryRecord>(std::move(r));
}

absl::Status ScanStore::CreateTrajectory(const TrajectoryRecord& r) {
  std::lock_guard<std::mutex> lock(mutex_);
  Statement q(*db_,
              "INSERT INTO trajectories(map, name, planar, base_sensor, last_scan_id, "
              "last_stamp_ns, reference_id, state, loop_closure) VALUES(?, ?, ?, ?, ?, ?, ?, ?, ?)");
  if (!q.ok()) return db_->PrepareError();
  std::vector<double> base_sensor;
  AppendPose(r.T_base_sensor, &base_sensor);
  q.Bind(1, r.map).Bind(2, r.name).Bind(3, int64_t{r.planar});
  BindDoubles(q, 4, base_sensor).Bind(5, r.last_scan_id).Bind(6, r.last_stamp_ns);
  q.Bind(7, ToSql(r.state.reference_id));
  BindDoubles(q, 8, PackState(r.state));
  return BindDoubles(q, 9, PackLoops(r.loop_closure)).Run();
}

absl::StatusOr<std::optional<ScanRecord>> ScanStore::FindScan(const std::string& map,
                                                              const std::string& trajectory,
                                                              uint64_t scan_id) {
  std::lock_guard<std::mutex> lock(mutex_);
  Statement q(*db_,
              "SELECT scan_id, stamp_ns, keyframe_id, new_keyframe, poses, quality FROM scans "
              "WHERE map = ? AND trajectory = ? AND scan_id = ?");
  if (!q.ok()) return db_->PrepareError();
  q.Bind(1, map).Bind(2, trajectory).Bind(3, ToSql(scan_id));
  if (!q.Step()) return std::optional<ScanRecord>();
  auto r = ReadScan(q, map, trajectory);
  if (!r.ok()) return r.status();
  return std::optional<ScanRecord>(std::move(*r));
}

absl::Status ScanStore::Commit(const ScanCommit& c) {
  std::lock_guard<std::mutex> lock(mutex_);
  return db_->InTransaction([&]() -> absl::Status {
    const ScanRecord& s = c.scan;
    {
      Statement q(*db_,
                  "INSERT INTO scans(map, trajectory, scan_id, stamp_ns, keyframe_id, "
                  "new_keyframe, poses, quality) VALUES(?, ?, ?, ?, ?, ?, ?, ?)");
      if (!q.ok()) return db_->PrepareError();
      std::vector<double> poses;
      AppendPose(s.T_keyframe_base, &poses);
      AppendPose(s.T_map_base, &poses);
      q.Bind(1, s.map).Bind(2, s.trajectory).Bind(3, ToSql(s.scan_id)).Bind(4, s.stamp_ns);
      q.Bind(5, ToSql(s.keyframe_id)).Bind(6, int64_t{s.new_keyframe});
      BindDoubles(q, 7, poses);
      if (auto st = BindDoubles(q, 8, PackQuality(s.quality)).Run(); !st.ok()) return st;
    }
    if (c.keyframe) {
      const KeyframeRecord& k = *c.keyframe;
      Statement q(*db_,
                  "INSERT INTO keyframes(map, id, trajectory, scan_id, stamp_ns, planar, x, y, "
                  "z, qx, qy, qz, qw, points, delivered) "
                  "VALUES(?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, 0)");
      if (!q.ok()) return db_->PrepareError();
      q.Bind(1, s.map).Bind(2, ToSql(k.node.id)).Bind(3, k.node.trajectory);
      q.Bind(4, ToSql(k.scan_id)).Bind(5, k.node.stamp_ns).Bind(6, int64_t{k.node.planar});
      q.BindPose(7, k.node.T_map_node);
      q.BindBlob(14, k.points_base.data(), k.points_base.size() * 3 * sizeof(float));
      if (auto st = q.Run(); !st.ok()) return st;
    }
    if (c.scan_points_base) {
      const auto& points = *c.scan_points_base;
      auto packed = io::ZstdCompress(std::string_view(reinterpret_cast<const char*>(points.data()),
                                                      points.size() * 3 * sizeof(float)));
      if (!packed.ok()) return packed.status();
      Statement q(*db_,
                  "INSERT OR REPLACE INTO scan_clouds(map, trajectory, scan_id, point_count, points) "
                  "VALUES(?, ?, ?, ?, ?)");
      if (!q.ok()) return db_->PrepareError();
      q.Bind(1, s.map).Bind(2, s.trajectory).Bind(3, ToSql(s.scan_id));
      q.Bind(4, static_cast<int64_t>(points.size()));
      q.BindBlob(5, packed->data(), packed->size());
      if (auto st = q.Run(); !st.ok()) return st;
    }
    std::vector<const graph::Edge*> edges;
    if (c.edge) edges.push_back(&*c.edge);
    for (const graph::Edge& e : c.loop_edges) edges.push_back(&e);
    if (!edges.empty()) {
      Statement q(*db_,
                  "INSERT OR IGNORE INTO edges(map, id, from_id, to_id, kind, planar, x, y, z, "
                  "qx, qy, qz, qw, information, delivered) "
                  "VALUES(?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, 0)");
      if (!q.ok()) return db_->PrepareError();
      for (const graph::Edge* e : edges) {
        q.Bind(1, s.map);
        store::BindEdgeRow(q, 2, *e);
        if (auto st = q.Run(); !st.ok()) return st;
      }
    }
    if (!c.loop_records.empty()) {
      Statement q(*db_,
                  "INSERT OR REPLACE INTO loop_candidates(map, trajectory, from_id, to_id, "
                  "verified, reason, distance_m, view_overlap, registered_overlap, rmse_m, "
                  "edge_id, surface_agreement) VALUES(?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)");
      if (!q.ok()) return db_->PrepareError();
      for (const LoopRecord& l : c.loop_records) {
        q.Bind(1, s.map).Bind(2, l.trajectory).Bind(3, ToSql(l.from_id)).Bind(4, ToSql(l.to_id));
        q.Bind(5, int64_t{l.verified}).Bind(6, l.reason).Bind(7, l.distance_m);
        q.Bind(8, l.view_overlap).Bind(9, l.registered_overlap).Bind(10, l.rmse_m);
        if (auto st = q.Bind(11, ToSql(l.edge_id)).Bind(12, l.surface_agreement).Run(); !st.ok()) return st;
      }
    }
    Statement q(*db_,
                "UPDATE trajectories SET last_scan_id = ?, last_stamp_ns = ?, reference_id = ?, "
                "state = ? WHERE map = ? AND name = ?");
    if (!q.ok()) return db_->PrepareError();
    q.Bind(1, static_cast<int64_t>(s.scan_id)).Bind(2, s.stamp_ns);
    q.Bind(3, ToSql(c.state_after.reference_id));
    BindDoubles(q, 4, PackState(c.state_after)).Bind(5, s.map).Bind(6, s.trajectory);
    return q.Run();
  });
}

absl::StatusOr<std::vector<Pending>> ScanStore::PendingDeliveries(size_t limit) {
  std::lock_guard<std::mutex> lock(mutex_);
  std::map<std::string, Pending> by_map;
  {
    Statement q(*db_,
                "SELECT map, id, trajectory, stamp_ns, planar, x, y, z, qx, qy, qz, qw "
                "FROM keyframes WHERE delivered = 0 ORDER BY map, id LIMIT ?");
    if (!q.ok()) return db_->PrepareError();
    q.Bind(1, static_cast<int64_t>(limit));
    while (q.Step()) {
      graph::Node n;
      n.id = FromSql(q.Int(1));
      n.trajectory = q.Text(2);
      n.stamp_ns = q.Int(3);
      n.planar = q.Int(4) != 0;
      n.T_map_node = q.PoseAt(5);
      by_map[q.Text(0)].nodes.push_back(std::move(n));
    }
  }
  {
    Statement q(*db_,
                "SELECT map, id, from_id, to_id, kind, planar, x, y, z, qx, qy, qz, qw, "
                "information FROM edges WHERE delivered = 0 ORDER BY map, id LIMIT ?");
    if (!q.ok()) return db_->PrepareError();
    q.Bind(1, static_cast<int64_t>(limit));
    while (q.Step()) {
      auto e = store::ReadEdgeRow(q, 1);
      if (!e.ok()) return absl::DataLossError(absl::StrCat("frontend store: ", e.status().message()));
      by_map[q.Text(0)].edges.push_back(std::move(*e));
    }
  }
  std::vector<Pending> out;
  for (auto& [map, pending] : by_map) {
    pending.map = map;
    out.push_back(std::move(pending));
  }
  return out;
}

absl::Status ScanStore::MarkDelivered(const std::string& map,
                                      const std::vector<uint64_t>& node_ids,
                                      const std::vector<uint64_t>& edge_ids) {
  std::lock_guard<std::mutex> lock(mutex_);
  return db_->InTransaction([&]() -> absl::Status {
    Statement nodes(*db_, "UPDATE keyframes SET delivered = 1 WHERE map = ? AND id = ?");
    Statement edges(*db_, "UPDATE edges SET delivered = 1 WHERE map = ? AND id = ?");
    if (!nodes.ok() || !edges.ok()) return db_->PrepareError();
    for (uint64_t id : node_ids) {
      if (auto s = nodes.Bind(1, map).Bind(2, ToSql(id)).Run(); !s.ok()) return s;
    }
    for (uint64_t id : edge_ids) {
      if (auto s = edges.Bind(1, map).Bind(2, ToSql(id)).Run(); !s.ok()) return s;
    }
    return absl::OkStatus();
  });
}

absl::StatusOr<ScanStore::DeliveryCounts> ScanStore::CountDeliveries(const std::string& map) {
  std::lock_guard<std::mutex> lock(mutex_);
  DeliveryCounts counts;
  for (const char* table : {"keyframes", "edges"}) {
    const std::string sql = absl::StrCat("SELECT delivered, COUNT(*) FROM ", table,
                                         map.empty() ? "" : " WHERE map = ?", " GROUP BY delivered");
    Statement q(*db_, sql.c_str());
    if (!q.ok()) return db_->PrepareError();
    if (!map.empty()) q.Bind(1, map);
    const bool nodes = std::string(table) == "keyframes";
    while (q.Step()) {
      const auto n = static_cast<uint64_t>(q.Int(1));
      const bool delivered = q.Int(0) != 0;
      (nodes ? (delivered ? counts.nodes_delivered : counts.nodes_pending)
             : (delivered ? counts.edges_delivered : counts.edges_pending)) += n;
    }
  }
  return counts;
}

absl::StatusOr<std::vector<LoopRecord>> ScanStore::Loops(const std::string& map,
                                                         const std::string& trajectory) {
  std::lock_guard<std::mutex> lock(mutex_);
  Statement q(*db_,
              "SELECT trajectory, from_id, to_id, verified, reason, distance_m, view_overlap, "
              "registered_overlap, rmse_m, edge_id, surface_agreement FROM loop_candidates "
              "WHERE map = ? AND (? = '' OR trajectory = ?) ORDER BY to_id, from_id");
  if (!q.ok()) return db_->PrepareError();
  q.Bind(1, map).Bind(2, trajectory).Bind(3, trajectory);
  std::vector<LoopRecord> out;
  while (q.Step()) {
    LoopRecord l;
    l.trajectory = q.Text(0);
    l.from_id = FromSql(q.Int(1));
    l.to_id = FromSql(q.Int(2));
    l.verified = q.Int(3) != 0;
    l.reason = q.Text(4);
    l.distance_m = q.Real(5);
    l.view_overlap = q.Real(6);
    l.registered_overlap = q.Real(7);
    l.rmse_m = q.Real(8);
    l.edge_id = FromSql(q.Int(9));
    l.surface_agreement = q.Real(10);
    out.push_back(std::move(l));
  }
  return out;
}

absl::StatusOr<std::vector<ScanRecord>> ScanStore::Scans(const std::string& map,
                                                         const std::string& trajectory) {
  std::lock_guard<std::mutex> lock(mutex_);
  Statement q(*db_,
              "SELECT scan_id, stamp_ns, keyframe_id, new_keyframe, poses, quality FROM scans "
              "WHERE map = ? AND trajectory = ? ORDER BY scan_id");
  if (!q.ok()) return db_->PrepareError();
  q.Bind(1, map).Bind(2, trajectory);
  std::vector<ScanRecord> out;
  while (q.Step()) {
    auto r = ReadScan(q, map, trajectory);
    if (!r.ok()) return r.status();
    out.push_back(std::move(*r));
  }
  return out;
}

absl::StatusOr<std::vector<KeyframeRecord>> ScanStore::Keyframes(const std::string& map,
                                                                 const std::string& trajectory,
                                                                 bool with_points) {
  std::lock_guard<std::mutex> lock(mutex_);
  Statement q(*db_,
              "SELECT id, trajectory, scan_id, stamp_ns, planar, x, y, z, qx, qy, qz, qw, points "
              "FROM keyframes WHERE map = ? AND (? = '' OR trajectory = ?) ORDER BY id");
  if (!q.ok()) return db_->PrepareError();
  q.Bind(1, map).Bind(2, trajectory).Bind(3, trajectory);
  std::vector<KeyframeRecord> out;
  while (q.Step()) {
    KeyframeRecord k;
    k.node.id = FromSql(q.Int(0));
    k.node.trajectory = q.Text(1);
    k.scan_id = FromSql(q.Int(2));
    k.node.stamp_ns = q.Int(3);
    k.node.planar = q.Int(4) != 0;
    k.node.T_map_node = q.PoseAt(5);
    if (with_points) k.points_base = UnpackPoints(q.Blob(12), q.BlobBytes(12));
    out.push_back(std::move(k));
  }
  return out;
}

absl::StatusOr<std::vector<TrajectoryRecord>> ScanStore::Trajectories(const std::string& map) {
  std::lock_guard<std::mutex> lock(mutex_);
  Statement q(*db_, "SELECT name, planar, base_sensor, last_scan_id, last_stamp_ns FROM trajectories "
                    "WHERE map = ? ORDER BY name");
  if (!q.ok()) return db_->PrepareError();
  q.Bind(1, map);
  std::vector<TrajectoryRecord> out;
  while (q.Step()) {
    TrajectoryRecord r;
    r.map = map;
    r.name = q.Text(0);
    r.planar = q.Int(1) != 0;
    const std::vector<double> base_sensor = ReadDoubles(q, 2);
    if (base_sensor.size() != 7) return Corrupt("trajectory " + r.name + " extrinsic");
    r.T_base_sensor = PoseAt(base_sensor.data());
    r.last_scan_id = q.Int(3);
    r.last_stamp_ns = q.Int(4);
    out.push_back(std::move(r));
  }
  return out;
}

absl::StatusOr<std::vector<Eigen::Vector3f>> ScanStore::KeyframeCloud(const std::string& map,
                                                                      uint64_t node_id) {
  std::lock_guard<std::mutex> lock(mutex_);
  Statement q(*db_, "SELECT points FROM keyframes WHERE map = ? AND id = ?");
  if (!q.ok()) return db_->PrepareError();
  q.Bind(1, map).Bind(2, ToSql(node_id));
  if (!q.Step()) return absl::NotFoundError(absl::StrCat("no keyframe ", node_id, " in map '", map, "'"));
  return UnpackPoints(q.Blob(0), q.BlobBytes(0));
}

absl::StatusOr<std::optional<std::vector<Eigen::Vector3f>>> ScanStore::ScanCloud(
    const std::string& map, const std::string& trajectory, uint64_t scan_id) {
  std::lock_guard<std::mutex> lock(mutex_);
  Statement q(*db_, "SELECT point_count, points FROM scan_clouds WHERE map = ? AND trajectory = ? "
                    "AND scan_id = ?");
  if (!q.ok()) return db_->PrepareError();
  q.Bind(1, map).Bind(2, trajectory).Bind(3, ToSql(scan_id));
  if (!q.Step()) return std::optional<std::vector<Eigen::Vector3f>>();
  const size_t count = static_cast<size_t>(q.Int(0));
  auto raw = io::ZstdDecompress(
      std::string_view(static_cast<const char*>(q.Blob(1)), q.BlobBytes(1)), count * 3 * sizeof(float));
  if (!raw.ok()) {
    return absl::DataLossError(absl::StrCat("frontend store: scan ", scan_id, " of ", trajectory,
                                            ": cloud unreadable: ", raw.status().message()));
  }
  return std::optional<std::vector<Eigen::Vector3f>>(UnpackPoints(raw->data(), raw->size()));
}

}  // namespace tether::frontend
