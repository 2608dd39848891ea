#include "server/store/sqlite_store.h"

#include <cstdlib>
#include <cstring>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_join.h"
#include "absl/strings/str_split.h"
#include "common/store/edge_row.h"

namespace tether::store {
namespace {

constexpr const char* kSchema = R"sql(
CREATE TABLE IF NOT EXISTS maps(
  name TEXT PRIMARY KEY,
  revision INTEGER NOT NULL,
  opt_revision INTEGER NOT NULL DEFAULT 0,
  opt_initial_chi2 REAL NOT NULL DEFAULT 0,
  opt_final_chi2 REAL NOT NULL DEFAULT 0,
  opt_iterations INTEGER NOT NULL DEFAULT 0,
  opt_seconds REAL NOT NULL DEFAULT 0,
  opt_termination TEXT NOT NULL DEFAULT '',
  opt_converged INTEGER NOT NULL DEFAULT 0,
  opt_nodes INTEGER NOT NULL DEFAULT 0,
  opt_edges INTEGER NOT NULL DEFAULT 0,
  opt_components INTEGER NOT NULL DEFAULT 0,
  opt_initialization INTEGER NOT NULL DEFAULT 0);
CREATE TABLE IF NOT EXISTS trajectories(
  map TEXT NOT NULL, name TEXT NOT NULL, planar INTEGER NOT NULL,
  PRIMARY KEY(map, name)) WITHOUT ROWID;
CREATE TABLE IF NOT EXISTS nodes(
  map TEXT NOT NULL, id INTEGER NOT NULL, trajectory TEXT NOT NULL, stamp_ns INTEGER NOT NULL,
  x REAL, y REAL, z REAL, qx REAL, qy REAL, qz REAL, qw REAL,
  PRIMARY KEY(map, id)) WITHOUT ROWID;
CREATE TABLE IF NOT EXISTS edges(
  map TEXT NOT NULL, id INTEGER NOT NULL, from_id INTEGER NOT NULL, to_id INTEGER NOT NULL,
  kind INTEGER NOT NULL, planar INTEGER NOT NULL,
  x REAL, y REAL, z REAL, qx REAL, qy REAL, qz REAL, qw REAL,
  information BLOB NOT NULL,
  PRIMARY KEY(map, id)) WITHOUT ROWID;
CREATE TABLE IF NOT EXISTS robust_results(
  map TEXT PRIMARY KEY, robust INTEGER NOT NULL, inlier_chi2 REAL NOT NULL,
  rejected BLOB NOT NULL) WITHOUT ROWID;
-- The merge gate's last word: held edge ids (packed uint64) and one line per merge,
-- fields separated by tabs and trajectory names by 0x1f (names are printable).
CREATE TABLE IF NOT EXISTS merge_results(
  map TEXT PRIMARY KEY, held BLOB NOT NULL, merges TEXT NOT NULL) WITHOUT ROWID;
CREATE TABLE IF NOT EXISTS live_settings(
  map TEXT PRIMARY KEY, enabled INTEGER NOT NULL, robust INTEGER NOT NULL,
  max_iterations INTEGER NOT NULL, min_links INTEGER NOT NULL) WITHOUT ROWID;
CREATE TABLE IF NOT EXISTS optimized(
  map TEXT NOT NULL, id INTEGER NOT NULL,
  x REAL, y REAL, z REAL, qx REAL, qy REAL, qz REAL, qw REAL,
  PRIMARY KEY(map, id)) WITHOUT ROWID;
)sql";

using sqlite::FromSql;
using sqlite::Statement;
using sqlite::ToSql;

std::string PackMerges(const std::vector<OptimizationRecord::Merge>& merges) {
  std::string out;
  for (const auto& m : merges) {
    absl::StrAppend(&out, absl::StrJoin(m.trajectories_a, "\x1f"), "\t", absl::StrJoin(m.trajectories_b, "\x1f"),
                    "\t", m.edges, "\t", m.consistent, "\t", m.merged ? 1 : 0, "\t", m.reason, "\n");
  }
  return out;
}

std::vector<OptimizationRecord::Merge> UnpackMerges(const std::string& text) {
  std::vector<OptimizationRecord::Merge> merges;
  for (absl::string_view line : absl::StrSplit(text, '\n', absl::SkipEmpty())) {
    const std::vector<std::string> f = absl::StrSplit(line, '\t');
    if (f.size() != 6) continue;
    OptimizationRecord::Merge m;
    m.trajectories_a = absl::StrSplit(f[0], '\x1f', absl::SkipEmpty());
    m.trajectories_b = absl::StrSplit(f[1], '\x1f', absl::SkipEmpty());
    m.edges = std::strtoull(f[2].c_str(), nullptr, 10);
    m.consistent = std::strtoull(f[3].c_str(), nullptr, 10);
    m.merged = f[4] == "1";
    m.reason = f[5];
    merges.push_back(std::move(m));
  }
  return merges;
}

}  // namespace

