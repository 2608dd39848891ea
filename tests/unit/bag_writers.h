#pragma once
// Bags the tests write themselves, the way ROS 2's tools lay them out: CDR messages
// (little-endian XCDR1), rosbag2 sqlite3 files and MCAP files with chunks in each compression.
// Written from the formats' specifications, independently of the readers under test.

#include <cstdint>
#include <cstring>
#include <fstream>
#include <map>
#include <string>
#include <vector>

#include <lz4frame.h>
#include <sqlite3.h>
#include <zstd.h>

#include "common/io/ros_messages.h"

namespace tether::testing {

class CdrWriter {
 public:
  CdrWriter() : bytes_{0x00, 0x01, 0x00, 0x00} {}
  template <typename T>
  void Put(T value) {
    while ((bytes_.size() - 4) % sizeof(T) != 0) bytes_.push_back(0);
    const auto* p = reinterpret_cast<const uint8_t*>(&value);
    bytes_.insert(bytes_.end(), p, p + sizeof(T));
  }
  void String(const std::string& s) {
    Put<uint32_t>(static_cast<uint32_t>(s.size() + 1));
    bytes_.insert(bytes_.end(), s.begin(), s.end());
    bytes_.push_back(0);
  }
  void Header(int64_t stamp_ns, const std::string& frame) {
    Put<int32_t>(static_cast<int32_t>(stamp_ns / 1'000'000'000));
    Put<uint32_t>(static_cast<uint32_t>(stamp_ns % 1'000'000'000));
    String(frame);
  }
  void Pose(const Pose3& p) {
    for (int i = 0; i < 3; ++i) Put<double>(p.translation[i]);
    Put<double>(p.rotation.x());
    Put<double>(p.rotation.y());
    Put<double>(p.rotation.z());
    Put<double>(p.rotation.w());
  }
  const std::vector<uint8_t>& bytes() const { return bytes_; }

 private:
  std::vector<uint8_t> bytes_;
};

inline std::vector<uint8_t> CdrLaserScan(const io::ros::LaserScan& s) {
  CdrWriter w;
  w.Header(s.header.stamp_ns, s.header.frame_id);
  for (float f : {s.angle_min, s.angle_max, s.angle_increment, s.time_increment, s.scan_time, s.range_min, s.range_max}) {
    w.Put<float>(f);
  }
  w.Put<uint32_t>(static_cast<uint32_t>(s.ranges.size()));
  for (float r : s.ranges) w.Put<float>(r);
  w.Put<uint32_t>(0);  // no intensities
  return w.bytes();
}

inline std::vector<uint8_t> CdrOdometry(const io::ros::Odometry& o) {
  CdrWriter w;
  w.Header(o.header.stamp_ns, o.header.frame_id);
  w.String(o.child_frame_id);
  w.Pose(o.pose);
  for (int i = 0; i < 36 + 6 + 36; ++i) w.Put<double>(0.0);
  return w.bytes();
}

inline std::vector<uint8_t> CdrTf(const std::vector<io::ros::Transform>& transforms) {
  CdrWriter w;
  w.Put<uint32_t>(static_cast<uint32_t>(transforms.size()));
  for (const io::ros::Transform& t : transforms) {
    w.Header(t.header.stamp_ns, t.header.frame_id);
    w.String(t.child_frame_id);
    w.Pose(t.transform);
  }
  return w.bytes();
}

inline std::vector<uint8_t> CdrPointCloud(const io::ros::Header& header, const std::vector<Eigen::Vector3f>& points) {
  CdrWriter w;
  w.Header(header.stamp_ns, header.frame_id);
  w.Put<uint32_t>(1);
  w.Put<uint32_t>(static_cast<uint32_t>(points.size()));
  // x, y, z FLOAT32 and an intensity field the reader must skip.
  const char* names[] = {"x", "y", "z", "intensity"};
  w.Put<uint32_t>(4);
  for (uint32_t i = 0; i < 4; ++i) {
    w.String(names[i]);
    w.Put<uint32_t>(4 * i);
    w.Put<uint8_t>(7);
    w.Put<uint32_t>(1);
  }
  w.Put<uint8_t>(0);    // little-endian
  w.Put<uint32_t>(16);  // point_step
  w.Put<uint32_t>(static_cast<uint32_t>(16 * points.size()));
  w.Put<uint32_t>(static_cast<uint32_t>(16 * points.size()));
  for (const Eigen::Vector3f& p : points) {
    for (int i = 0; i < 3; ++i) {
      const auto* b = reinterpret_cast<const uint8_t*>(&p[i]);
      for (int k = 0; k < 4; ++k) w.Put<uint8_t>(b[k]);
    }
    for (int k = 0; k < 4; ++k) w.Put<uint8_t>(0);
  }
  w.Put<uint8_t>(1);  // is_dense
  return w.bytes();
}

// A PointCloud2 of x, y, z FLOAT32 and a per-point time field `time_name` of `datatype` (6
// UINT32, 7 FLOAT32, 8 FLOAT64) holding `times` as that type.
inline std::vector<uint8_t> CdrTimedPointCloud(const io::ros::Header& header, const std::vector<Eigen::Vector3f>& points,
                                               const std::string& time_name, uint8_t datatype,
                                               const std::vector<double>& times) {
  const uint32_t time_size = datatype == 8 ? 8 : 4;
  const uint32_t step = 12 + time_size;
  CdrWriter w;
  w.Header(header.stamp_ns, header.frame_id);
  w.Put<uint32_t>(1);
  w.Put<uint32_t>(static_cast<uint32_t>(points.size()));
  w.Put<uint32_t>(4);
  const std::string names[] = {"x", "y", "z", time_name};
  for (uint32_t i = 0; i < 4; ++i) {
    w.String(names[i]);
    w.Put<uint32_t>(4 * i);
    w.Put<uint8_t>(i < 3 ? 7 : datatype);
    w.Put<uint32_t>(1);
  }
  w.Put<uint8_t>(0);
  w.Put<uint32_t>(step);
  w.Put<uint32_t>(static_cast<uint32_t>(step * points.size()));
  w.Put<uint32_t>(static_cast<uint32_t>(step * points.size()));
  for (size_t k = 0; k < points.size(); ++k) {
    uint8_t record[20] = {};
    std::memcpy(record, points[k].data(), 12);
    if (datatype == 6) {
      const uint32_t v = static_cast<uint32_t>(times[k]);
      std::memcpy(record + 12, &v, 4);
    } else if (datatype == 7) {
      const float v = static_cast<float>(times[k]);
      std::memcpy(record + 12, &v, 4);
    } else {
      std::memcpy(record + 12, &times[k], 8);
    }
    for (uint32_t b = 0; b < step; ++b) w.Put<uint8_t>(record[b]);
  }
  w.Put<uint8_t>(1);
  return w.bytes();
}

struct WrittenMessage {
  std::string topic;
  std::string type;  // ROS 2 name, "sensor_msgs/msg/LaserScan"
  int64_t log_ns = 0;
  std::vector<uint8_t> data;
};

// A rosbag2 folder with one sqlite3 file and its metadata.yaml.
inline void WriteRosbag2Sqlite(const std::string& folder, const std::vector<WrittenMessage>& messages) {
  std::filesystem::create_directories(folder);
  sqlite3* db = nullptr;
  sqlite3_open((folder + "/bag_0.db3").c_str(), &db);
  sqlite3_exec(db,
               "CREATE TABLE topics(id INTEGER PRIMARY KEY, name TEXT NOT NULL, type TEXT NOT NULL, "
               "serialization_format TEXT NOT NULL, offered_qos_profiles TEXT NOT NULL);"
               "CREATE TABLE messages(id INTEGER PRIMARY KEY, topic_id INTEGER NOT NULL, "
               "timestamp INTEGER NOT NULL, data BLOB NOT NULL);",
               nullptr, nullptr, nullptr);
  std::map<std::string, int> ids;
  for (const WrittenMessage& m : messages) {
    if (ids.count(m.topic)) continue;
    const int id = static_cast<int>(ids.size()) + 1;
    ids[m.topic] = id;
    sqlite3_stmt* s = nullptr;
    sqlite3_prepare_v2(db, "INSERT INTO topics VALUES(?, ?, ?, 'cdr', '')", -1, &s, nullptr);
    sqlite3_bind_int(s, 1, id);
    sqlite3_bind_text(s, 2, m.topic.c_str(), -1, SQLITE_TRANSIENT);
    sqlite3_bind_text(s, 3, m.type.c_str(), -1, SQLITE_TRANSIENT);
    sqlite3_step(s);
    sqlite3_finalize(s);
  }
  for (const WrittenMessage& m : messages) {
    sqlite3_stmt* s = nullptr;
    sqlite3_prepare_v2(db, "INSERT INTO messages(topic_id, timestamp, data) VALUES(?, ?, ?)", -1, &s, nullptr);
    sqlite3_bind_int(s, 1, ids[m.topic]);
    sqlite3_bind_int64(s, 2, m.log_ns);
    sqlite3_bind_blob(s, 3, m.data.data(), static_cast<int>(m.data.size()), SQLITE_TRANSIENT);
    sqlite3_step(s);
    sqlite3_finalize(s);
  }
  sqlite3_close(db);
  std::ofstream(folder + "/metadata.yaml") << "rosbag2_bagfile_information:\n  version: 5\n  storage_identifier: sqlite3\n"
                                              "  relative_file_paths:\n    - bag_0.db3\n";
}

// An MCAP file: every `per_chunk` messages in a chunk compressed with `compression` ("", "zstd"
// or "lz4"), then a summary with the schemas, channels and statistics.
class McapWriter {
 public:
  static void Write(const std::string& path, const std::vector<WrittenMessage>& messages, const std::string& compression,
                    size_t per_chunk) {
    McapWriter w;
    std::vector<uint8_t>& out = w.file_;
    out.assign({0x89, 'M', 'C', 'A', 'P', '0', '\r', '\n'});
    {
      Body header;
      header.String("ros2");
      header.String("tether-test");
      Record(out, 0x01, header.bytes);
    }
    std::map<std::string, uint16_t> channels;
    std::map<uint16_t, uint64_t> counts;
    std::vector<uint8_t> definitions;  // schema and channel records, once each
    for (const WrittenMessage& m : messages) {
      if (channels.count(m.topic)) continue;
      const auto id = static_cast<uint16_t>(channels.size() + 1);
      channels[m.topic] = id;
      Body schema;
      schema.Put<uint16_t>(id);
      schema.String(m.type);
      schema.String("ros2msg");
      schema.String("");
      Record(definitions, 0x03, schema.bytes);
      Body channel;
      channel.Put<uint16_t>(id);
      channel.Put<uint16_t>(id);
      channel.String(m.topic);
      channel.String("cdr");
      channel.Put<uint32_t>(0);  // no metadata
      Record(definitions, 0x04, channel.bytes);
    }
    std::vector<uint8_t> records = definitions;
    size_t in_chunk = 0;
    auto flush = [&] {
      if (records.empty()) return;
      Body chunk;
      chunk.Put<uint64_t>(0);
      chunk.Put<uint64_t>(0);
      chunk.Put<uint64_t>(records.size());
      chunk.Put<uint32_t>(0);
      chunk.String(compression);
      const std::vector<uint8_t> packed = Compress(compression, records);
      chunk.Put<uint64_t>(packed.size());
      chunk.bytes.insert(chunk.bytes.end(), packed.begin(), packed.end());
      Record(out, 0x06, chunk.bytes);
      records.clear();
      in_chunk = 0;
    };
    uint32_t sequence = 0;
    for (const WrittenMessage& m : messages) {
      Body message;
      message.Put<uint16_t>(channels[m.topic]);
      message.Put<uint32_t>(sequence++);
      message.Put<uint64_t>(static_cast<uint64_t>(m.log_ns));
      message.Put<uint64_t>(static_cast<uint64_t>(m.log_ns));
      message.bytes.insert(message.bytes.end(), m.data.begin(), m.data.end());
      Record(records, 0x05, message.bytes);
      ++counts[channels[m.topic]];
      if (++in_chunk == per_chunk) flush();
    }
    flush();
    Record(out, 0x0F, std::vector<uint8_t>(4, 0));  // data end
    out.insert(out.end(), definitions.begin(), definitions.end());
    Body statistics;
    statistics.Put<uint64_t>(messages.size());
    statistics.Put<uint16_t>(static_cast<uint16_t>(channels.size()));
    statistics.Put<uint32_t>(static_cast<uint32_t>(channels.size()));
    statistics.Put<uint32_t>(0);
    statistics.Put<uint32_t>(0);
    statistics.Put<uint32_t>(0);
    statistics.Put<uint64_t>(0);
    statistics.Put<uint64_t>(0);
    statistics.Put<uint32_t>(static_cast<uint32_t>(10 * counts.size()));
    for (const auto& [id, n] : counts) {
      statistics.Put<uint16_t>(id);
      statistics.Put<uint64_t>(n);
    }
    Record(out, 0x0B, statistics.bytes);
    Body footer;
    footer.Put<uint64_t>(0);
    footer.Put<uint64_t>(0);
    footer.Put<uint32_t>(0);
    Record(out, 0x02, footer.bytes);
    out.insert(out.end(), {0x89, 'M', 'C', 'A', 'P', '0', '\r', '\n'});
    std::ofstream(path, std::ios::binary).write(reinterpret_cast<const char*>(out.data()),
                                                static_cast<std::streamsize>(out.size()));
  }

 private:
  struct Body {
    std::vector<uint8_t> bytes;
    template <typename T>
    void Put(T v) {
      const auto* p = reinterpret_cast<const uint8_t*>(&v);
      bytes.insert(bytes.end(), p, p + sizeof(T));
    }
    void String(const std::string& s) {
      Put<uint32_t>(static_cast<uint32_t>(s.size()));
      bytes.insert(bytes.end(), s.begin(), s.end());
    }
  };
  static void Record(std::vector<uint8_t>& out, uint8_t opcode, const std::vector<uint8_t>& body) {
    out.push_back(opcode);
    const uint64_t n = body.size();
    const auto* p = reinterpret_cast<const uint8_t*>(&n);
    out.insert(out.end(), p, p + 8);
    out.insert(out.end(), body.begin(), body.end());
  }
  static std::vector<uint8_t> Compress(const std::string& compression, const std::vector<uint8_t>& in) {
    if (compression == "zstd") {
      std::vector<uint8_t> out(ZSTD_compressBound(in.size()));
      out.resize(ZSTD_compress(out.data(), out.size(), in.data(), in.size(), 3));
      return out;
    }
    if (compression == "lz4") {
      std::vector<uint8_t> out(LZ4F_compressFrameBound(in.size(), nullptr));
      out.resize(LZ4F_compressFrame(out.data(), out.size(), in.data(), in.size(), nullptr));
      return out;
    }
    return in;
  }
  std::vector<uint8_t> file_;
};

}  // namespace tether::testing
