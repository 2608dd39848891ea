#include "common/store/sqlite_db.h"

#include <sqlite3.h>
#include <fcntl.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>
#include <filesystem>

#include "absl/strings/str_cat.h"

namespace tether::sqlite {

int64_t ToSql(uint64_t v) {
  int64_t out;
  std::memcpy(&out, &v, sizeof out);
  return out;
}

uint64_t FromSql(int64_t v) {
  uint64_t out;
  std::memcpy(&out, &v, sizeof out);
  return out;
}

namespace {

// 0 when the folder of `db`'s file takes a new file durably, else the errno why not.
int ProbeWritable(sqlite3* db) {
  const char* file = db ? sqlite3_db_filename(db, "main") : nullptr;
  if (!file || !*file) return 0;
  const std::string probe = (std::filesystem::path(file).parent_path() / ".write-probe").string();
  const int fd = ::open(probe.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0600);
  if (fd < 0) return errno;
  const int written = (::write(fd, "x", 1) == 1 && ::fsync(fd) == 0) ? 0 : errno;
  ::close(fd);
  ::unlink(probe.c_str());
  return written;
}

}  // namespace

absl::Status ErrorStatus(sqlite3* db, int rc, const std::string& message) {
  // What the caller can do about it decides the code: a full disk is RESOURCE_EXHAUSTED and a
  // disk that turned read-only or fails I/O is UNAVAILABLE (both pass once an operator acts,
  // and the write retried by id then succeeds); anything else is a bug: INTERNAL.
  const int primary = rc & 0xff;
  const bool io_error = primary == SQLITE_IOERR || primary == SQLITE_CANTOPEN;
  int cause = db ? sqlite3_system_errno(db) : 0;
  // SQLite does not always keep the errno of a failed write (seen: none, after ext4 turned
  // read-only on an error, a mount that may even still say "rw"), so after an I/O error the
  // database's folder is asked directly.
  if (io_error && (cause == 0 || cause == EIO)) cause = ProbeWritable(db);
  if (primary == SQLITE_FULL || cause == ENOSPC || cause == EDQUOT) {
    return absl::ResourceExhaustedError(absl::StrCat("the data dir is full: ", message));
  }
  if (primary == SQLITE_READONLY || cause == EROFS) {
    return absl::UnavailableError(absl::StrCat("the data dir is read-only: ", message));
  }
  if (io_error) {
    return absl::UnavailableError(absl::StrCat(
        "the data dir failed I/O", cause ? absl::StrCat(" (", std::strerror(cause), ")") : "", ": ", message));
  }
  if (primary == SQLITE_BUSY || primary == SQLITE_LOCKED) {
    return absl::UnavailableError(absl::StrCat("the store is busy: ", message));
  }
  return absl::InternalError(absl::StrCat("sqlite: ", message));
}

absl::StatusOr<std::unique_ptr<Database>> Database::Open(const std::string& data_dir,
                                                         const std::string& file,
                                                         const char* schema) {
  std::error_code ec;
  std::filesystem::create_directories(data_dir, ec);
  if (ec) {
    return absl::FailedPreconditionError(
        absl::StrCat("cannot create data dir ", data_dir, ": ", ec.message()));
  }
  const std::string path = (std::filesystem::path(data_dir) / file).string();
  sqlite3* db = nullptr;
  if (sqlite3_open_v2(path.c_str(), &db,
                      SQLITE_OPEN_READWRITE | SQLITE_OPEN_CREATE | SQLITE_OPEN_FULLMUTEX,
                      nullptr) != SQLITE_OK) {
    std::string why = db ? sqlite3_errmsg(db) : "out of memory";
    sqlite3_close(db);
    return absl::FailedPreconditionError(absl::StrCat("cannot open ", path, ": ", why));
  }
  std::unique_ptr<Database> database(new Database(db));
  sqlite3_busy_timeout(db, 5000);
  for (const char* pragma : {"PRAGMA journal_mode=WAL;", "PRAGMA synchronous=FULL;",
                             "PRAGMA foreign_keys=OFF;"}) {
    if (auto s = database->Exec(pragma); !s.ok()) return s;
  }
  if (auto s = database->Exec(schema); !s.ok()) return s;
  return database;
}

Database::~Database() { sqlite3_close(db_); }

absl::Status Database::Exec(const char* sql) {
  char* error = nullptr;
  if (sqlite3_exec(db_, sql, nullptr, nullptr, &error) != SQLITE_OK) {
    std::string why = error ? error : "unknown error";
    sqlite3_free(error);
    return ErrorStatus(db_, sqlite3_extended_errcode(db_), why);
  }
  return absl::OkStatus();
}

absl::Status Database::InTransaction(const std::function<absl::Status()>& body) {
  if (auto s = Exec("BEGIN IMMEDIATE;"); !s.ok()) return s;
  absl::Status s = body();
  if (!s.ok()) {
    Exec("ROLLBACK;").IgnoreError();
    return s;
  }
  return Exec("COMMIT;");
}

absl::Status Database::PrepareError() const {
  return ErrorStatus(db_, sqlite3_extended_errcode(db_), absl::StrCat("prepare: ", sqlite3_errmsg(db_)));
}

Statement::Statement(const Database& db, const char* sql) : db_(db.handle()) {
  ok_ = sqlite3_prepare_v2(db_, sql, -1, &stmt_, nullptr) == SQLITE_OK;
}

Statement::~Statement() { sqlite3_finalize(stmt_); }

Statement& Statement::Bind(int i, const std::string& v) {
  sqlite3_bind_text(stmt_, i, v.data(), static_cast<int>(v.size()), SQLITE_TRANSIENT);
  return *this;
}

Statement& Statement::Bind(int i, int64_t v) {
  sqlite3_bind_int64(stmt_, i, v);
  return *this;
}

Statement& Statement::Bind(int i, double v) {
  sqlite3_bind_double(stmt_, i, v);
  return *this;
}

Statement& Statement::BindNull(int i) {
  sqlite3_bind_null(stmt_, i);
  return *this;
}

Statement& Statement::BindBlob(int i, const void* data, size_t bytes) {
  // A null pointer would bind SQL NULL; an empty blob is what an empty vector means.
  if (bytes == 0) {
    sqlite3_bind_zeroblob(stmt_, i, 0);
    return *this;
  }
  sqlite3_bind_blob64(stmt_, i, data, bytes, SQLITE_TRANSIENT);
  return *this;
}

Statement& Statement::BindPose(int first, const Pose3& p) {
  Bind(first, p.translation.x()).Bind(first + 1, p.translation.y());
  Bind(first + 2, p.translation.z()).Bind(first + 3, p.rotation.x());
  Bind(first + 4, p.rotation.y()).Bind(first + 5, p.rotation.z());
  return Bind(first + 6, p.rotation.w());
}

absl::Status Statement::Run() {
  const int rc = sqlite3_step(stmt_);
  // The error's message and errno before the reset that makes the statement reusable.
  absl::Status status = rc == SQLITE_DONE ? absl::OkStatus() : ErrorStatus(db_, sqlite3_extended_errcode(db_), sqlite3_errmsg(db_));
  Reset();
  return status;
}

bool Statement::Step() { return sqlite3_step(stmt_) == SQLITE_ROW; }

void Statement::Reset() {
  sqlite3_reset(stmt_);
  sqlite3_clear_bindings(stmt_);
}

int64_t Statement::Int(int col) const { return sqlite3_column_int64(stmt_, col); }
double Statement::Real(int col) const { return sqlite3_column_double(stmt_, col); }
bool Statement::IsNull(int col) const { return sqlite3_column_type(stmt_, col) == SQLITE_NULL; }

std::string Statement::Text(int col) const {
  const auto* p = sqlite3_column_text(stmt_, col);
  return p ? std::string(reinterpret_cast<const char*>(p), sqlite3_column_bytes(stmt_, col))
           : std::string();
}

Pose3 Statement::PoseAt(int first) const {
  Pose3 p;
  p.translation = Eigen::Vector3d(Real(first), Real(first + 1), Real(first + 2));
  p.rotation =
      Eigen::Quaterniond(Real(first + 6), Real(first + 3), Real(first + 4), Real(first + 5));
  return p;
}

const void* Statement::Blob(int col) const { return sqlite3_column_blob(stmt_, col); }
size_t Statement::BlobBytes(int col) const {
  return static_cast<size_t>(sqlite3_column_bytes(stmt_, col));
}

}  // namespace tether::sqlite