absl::StatusOr<std::unique_ptr<SqliteStore>> SqliteStore::Open(const std::string& data_dir) {
  auto db = sqlite::Database::Open(data_dir, "tether.db", kSchema);
  if (!db.ok()) return db.status();
  return std::unique_ptr<SqliteStore>(new SqliteStore(std::move(*db)));
}

SqliteStore::~SqliteStore() = default;

absl::StatusOr<std::vector<MapRecord>> SqliteStore::LoadAll() {
  std::lock_guard<std::mutex> lock(mutex_);
  std::vector<MapRecord> maps;
  std::map<std::string, size_t> index;
  {
    Statement q(*db_,
                "SELECT name, revision, opt_revision, opt_initial_chi2, opt_final_chi2, "
                "opt_iterations, opt_seconds, opt_termination, opt_converged, opt_nodes, "
                "opt_edges, opt_components, opt_initialization FROM maps ORDER BY name");
    if (!q.ok()) return db_->PrepareError();
    while (q.Step()) {
      MapRecord m;
      m.name = q.Text(0);
      m.revision = FromSql(q.Int(1));
      OptimizationRecord& o = m.last_optimization;
      o.revision = FromSql(q.Int(2));
      o.initial_chi2 = q.Real(3);
      o.final_chi2 = q.Real(4);
      o.iterations = static_cast<int>(q.Int(5));
      o.seconds = q.Real(6);
      o.termination = q.Text(7);
      o.converged = q.Int(8) != 0;
      o.nodes = FromSql(q.Int(9));
      o.edges = FromSql(q.Int(10));
      o.components = static_cast<int>(q.Int(11));
      o.initialization = static_cast<int>(q.Int(12));
      index[m.name] = maps.size();
      maps.push_back(std::move(m));
    }
  }
  {
    Statement q(*db_, "SELECT map, name, planar FROM trajectories");
    if (!q.ok()) return db_->PrepareError();
    while (q.Step()) maps[index.at(q.Text(0))].trajectories[q.Text(1)] = q.Int(2) != 0;
  }
  {
    Statement q2(*db_,
                 "SELECT map, id, trajectory, stamp_ns, x, y, z, qx, qy, qz, qw FROM nodes "
                 "ORDER BY map, id");
    if (!q2.ok()) return db_->PrepareError();
    while (q2.Step()) {
      MapRecord& m = maps[index.at(q2.Text(0))];
      graph::Node n;
      n.id = FromSql(q2.Int(1));
      n.trajectory = q2.Text(2);
      n.stamp_ns = q2.Int(3);
      n.T_map_node = q2.PoseAt(4);
      n.planar = m.trajectories.count(n.trajectory) ? m.trajectories.at(n.trajectory) : false;
      m.graph.AddNode(std::move(n));
    }
  }
  {
    Statement q(*db_,
                "SELECT map, id, from_id, to_id, kind, planar, x, y, z, qx, qy, qz, qw, "
                "information FROM edges ORDER BY map, id");
    if (!q.ok()) return db_->PrepareError();
    while (q.Step()) {
      MapRecord& m = maps[index.at(q.Text(0))];
      auto e = ReadEdgeRow(q, 1);
      if (!e.ok()) {
        return absl::DataLossError(absl::StrCat("map ", m.name, ": ", e.status().message()));
      }
      m.graph.edges.push_back(std::move(*e));
    }
  }
  {
    Statement q(*db_, "SELECT map, held, merges FROM merge_results");
    if (!q.ok()) return db_->PrepareError();
    while (q.Step()) {
      OptimizationRecord& o = maps[index.at(q.Text(0))].last_optimization;
      o.held_edge_ids.resize(q.BlobBytes(1) / sizeof(uint64_t));
      if (!o.held_edge_ids.empty()) {
        std::memcpy(o.held_edge_ids.data(), q.Blob(1), o.held_edge_ids.size() * sizeof(uint64_t));
      }
      o.merges = UnpackMerges(q.Text(2));
    }
  }
  {
    Statement q(*db_, "SELECT map, robust, inlier_chi2, rejected FROM robust_results");
    if (!q.ok()) return db_->PrepareError();
    while (q.Step()) {
      OptimizationRecord& o = maps[index.at(q.Text(0))].last_optimization;
      o.robust = static_cast<int>(q.Int(1));
      o.inlier_chi2 = q.Real(2);
      o.rejected_edge_ids.resize(q.BlobBytes(3) / sizeof(uint64_t));
      if (!o.rejected_edge_ids.empty()) {
        std::memcpy(o.rejected_edge_ids.data(), q.Blob(3),
                    o.rejected_edge_ids.size() * sizeof(uint64_t));
      }
    }
  }
  {
    Statement q(*db_, "SELECT map, id, x, y, z, qx, qy, qz, qw FROM optimized");
    if (!q.ok()) return db_->PrepareError();
    while (q.Step()) maps[index.at(q.Text(0))].optimized[FromSql(q.Int(1))] = q.PoseAt(2);
  }
  {
    Statement q(*db_, "SELECT map, enabled, robust, max_iterations, min_links FROM live_settings");
    if (!q.ok()) return db_->PrepareError();
    while (q.Step()) {
      LiveSettings& l = maps[index.at(q.Text(0))].live;
      l.enabled = q.Int(1) != 0;
      l.robust = static_cast<int>(q.Int(2));
      l.max_iterations = static_cast<int>(q.Int(3));
      l.min_inter_robot_links = static_cast<int>(q.Int(4));
    }
  }
  return maps;
}

