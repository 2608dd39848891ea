#include "common/io/bag_source.h"

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <map>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "absl/strings/str_join.h"
#include "common/io/bag_reader.h"
#include "common/io/ros_messages.h"

namespace tether::io {
namespace {

// Odometry is read at a scan's stamp between its bracketing samples; a scan up to this long
// before the first or after the last sample takes that sample (odometry starts a few ms after
// the first scan in recorded logs), beyond it the scan has none.
constexpr int64_t kOdometryHoldNs = 100'000'000;
// A PointCloud2 whose first scan lies in its sensor's plane to this is a planar laser's.
constexpr float kPlanarZ_m = 1e-6f;

std::vector<const BagTopic*> TopicsOfType(const BagReader& bag, const char* type) {
  std::vector<const BagTopic*> topics;
  for (const BagTopic& t : bag.topics()) {
    if (ros::Ros1TypeName(t.type) == type) topics.push_back(&t);
  }
  return topics;
}

// The named topic, which must have `type`; else the one of `type` with the most messages.
absl::StatusOr<const BagTopic*> PickTopic(const BagReader& bag, const std::string& named, const char* type,
                                          const char* flag, const std::string& preferred = "") {
  if (!named.empty()) {
    const BagTopic* t = bag.FindTopic(named);
    if (t == nullptr) {
      return absl::NotFoundError(absl::StrCat(flag, " ", named, ": the bag has no such topic; it has ", bag.DescribeTopics()));
    }
    if (ros::Ros1TypeName(t->type) != type) {
      return absl::InvalidArgumentError(absl::StrCat(flag, " ", named, " holds ", t->type, ", not ", type));
    }
    return t;
  }
  std::vector<const BagTopic*> candidates = TopicsOfType(bag, type);
  if (candidates.empty()) return static_cast<const BagTopic*>(nullptr);
  for (const BagTopic* t : candidates) {
    if (!preferred.empty() && t->name == preferred) return t;
  }
  std::stable_sort(candidates.begin(), candidates.end(),
                   [](const BagTopic* a, const BagTopic* b) { return a->count > b->count; });
  if (candidates.size() > 1 && candidates[0]->count == candidates[1]->count) {
    std::vector<std::string> names;
    for (const BagTopic* t : candidates) names.push_back(t->name);
    return absl::InvalidArgumentError(absl::StrCat("the bag has several ", type, " topics with ", candidates[0]->count,
                                                   " messages (", absl::StrJoin(names, ", "), "): pass ", flag));
  }
  return candidates[0];
}

std::string DescribePose(const Pose3& T) {
  const Eigen::Vector3d rpy = T.rotation.toRotationMatrix().eulerAngles(2, 1, 0);
  return absl::StrFormat("x %.4f y %.4f z %.4f m, yaw %.2f deg", T.translation.x(), T.translation.y(),
                         T.translation.z(), rpy[0] * 180 / M_PI);
}

class BagSource final : public ScanSource {
 public:
  static absl::StatusOr<std::unique_ptr<ScanSource>> Open(const std::string& path, const ScanSourceOptions& options) {
    auto bag = BagReader::Open(path);
    if (!bag.ok()) return bag.status();
    std::unique_ptr<BagSource> source(new BagSource(options));
    source->bag_ = std::move(*bag);
    const BagReader& reader = *source->bag_;
    source->format_ = SourceFormat::kBag;
    source->notes_.push_back(absl::StrCat(reader.format_name(), ": ", reader.DescribeTopics()));
    std::string name = std::filesystem::absolute(path).lexically_normal().filename().string();
    if (name.empty()) name = std::filesystem::absolute(path).lexically_normal().parent_path().filename().string();
    source->name_ = name.substr(0, name.find('.'));
    if (source->name_.empty()) source->name_ = "bag";

    if (auto s = source->ChooseScans(options); !s.ok()) return s;
    if (auto s = source->ReadTransforms(); !s.ok()) return s;
    if (auto s = source->ChooseFramesAndOdometry(options); !s.ok()) return s;
    return source;
  }

  size_t size() const override { return refs_.size(); }
  int64_t StampNs(size_t k) const override { return stamps_.at(k); }

