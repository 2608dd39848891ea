#pragma once
// A thin RAII layer over SQLite shared by the services' stores: a database opened in WAL mode
// with synchronous=FULL (a committed transaction survives SIGKILL and power loss), prepared
// statements that finalise themselves, and transactions that roll back on error.

#include <cstdint>
#include <functional>
#include <memory>
#include <string>

#include "absl/status/statusor.h"
#include "common/geometry.h"

struct sqlite3;
struct sqlite3_stmt;

namespace tether::sqlite {

// uint64 ids are stored bit for bit in SQLite's signed 64-bit integers.
int64_t ToSql(uint64_t v);
uint64_t FromSql(int64_t v);

// The status for SQLite result `rc` on `db` (null before it opened): RESOURCE_EXHAUSTED when
// the disk is full, UNAVAILABLE when it is read-only, failing I/O or busy, INTERNAL otherwise.
absl::Status ErrorStatus(sqlite3* db, int rc, const std::string& message);

class Database {
 public:
  // Opens (creating DIR and the file if needed) DIR/FILE and applies `schema`.
  static absl::StatusOr<std::unique_ptr<Database>> Open(const std::string& data_dir,
                                                        const std::string& file,
                                                        const char* schema);
  ~Database();
  Database(const Database&) = delete;
  Database& operator=(const Database&) = delete;

  sqlite3* handle() const { return db_; }
  absl::Status Exec(const char* sql);
  // BEGIN IMMEDIATE; body; COMMIT, or ROLLBACK when body fails.
  absl::Status InTransaction(const std::function<absl::Status()>& body);
  absl::Status PrepareError() const;

 private:
  explicit Database(sqlite3* db) : db_(db) {}
  sqlite3* db_;
};

// A prepared statement; Bind* return *this so that bindings chain.
class Statement {
 public:
  Statement(const Database& db, const char* sql);
  ~Statement();
  Statement(const Statement&) = delete;
  Statement& operator=(const Statement&) = delete;

  bool ok() const { return ok_; }
  Statement& Bind(int i, const std::string& v);
  Statement& Bind(int i, int64_t v);
  Statement& Bind(int i, double v);
  Statement& BindNull(int i);
  Statement& BindBlob(int i, const void* data, size_t bytes);
  // Seven columns from `first`: x y z qx qy qz qw.
  Statement& BindPose(int first, const Pose3& p);
  // Runs a statement that returns no rows, then resets it for reuse.
  absl::Status Run();
  // Steps to the next row; false at the end (or on error).
  bool Step();
  void Reset();

  int64_t Int(int col) const;
  double Real(int col) const;
  bool IsNull(int col) const;
  std::string Text(int col) const;
  Pose3 PoseAt(int first) const;
  const void* Blob(int col) const;
  size_t BlobBytes(int col) const;

 private:
  sqlite3* db_;
  sqlite3_stmt* stmt_ = nullptr;
  bool ok_ = false;
};

}  // namespace tether::sqlite