namespace {

absl::Status WriteLiveSettings(sqlite::Database& db, const std::string& map, const LiveSettings& live) {
  Statement q(db,
              "INSERT OR REPLACE INTO live_settings(map, enabled, robust, max_iterations, min_links) "
              "VALUES(?, ?, ?, ?, ?)");
  if (!q.ok()) return db.PrepareError();
  return q.Bind(1, map)
      .Bind(2, int64_t{live.enabled})
      .Bind(3, int64_t{live.robust})
      .Bind(4, int64_t{live.max_iterations})
      .Bind(5, int64_t{live.min_inter_robot_links})
      .Run();
}

}  // namespace

absl::Status SqliteStore::CreateMap(const std::string& name, const LiveSettings& live) {
  std::lock_guard<std::mutex> lock(mutex_);
  return db_->InTransaction([&]() -> absl::Status {
    Statement q(*db_, "INSERT INTO maps(name, revision) VALUES(?, 1)");
    if (!q.ok()) return db_->PrepareError();
    if (auto s = q.Bind(1, name).Run(); !s.ok()) return s;
    return WriteLiveSettings(*db_, name, live);
  });
}

absl::Status SqliteStore::SaveLiveSettings(const std::string& map, const LiveSettings& live) {
  std::lock_guard<std::mutex> lock(mutex_);
  return WriteLiveSettings(*db_, map, live);
}

absl::Status SqliteStore::DeleteMap(const std::string& name) {
  std::lock_guard<std::mutex> lock(mutex_);
  return db_->InTransaction([&]() -> absl::Status {
    for (const char* sql :
         {"DELETE FROM maps WHERE name = ?", "DELETE FROM trajectories WHERE map = ?",
          "DELETE FROM nodes WHERE map = ?", "DELETE FROM edges WHERE map = ?",
          "DELETE FROM optimized WHERE map = ?", "DELETE FROM robust_results WHERE map = ?",
          "DELETE FROM merge_results WHERE map = ?", "DELETE FROM live_settings WHERE map = ?"}) {
      Statement q(*db_, sql);
      if (!q.ok()) return db_->PrepareError();
      if (auto s = q.Bind(1, name).Run(); !s.ok()) return s;
    }
    return absl::OkStatus();
  });
}