  absl::StatusOr<SourceScan> Read(size_t k) const override {
    auto message = bag_->Read(scan_topic_, refs_.at(k));
    if (!message.ok()) return message.status();
    SourceScan out;
    out.stamp_ns = stamps_[k];
    if (const auto* laser = std::get_if<ros::LaserScan>(&*message)) {
      out.laser = ros::ReadingFromLaserScan(*laser, options_.min_range_m, options_.max_range_m);
      out.points = ros::ReturnsOf(*out.laser);
    } else if (const auto* cloud = std::get_if<ros::PointCloud2>(&*message)) {
      auto timed = ros::TimedPointsFromCloud(*cloud);
      if (!timed.ok()) {
        return absl::Status(timed.status().code(), absl::StrCat(scan_topic_.name, " message ", k, ": ", timed.status().message()));
      }
      out.points = std::move(timed->points);
      // Capture times go with the scan when they lie within a second of its header stamp,
      // after it or before it (a driver that stamps the scan's end): the frontend moves each
      // point by the motion predicted over its own offset, to the stamp's instant. Times
      // farther off, or a header without a stamp, leave the points as measured.
      const std::vector<float>& t = timed->time_offsets_s;
      if (cloud->header.stamp_ns != 0 && !t.empty() &&
          std::all_of(t.begin(), t.end(), [](float v) { return v >= -1.0f && v <= 1.0f; })) {
        out.time_offsets_s = std::move(timed->time_offsets_s);
      }
      if (planar_) {
        for (Eigen::Vector3f& p : out.points) p.z() = 0.0f;
      }
    } else {
      return absl::InternalError(scan_topic_.name + ": not a scan");
    }
    if (has_wheel_odometry_) {
      const std::optional<Pose3> T = options_.odometry_latest_before_scan
                                         ? ros::LatestPose(odometry_, out.stamp_ns, kOdometryHoldNs)
                                         : ros::InterpolatePose(odometry_, out.stamp_ns, kOdometryHoldNs);
      if (T) out.T_odom_base = T_odom_child_base(*T);
    }
    return out;
  }

 private:
  explicit BagSource(const ScanSourceOptions& options) : options_(options) {}

  Pose3 T_odom_child_base(const Pose3& T_odom_child) const { return T_odom_child * T_child_base_; }

  absl::Status ChooseScans(const ScanSourceOptions& options) {
    const BagReader& reader = *bag_;
    const BagTopic* topic = nullptr;
    if (!options.points_topic.empty() && !options.scan_topic.empty()) {
      return absl::InvalidArgumentError("pass --points-topic or --scan-topic, not both");
    }
    if (!options.points_topic.empty()) {
      auto t = PickTopic(reader, options.points_topic, ros::kPointCloud2Type, "--points-topic");
      if (!t.ok()) return t.status();
      topic = *t;
    } else {
      auto t = PickTopic(reader, options.scan_topic, ros::kLaserScanType, "--scan-topic");
      if (!t.ok()) return t.status();
      topic = *t;
      if (topic == nullptr) {
        auto c = PickTopic(reader, "", ros::kPointCloud2Type, "--points-topic");
        if (!c.ok()) return c.status();
        topic = *c;
      }
    }
    if (topic == nullptr) {
      return absl::InvalidArgumentError(absl::StrCat(
          "the bag has no sensor_msgs/LaserScan or PointCloud2 topic to take scans from; it has ", reader.DescribeTopics()));
    }
    scan_topic_ = *topic;
    auto refs = reader.List(topic->name);
    if (!refs.ok()) return refs.status();
    refs_ = std::move(*refs);
    if (refs_.empty()) return absl::InvalidArgumentError(topic->name + ": no messages");
    // Each scan's header stamp and frame, read once.
    const bool laser = ros::Ros1TypeName(topic->type) == ros::kLaserScanType;
    planar_ = laser;
    stamps_.reserve(refs_.size());
    for (size_t k = 0; k < refs_.size(); ++k) {
      auto message = reader.Read(*topic, refs_[k]);
      if (!message.ok()) return message.status();
      const ros::Header& header = laser ? std::get<ros::LaserScan>(*message).header
                                        : std::get<ros::PointCloud2>(*message).header;
      stamps_.push_back(header.stamp_ns != 0 ? header.stamp_ns : refs_[k].log_ns);
      if (k == 0) {
        sensor_frame_ = header.frame_id;
        if (!laser) {
          auto points = ros::PointsFromCloud(std::get<ros::PointCloud2>(*message));
          if (!points.ok()) return absl::Status(points.status().code(), absl::StrCat(topic->name, ": ", points.status().message()));
          planar_ = !points->empty() && std::all_of(points->begin(), points->end(), [](const Eigen::Vector3f& p) {
            return std::abs(p.z()) <= kPlanarZ_m;
          });
        }
      }
    }
    notes_.push_back(absl::StrCat("scans: ", topic->name, " (", ros::Ros1TypeName(topic->type), ", ", refs_.size(),
                                  " messages), frame '", sensor_frame_, "'", planar_ && !laser ? ", planar" : ""));
    return absl::OkStatus();
  }

  absl::Status ReadTransforms() {
    for (const BagTopic* topic : TopicsOfType(*bag_, ros::kTfMessageType)) {
      const std::string_view suffix = "tf_static";
      const bool is_static = topic->name.size() >= suffix.size() &&
                             topic->name.compare(topic->name.size() - suffix.size(), suffix.size(), suffix) == 0;
      auto refs = bag_->List(topic->name);
      if (!refs.ok()) return refs.status();
      for (const BagMessageRef& ref : *refs) {
        auto message = bag_->Read(*topic, ref);
        if (!message.ok()) return message.status();
        for (const ros::Transform& t : std::get<ros::TfMessage>(*message).transforms) tree_.Add(t, is_static);
      }
    }
    return absl::OkStatus();
  }

