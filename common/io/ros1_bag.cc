// ROS 1 bags through ROS 1's own rosbag_storage library and message types: chunks in any
// compression it knows (none, bz2, lz4), connections and the index as the recorder wrote them.

#include <map>
#include <mutex>

#include <nav_msgs/Odometry.h>
#include <rosbag/bag.h>
#include <rosbag/view.h>
#include <sensor_msgs/LaserScan.h>
#include <sensor_msgs/PointCloud2.h>
#include <tf2_msgs/TFMessage.h>

#include "absl/strings/str_cat.h"
#include "common/io/bag_reader.h"

namespace tether::io {
namespace {

int64_t StampNs(const ::ros::Time& t) { return static_cast<int64_t>(t.sec) * 1'000'000'000 + t.nsec; }

ros::Header HeaderOf(const std_msgs::Header& h) { return {StampNs(h.stamp), h.frame_id}; }

Pose3 PoseOf(const geometry_msgs::Point& p, const geometry_msgs::Quaternion& q) {
  Pose3 pose{Eigen::Quaterniond(q.w, q.x, q.y, q.z), Eigen::Vector3d(p.x, p.y, p.z)};
  if (pose.rotation.norm() > 0) pose.rotation.normalize();
  return pose;
}

Pose3 PoseOf(const geometry_msgs::Transform& t) {
  geometry_msgs::Point p;
  p.x = t.translation.x;
  p.y = t.translation.y;
  p.z = t.translation.z;
  return PoseOf(p, t.rotation);
}

class Ros1BagReader final : public BagReader {
 public:
  static absl::StatusOr<std::unique_ptr<BagReader>> Open(const std::string& path) {
    std::unique_ptr<Ros1BagReader> reader(new Ros1BagReader());
    try {
      reader->bag_.open(path, rosbag::bagmode::Read);
      rosbag::View all(reader->bag_);
      std::map<std::string, BagTopic> topics;
      for (const rosbag::ConnectionInfo* c : all.getConnections()) {
        BagTopic& t = topics[c->topic];
        t.name = c->topic;
        t.type = c->datatype;
      }
      for (auto& [name, topic] : topics) {
        rosbag::View one(reader->bag_, rosbag::TopicQuery(name));
        topic.count = one.size();
        reader->topics_.push_back(topic);
      }
    } catch (const std::exception& e) {
      return absl::InvalidArgumentError(absl::StrCat(path, ": not a readable ROS 1 bag (", e.what(), ")"));
    }
    return reader;
  }

  const char* format_name() const override { return "ROS 1 bag"; }

  absl::StatusOr<std::vector<BagMessageRef>> List(const std::string& topic) const override {
    std::lock_guard<std::mutex> lock(mutex_);
    std::vector<rosbag::MessageInstance>& messages = messages_[topic];
    messages.clear();
    std::vector<BagMessageRef> refs;
    try {
      rosbag::View view(bag_, rosbag::TopicQuery(topic));
      for (const rosbag::MessageInstance& m : view) {
        refs.push_back({StampNs(m.getTime()), 0, messages.size(), 0});
        messages.push_back(m);
      }
    } catch (const std::exception& e) {
      return absl::DataLossError(absl::StrCat(topic, ": ", e.what()));
    }
    return refs;
  }

  absl::StatusOr<ros::Message> Read(const BagTopic& topic, const BagMessageRef& ref) const override {
    std::lock_guard<std::mutex> lock(mutex_);
    auto it = messages_.find(topic.name);
    if (it == messages_.end() || ref.place >= it->second.size()) {
      return absl::InvalidArgumentError(absl::StrCat(topic.name, ": no such message (list the topic first)"));
    }
    const rosbag::MessageInstance& m = it->second[ref.place];
    try {
      return Decode(topic, m);
    } catch (const std::exception& e) {
      return absl::DataLossError(absl::StrCat(topic.name, ": message at ", m.getTime().toSec(), " s: ", e.what()));
    }
  }

 private:
  Ros1BagReader() = default;

  static absl::StatusOr<ros::Message> Decode(const BagTopic& topic, const rosbag::MessageInstance& m) {
    if (topic.type == ros::kLaserScanType) {
      auto s = m.instantiate<sensor_msgs::LaserScan>();
      if (!s) return absl::DataLossError(topic.name + ": not a sensor_msgs/LaserScan");
      ros::LaserScan out;
      out.header = HeaderOf(s->header);
      out.angle_min = s->angle_min;
      out.angle_max = s->angle_max;
      out.angle_increment = s->angle_increment;
      out.time_increment = s->time_increment;
      out.scan_time = s->scan_time;
      out.range_min = s->range_min;
      out.range_max = s->range_max;
      out.ranges = std::move(s->ranges);
      return out;
    }
    if (topic.type == ros::kPointCloud2Type) {
      auto c = m.instantiate<sensor_msgs::PointCloud2>();
      if (!c) return absl::DataLossError(topic.name + ": not a sensor_msgs/PointCloud2");
      ros::PointCloud2 out;
      out.header = HeaderOf(c->header);
      out.height = c->height;
      out.width = c->width;
      for (const sensor_msgs::PointField& f : c->fields) out.fields.push_back({f.name, f.offset, f.datatype, f.count});
      out.is_bigendian = c->is_bigendian != 0;
      out.point_step = c->point_step;
      out.row_step = c->row_step;
      out.data = std::move(c->data);
      return out;
    }
    if (topic.type == ros::kOdometryType) {
      auto o = m.instantiate<nav_msgs::Odometry>();
      if (!o) return absl::DataLossError(topic.name + ": not a nav_msgs/Odometry");
      ros::Odometry out;
      out.header = HeaderOf(o->header);
      out.child_frame_id = o->child_frame_id;
      out.pose = PoseOf(o->pose.pose.position, o->pose.pose.orientation);
      return out;
    }
    if (topic.type == ros::kTfMessageType) {
      auto t = m.instantiate<tf2_msgs::TFMessage>();
      if (!t) return absl::DataLossError(topic.name + ": not a tf2_msgs/TFMessage");
      ros::TfMessage out;
      for (const geometry_msgs::TransformStamped& x : t->transforms) {
        out.transforms.push_back({HeaderOf(x.header), x.child_frame_id, PoseOf(x.transform)});
      }
      return out;
    }
    return absl::UnimplementedError(absl::StrCat(topic.name, ": messages of type ", topic.type, " are not read"));
  }

  mutable std::mutex mutex_;  // rosbag reads move the bag's file position
  mutable rosbag::Bag bag_;
  mutable std::map<std::string, std::vector<rosbag::MessageInstance>> messages_;
};

}  // namespace

absl::StatusOr<std::unique_ptr<BagReader>> OpenRos1Bag(const std::string& path) { return Ros1BagReader::Open(path); }

}  // namespace tether::io
