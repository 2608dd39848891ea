// rosbag2's sqlite3 storage: a table `topics` (id, name, type, serialization_format, ...) and a
// table `messages` (id, topic_id, timestamp in ns, data as CDR), as every ROS 2 release writes.

#include <map>
#include <mutex>

#include <sqlite3.h>

#include "absl/strings/str_cat.h"
#include "common/io/bag_reader.h"
#include "common/io/cdr.h"

namespace tether::io {
namespace {

class Statement {
 public:
  Statement(sqlite3* db, const char* sql) { ok_ = sqlite3_prepare_v2(db, sql, -1, &statement_, nullptr) == SQLITE_OK; }
  ~Statement() { sqlite3_finalize(statement_); }
  Statement(const Statement&) = delete;
  Statement& operator=(const Statement&) = delete;
  bool ok() const { return ok_; }
  sqlite3_stmt* get() { return statement_; }

 private:
  sqlite3_stmt* statement_ = nullptr;
  bool ok_ = false;
};

std::string Text(sqlite3_stmt* s, int column) {
  const unsigned char* text = sqlite3_column_text(s, column);
  return text == nullptr ? std::string() : std::string(reinterpret_cast<const char*>(text));
}

class SqliteBagReader final : public BagReader {
 public:
  static absl::StatusOr<std::unique_ptr<BagReader>> Open(const std::string& path) {
    std::unique_ptr<SqliteBagReader> reader(new SqliteBagReader());
    if (sqlite3_open_v2(path.c_str(), &reader->db_, SQLITE_OPEN_READONLY, nullptr) != SQLITE_OK) {
      return absl::InvalidArgumentError(absl::StrCat(path, ": cannot open as sqlite3"));
    }
    Statement topics(reader->db_, "SELECT id, name, type, serialization_format FROM topics ORDER BY name");
    if (!topics.ok()) return absl::InvalidArgumentError(absl::StrCat(path, ": no rosbag2 topics table"));
    while (sqlite3_step(topics.get()) == SQLITE_ROW) {
      const int64_t id = sqlite3_column_int64(topics.get(), 0);
      BagTopic t{Text(topics.get(), 1), Text(topics.get(), 2), 0};
      const std::string encoding = Text(topics.get(), 3);
      if (encoding != "cdr") t.type += " (" + encoding + ")";
      reader->topic_ids_[t.name] = id;
      reader->topics_.push_back(t);
    }
    Statement counts(reader->db_, "SELECT topic_id, COUNT(*) FROM messages GROUP BY topic_id");
    if (!counts.ok()) return absl::InvalidArgumentError(absl::StrCat(path, ": no rosbag2 messages table"));
    std::map<int64_t, uint64_t> by_id;
    while (sqlite3_step(counts.get()) == SQLITE_ROW) {
      by_id[sqlite3_column_int64(counts.get(), 0)] = static_cast<uint64_t>(sqlite3_column_int64(counts.get(), 1));
    }
    for (BagTopic& t : reader->topics_) t.count = by_id[reader->topic_ids_[t.name]];
    return reader;
  }
  ~SqliteBagReader() override { sqlite3_close(db_); }

  const char* format_name() const override { return "ROS 2 bag (sqlite3)"; }

  absl::StatusOr<std::vector<BagMessageRef>> List(const std::string& topic) const override {
    std::lock_guard<std::mutex> lock(mutex_);
    auto id = topic_ids_.find(topic);
    if (id == topic_ids_.end()) return std::vector<BagMessageRef>();
    Statement rows(db_, "SELECT id, timestamp FROM messages WHERE topic_id = ? ORDER BY timestamp, id");
    if (!rows.ok()) return absl::DataLossError(sqlite3_errmsg(db_));
    sqlite3_bind_int64(rows.get(), 1, id->second);
    std::vector<BagMessageRef> refs;
    int step;
    while ((step = sqlite3_step(rows.get())) == SQLITE_ROW) {
      BagMessageRef ref;
      ref.place = static_cast<uint64_t>(sqlite3_column_int64(rows.get(), 0));
      ref.log_ns = sqlite3_column_int64(rows.get(), 1);
      refs.push_back(ref);
    }
    if (step != SQLITE_DONE) return absl::DataLossError(absl::StrCat(topic, ": ", sqlite3_errmsg(db_)));
    return refs;
  }

  absl::StatusOr<ros::Message> Read(const BagTopic& topic, const BagMessageRef& ref) const override {
    std::lock_guard<std::mutex> lock(mutex_);
    Statement row(db_, "SELECT data FROM messages WHERE id = ?");
    if (!row.ok()) return absl::DataLossError(sqlite3_errmsg(db_));
    sqlite3_bind_int64(row.get(), 1, static_cast<int64_t>(ref.place));
    if (sqlite3_step(row.get()) != SQLITE_ROW) return absl::DataLossError(absl::StrCat(topic.name, ": message row ", ref.place, " is gone"));
    const auto* data = static_cast<const uint8_t*>(sqlite3_column_blob(row.get(), 0));
    const int size = sqlite3_column_bytes(row.get(), 0);
    return ros::DecodeCdr(topic.type, data, static_cast<size_t>(size));
  }

 private:
  SqliteBagReader() = default;
  sqlite3* db_ = nullptr;
  std::map<std::string, int64_t> topic_ids_;
  mutable std::mutex mutex_;
};

}  // namespace

absl::StatusOr<std::unique_ptr<BagReader>> OpenRosbag2Sqlite(const std::string& path) {
  return SqliteBagReader::Open(path);
}

}  // namespace tether::io
