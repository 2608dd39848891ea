#pragma once
// The messages of a recorded bag, whichever tool wrote it:
//  - ROS 1 bags (.bag, any chunk compression), read with ROS 1's rosbag_storage library;
//  - ROS 2 bags: a rosbag2 folder (metadata.yaml) of sqlite3 (.db3) or MCAP (.mcap) files, or
//    one such file; MCAP chunks uncompressed, zstd or lz4, messages in CDR (cdr.h).
// A bag is listed once (topics, types, how many messages its own index counts); messages are
// then read one at a time where they lie, so a large bag is never held in memory.

#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "absl/status/statusor.h"
#include "common/io/ros_messages.h"

namespace tether::io {

struct BagTopic {
  std::string name;
  std::string type;    // as the bag stores it ("sensor_msgs/msg/LaserScan" in ROS 2 bags)
  uint64_t count = 0;  // messages, as the bag's own index counts them
};

// Where one message lies, to read it again: which file of the bag, and a place in that file
// (the reader's own: a ROS 1 index entry, a sqlite3 row, an MCAP chunk and an offset in it).
struct BagMessageRef {
  int64_t log_ns = 0;  // when the recorder received it
  uint32_t file = 0;
  uint64_t place = 0;
  uint64_t offset = 0;
};

class BagReader {
 public:
  // A ROS 1 .bag, a ROS 2 .db3 or .mcap file, or a folder with metadata.yaml or such files.
  static absl::StatusOr<std::unique_ptr<BagReader>> Open(const std::string& path);
  // Whether `path` is a bag by its name or contents (no parsing beyond that).
  static bool LooksLikeBag(const std::string& path);
  virtual ~BagReader() = default;

  virtual const char* format_name() const = 0;  // "ROS 1 bag", "ROS 2 bag (sqlite3)", "MCAP"
  const std::vector<BagTopic>& topics() const { return topics_; }
  const BagTopic* FindTopic(const std::string& name) const;
  // "/scan (sensor_msgs/LaserScan, 4934), /odom (...)": for errors and listings.
  std::string DescribeTopics() const;

  // Every message of `topic` in the bag's order (by log time, ties in file order).
  virtual absl::StatusOr<std::vector<BagMessageRef>> List(const std::string& topic) const = 0;
  // The message at `ref`, decoded; Unimplemented for types other than ros_messages.h's four.
  virtual absl::StatusOr<ros::Message> Read(const BagTopic& topic, const BagMessageRef& ref) const = 0;

 protected:
  std::vector<BagTopic> topics_;
};

// The per-format readers behind BagReader::Open.
absl::StatusOr<std::unique_ptr<BagReader>> OpenRos1Bag(const std::string& path);
absl::StatusOr<std::unique_ptr<BagReader>> OpenRosbag2Sqlite(const std::string& path);
absl::StatusOr<std::unique_ptr<BagReader>> OpenMcap(const std::string& path);

}  // namespace tether::io