  absl::Status ChooseFramesAndOdometry(const ScanSourceOptions& options) {
    // Wheel odometry from nav_msgs/Odometry, as the odometry's frame -> child samples.
    std::string odom_child, odom_origin;
    if (options.use_wheel_odometry) {
      auto topic = PickTopic(*bag_, options.odom_topic, ros::kOdometryType, "--odom-topic", "/odom");
      if (!topic.ok()) return topic.status();
      if (*topic != nullptr) {
        auto refs = bag_->List((*topic)->name);
        if (!refs.ok()) return refs.status();
        for (const BagMessageRef& ref : *refs) {
          auto message = bag_->Read(**topic, ref);
          if (!message.ok()) return message.status();
          const ros::Odometry& o = std::get<ros::Odometry>(*message);
          if (odom_child.empty()) odom_child = o.child_frame_id;
          odometry_[o.header.stamp_ns != 0 ? o.header.stamp_ns : ref.log_ns] = o.pose;
        }
        odom_origin = (*topic)->name;
      }
    }
    // The base frame.
    if (!options.base_frame.empty()) {
      base_frame_ = options.base_frame;
      if (base_frame_ != sensor_frame_ && base_frame_ != odom_child && !tree_.HasFrame(base_frame_)) {
        const std::vector<std::string> frames = tree_.Frames();
        return absl::NotFoundError(absl::StrCat("--base-frame ", base_frame_, ": no such frame in the bag's /tf; its frames are ",
                                                frames.empty() ? "none" : absl::StrJoin(frames, ", ")));
      }
    } else if (!odom_child.empty()) {
      base_frame_ = odom_child;
    } else if (tree_.HasFrame("base_link")) {
      base_frame_ = "base_link";
    } else if (tree_.HasFrame("base_footprint")) {
      base_frame_ = "base_footprint";
    } else {
      base_frame_ = sensor_frame_;
    }
    // Odometry from /tf when no topic has it: the moving link into the base frame.
    if (options.use_wheel_odometry && odometry_.empty()) {
      for (const std::string& parent : {std::string("odom"), std::string("odom_combined"), std::string("world")}) {
        if (const auto* samples = tree_.MovingLink(parent, base_frame_)) {
          odometry_ = *samples;
          odom_child = base_frame_;
          odom_origin = absl::StrCat("/tf ", parent, " -> ", base_frame_);
          break;
        }
      }
    }
    const int64_t first_stamp = stamps_.front();
    if (!odometry_.empty() && odom_child != base_frame_) {
      auto T = tree_.Lookup(odom_child, base_frame_, first_stamp);
      if (!T) {
        return absl::NotFoundError(absl::StrCat("odometry is of frame '", odom_child, "', and no transform joins it to the base frame '",
                                                base_frame_, "' in /tf_static or /tf"));
      }
      T_child_base_ = *T;
    }
    has_wheel_odometry_ = !odometry_.empty();
    notes_.push_back(has_wheel_odometry_
                         ? absl::StrCat("wheel odometry: ", odom_origin, " (", odometry_.size(), " poses)")
                         : std::string(options.use_wheel_odometry ? "wheel odometry: none in the bag" : "wheel odometry: off"));
    // The sensor's extrinsic.
    bool moving = false;
    if (auto T = tree_.Lookup(base_frame_, sensor_frame_, first_stamp, &moving)) {
      T_base_sensor_ = *T;
      notes_.push_back(absl::StrCat("base frame '", base_frame_, "'; extrinsic ", base_frame_, " -> ", sensor_frame_, ": ",
                                    DescribePose(*T),
                                    base_frame_ == sensor_frame_ ? " (the sensor's frame)"
                                    : moving                     ? " (from /tf, at the first scan)"
                                                                 : " (from /tf_static)"));
    } else if (!options.base_frame.empty()) {
      return absl::NotFoundError(absl::StrCat("no transform joins --base-frame ", base_frame_, " to the scans' frame '",
                                              sensor_frame_, "' in /tf_static or /tf"));
    } else {
      T_base_sensor_ = Pose3::Identity();
      notes_.push_back(absl::StrCat("base frame '", base_frame_, "'; no transform to the scans' frame '", sensor_frame_,
                                    "' in the bag: the sensor is taken to sit at the base (pass --base-frame)"));
    }
    return absl::OkStatus();
  }

  ScanSourceOptions options_;
  std::unique_ptr<BagReader> bag_;
  BagTopic scan_topic_;
  std::vector<BagMessageRef> refs_;
  std::vector<int64_t> stamps_;
  std::string sensor_frame_, base_frame_;
  ros::TransformTree tree_;
  std::map<int64_t, Pose3> odometry_;  // the odometry frame -> its child, by stamp
  Pose3 T_child_base_;
};

}  // namespace

absl::StatusOr<std::unique_ptr<ScanSource>> OpenBagSource(const std::string& path, const ScanSourceOptions& options) {
  return BagSource::Open(path, options);
}

}  // namespace tether::io