absl::Status SqliteStore::Apply(const std::string& map, const MapWrite& write) {
  std::lock_guard<std::mutex> lock(mutex_);
  return db_->InTransaction([&]() -> absl::Status {
    if (!write.new_trajectories.empty()) {
      Statement q(*db_, "INSERT INTO trajectories(map, name, planar) VALUES(?, ?, ?)");
      if (!q.ok()) return db_->PrepareError();
      for (const auto& [name, planar] : write.new_trajectories) {
        if (auto s = q.Bind(1, map).Bind(2, name).Bind(3, int64_t{planar}).Run(); !s.ok()) {
          return s;
        }
      }
    }
    if (!write.new_nodes.empty()) {
      Statement q(*db_,
                  "INSERT INTO nodes(map, id, trajectory, stamp_ns, x, y, z, qx, qy, qz, qw) "
                  "VALUES(?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)");
      if (!q.ok()) return db_->PrepareError();
      for (const graph::Node& n : write.new_nodes) {
        q.Bind(1, map).Bind(2, ToSql(n.id)).Bind(3, n.trajectory).Bind(4, n.stamp_ns);
        if (auto s = q.BindPose(5, n.T_map_node).Run(); !s.ok()) return s;
      }
    }
    if (!write.new_edges.empty()) {
      Statement q(*db_,
                  "INSERT INTO edges(map, id, from_id, to_id, kind, planar, x, y, z, qx, qy, "
                  "qz, qw, information) VALUES(?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)");
      if (!q.ok()) return db_->PrepareError();
      for (const graph::Edge& e : write.new_edges) {
        q.Bind(1, map);
        BindEdgeRow(q, 2, e);
        if (auto s = q.Run(); !s.ok()) return s;
      }
    }
    if (!write.removed_edge_ids.empty()) {
      Statement q(*db_, "DELETE FROM edges WHERE map = ? AND id = ?");
      if (!q.ok()) return db_->PrepareError();
      for (uint64_t id : write.removed_edge_ids) {
        if (auto s = q.Bind(1, map).Bind(2, ToSql(id)).Run(); !s.ok()) return s;
      }
    }
    Statement q(*db_, "UPDATE maps SET revision = ? WHERE name = ?");
    if (!q.ok()) return db_->PrepareError();
    return q.Bind(1, ToSql(write.new_revision)).Bind(2, map).Run();
  });
}

absl::Status SqliteStore::SaveOptimization(const std::string& map,
                                           const OptimizationRecord& o,
                                           const std::vector<std::pair<uint64_t, Pose3>>& poses) {
  std::lock_guard<std::mutex> lock(mutex_);
  return db_->InTransaction([&]() -> absl::Status {
    {
      Statement q(*db_, "DELETE FROM optimized WHERE map = ?");
      if (!q.ok()) return db_->PrepareError();
      if (auto s = q.Bind(1, map).Run(); !s.ok()) return s;
    }
    {
      Statement q(*db_,
                  "INSERT INTO optimized(map, id, x, y, z, qx, qy, qz, qw) "
                  "VALUES(?, ?, ?, ?, ?, ?, ?, ?, ?)");
      if (!q.ok()) return db_->PrepareError();
      for (const auto& [id, pose] : poses) {
        q.Bind(1, map).Bind(2, ToSql(id));
        if (auto s = q.BindPose(3, pose).Run(); !s.ok()) return s;
      }
    }
    {
      Statement q(*db_,
                  "INSERT OR REPLACE INTO robust_results(map, robust, inlier_chi2, rejected) "
                  "VALUES(?, ?, ?, ?)");
      if (!q.ok()) return db_->PrepareError();
      q.Bind(1, map).Bind(2, int64_t{o.robust}).Bind(3, o.inlier_chi2);
      q.BindBlob(4, o.rejected_edge_ids.data(), o.rejected_edge_ids.size() * sizeof(uint64_t));
      if (auto s = q.Run(); !s.ok()) return s;
    }
    {
      Statement q(*db_, "INSERT OR REPLACE INTO merge_results(map, held, merges) VALUES(?, ?, ?)");
      if (!q.ok()) return db_->PrepareError();
      q.Bind(1, map).BindBlob(2, o.held_edge_ids.data(), o.held_edge_ids.size() * sizeof(uint64_t));
      q.Bind(3, PackMerges(o.merges));
      if (auto s = q.Run(); !s.ok()) return s;
    }
    Statement q(*db_,
                "UPDATE maps SET opt_revision = ?, opt_initial_chi2 = ?, opt_final_chi2 = ?, "
                "opt_iterations = ?, opt_seconds = ?, opt_termination = ?, opt_converged = ?, "
                "opt_nodes = ?, opt_edges = ?, opt_components = ?, opt_initialization = ? "
                "WHERE name = ?");
    if (!q.ok()) return db_->PrepareError();
    q.Bind(1, ToSql(o.revision)).Bind(2, o.initial_chi2).Bind(3, o.final_chi2);
    q.Bind(4, int64_t{o.iterations}).Bind(5, o.seconds).Bind(6, o.termination);
    q.Bind(7, int64_t{o.converged}).Bind(8, ToSql(o.nodes)).Bind(9, ToSql(o.edges));
    q.Bind(10, int64_t{o.components}).Bind(11, int64_t{o.initialization}).Bind(12, map);
    return q.Run();
  });
}

}  // namespace tether::store
