#include "common/io/ros_messages.h"

#include <algorithm>
#include <cmath>
#include <cstring>
#include <deque>
#include <limits>

#include "absl/strings/str_cat.h"

namespace tether::io::ros {
namespace {
constexpr uint8_t kFloat32 = 7, kFloat64 = 8;
}  // namespace

std::string Ros1TypeName(const std::string& type) {
  const size_t at = type.find("/msg/");
  return at == std::string::npos ? type : type.substr(0, at) + "/" + type.substr(at + 5);
}

bool IsReadableType(const std::string& type) {
  const std::string t = Ros1TypeName(type);
  return t == kLaserScanType || t == kPointCloud2Type || t == kOdometryType || t == kTfMessageType;
}

namespace {

struct FieldAt {
  uint32_t offset = 0;
  uint8_t datatype = 0;
  bool found = false;
};

// PointField datatypes 1..8: INT8 UINT8 INT16 UINT16 INT32 UINT32 FLOAT32 FLOAT64.
size_t DatatypeSize(uint8_t datatype) {
  static constexpr size_t kSizes[9] = {0, 1, 1, 2, 2, 4, 4, 4, 8};
  return datatype < 9 ? kSizes[datatype] : 0;
}

double ReadNumber(const uint8_t* p, uint8_t datatype) {
  switch (datatype) {
    case 1: { int8_t v; std::memcpy(&v, p, 1); return v; }
    case 2: { uint8_t v; std::memcpy(&v, p, 1); return v; }
    case 3: { int16_t v; std::memcpy(&v, p, 2); return v; }
    case 4: { uint16_t v; std::memcpy(&v, p, 2); return v; }
    case 5: { int32_t v; std::memcpy(&v, p, 4); return v; }
    case 6: { uint32_t v; std::memcpy(&v, p, 4); return v; }
    case 7: { float v; std::memcpy(&v, p, 4); return v; }
    case 8: { double v; std::memcpy(&v, p, 8); return v; }
    default: return 0.0;
  }
}

// The clouds' per-point time fields and how each maps to seconds after the header stamp.
struct TimeField {
  const char* name;
  double scale;     // to seconds
  bool absolute;    // seconds since the epoch, not since the stamp
};
constexpr TimeField kTimeFields[] = {
    {"t", 1e-9, false},            // Ouster: ns since the scan's stamp
    {"offset_time", 1e-9, false},  // Livox: ns
    {"time", 1.0, false},          // Velodyne: s relative to the stamp
    {"timestamp", 1.0, true},      // Hesai, RoboSense: absolute s
};

// Reads x, y, z (and the time field when `time` is given and the cloud has one) of every point
// with finite coordinates.
absl::Status ReadCloud(const PointCloud2& cloud, const uint8_t* data, size_t size, std::vector<Eigen::Vector3f>* points,
                       std::vector<float>* times) {
  if (cloud.is_bigendian) return absl::InvalidArgumentError("PointCloud2: big-endian data is not supported");
  FieldAt xyz[3];
  FieldAt time;
  const TimeField* time_kind = nullptr;
  for (const PointField& f : cloud.fields) {
    const int axis = f.name == "x" ? 0 : f.name == "y" ? 1 : f.name == "z" ? 2 : -1;
    if (axis < 0) {
      for (const TimeField& t : kTimeFields) {
        if (times != nullptr && time_kind == nullptr && f.name == t.name && DatatypeSize(f.datatype) > 0) {
          time = {f.offset, f.datatype, true};
          time_kind = &t;
        }
      }
      continue;
    }
    if (f.datatype != kFloat32 && f.datatype != kFloat64) {
      return absl::InvalidArgumentError(absl::StrCat("PointCloud2: field ", f.name, " has datatype ",
                                                     static_cast<int>(f.datatype), ", not FLOAT32 or FLOAT64"));
    }
    xyz[axis] = {f.offset, f.datatype, true};
  }
  for (const FieldAt& f : xyz) {
    if (!f.found) return absl::InvalidArgumentError("PointCloud2: needs x, y and z fields");
    if (static_cast<uint64_t>(f.offset) + DatatypeSize(f.datatype) > cloud.point_step) {
      return absl::InvalidArgumentError("PointCloud2: a field lies beyond point_step");
    }
  }
  if (time.found && static_cast<uint64_t>(time.offset) + DatatypeSize(time.datatype) > cloud.point_step) {
    time.found = false;  // a time field that does not fit is ignored, as other extra fields are
  }
  const uint64_t rows = cloud.height, columns = cloud.width;
  if (rows > 0 && (static_cast<uint64_t>(cloud.row_step) * (rows - 1) + columns * cloud.point_step > size ||
                   columns * cloud.point_step > cloud.row_step)) {
    return absl::InvalidArgumentError(absl::StrCat("PointCloud2: ", size, " bytes of data for ", rows, " x ",
                                                   columns, " points of ", cloud.point_step, " bytes"));
  }
  const double stamp_s = static_cast<double>(cloud.header.stamp_ns) * 1e-9;
  points->reserve(rows * columns);
  for (uint64_t r = 0; r < rows; ++r) {
    const uint8_t* row = data + r * cloud.row_step;
    for (uint64_t c = 0; c < columns; ++c) {
      const uint8_t* point = row + c * cloud.point_step;
      Eigen::Vector3f p;
      for (int axis = 0; axis < 3; ++axis) p[axis] = static_cast<float>(ReadNumber(point + xyz[axis].offset, xyz[axis].datatype));
      if (!p.allFinite()) continue;
      points->push_back(p);
      if (time.found) {
        const double v = ReadNumber(point + time.offset, time.datatype) * time_kind->scale;
        times->push_back(static_cast<float>(time_kind->absolute ? v - stamp_s : v));
      }
    }
  }
  return absl::OkStatus();
}

}  // namespace

absl::StatusOr<std::vector<Eigen::Vector3f>> PointsFromCloudData(const PointCloud2& cloud,
                                                                 const uint8_t* data, size_t size) {
  std::vector<Eigen::Vector3f> points;
  if (auto s = ReadCloud(cloud, data, size, &points, nullptr); !s.ok()) return s;
  return points;
}

absl::StatusOr<std::vector<Eigen::Vector3f>> PointsFromCloud(const PointCloud2& cloud) {
  return PointsFromCloudData(cloud, cloud.data.data(), cloud.data.size());
}

absl::StatusOr<TimedPoints> TimedPointsFromCloud(const PointCloud2& cloud) {
  TimedPoints out;
  if (auto s = ReadCloud(cloud, cloud.data.data(), cloud.data.size(), &out.points, &out.time_offsets_s); !s.ok()) {
    return s;
  }
  if (out.time_offsets_s.size() != out.points.size()) out.time_offsets_s.clear();
  return out;
}

LaserReading ReadingFromLaserScan(const LaserScan& scan, double min_range_m, double max_range_m) {
  LaserReading reading;
  reading.angle_min_rad = scan.angle_min;
  reading.angle_increment_rad = scan.angle_increment;
  reading.range_min_m = std::max<double>(scan.range_min, min_range_m);
  reading.range_max_m = scan.range_max > 0 ? std::min<double>(scan.range_max, max_range_m) : max_range_m;
  reading.ranges_m = scan.ranges;
  return reading;
}

std::vector<Eigen::Vector3f> ReturnsOf(const LaserReading& reading) {
  std::vector<Eigen::Vector3f> points;
  points.reserve(reading.ranges_m.size());
  for (size_t i = 0; i < reading.ranges_m.size(); ++i) {
    const double r = reading.ranges_m[i];
    if (!(r >= reading.range_min_m) || r >= reading.range_max_m) continue;  // NaN, inf: no return
    const double a = reading.angle_min_rad + static_cast<double>(i) * reading.angle_increment_rad;
    points.emplace_back(static_cast<float>(r * std::cos(a)), static_cast<float>(r * std::sin(a)), 0.0f);
  }
  return points;
}

void TransformTree::Add(const Transform& t, bool is_static) {
  if (t.header.frame_id.empty() || t.child_frame_id.empty() || t.header.frame_id == t.child_frame_id) return;
  for (size_t i : links_of_frame_[t.child_frame_id]) {
    Link& link = links_[i];
    if (link.parent == t.header.frame_id && link.child == t.child_frame_id) {
      // A static link sent again replaces the old one; a link seen on /tf moves.
      if (is_static && link.is_static) {
        link.samples.clear();
        link.samples[0] = t.transform;
        return;
      }
      if (link.is_static) {
        link.samples.clear();
        link.is_static = false;
      }
      link.samples[t.header.stamp_ns] = t.transform;
      return;
    }
  }
  Link link{t.header.frame_id, t.child_frame_id, is_static, {}};
  link.samples[is_static ? 0 : t.header.stamp_ns] = t.transform;
  links_.push_back(std::move(link));
  links_of_frame_[t.header.frame_id].push_back(links_.size() - 1);
  links_of_frame_[t.child_frame_id].push_back(links_.size() - 1);
}

bool TransformTree::HasFrame(const std::string& frame) const { return links_of_frame_.count(frame) > 0; }

std::vector<std::string> TransformTree::Frames() const {
  std::vector<std::string> frames;
  for (const auto& [frame, links] : links_of_frame_) frames.push_back(frame);
  return frames;
}

const std::map<int64_t, Pose3>* TransformTree::MovingLink(const std::string& parent,
                                                          const std::string& child) const {
  for (const Link& link : links_) {
    if (link.parent == parent && link.child == child && !link.is_static) return &link.samples;
  }
  return nullptr;
}

std::optional<Pose3> TransformTree::Lookup(const std::string& parent, const std::string& child, int64_t stamp_ns,
                                           bool* through_moving) const {
  if (through_moving != nullptr) *through_moving = false;
  if (parent == child) return Pose3::Identity();
  if (!HasFrame(parent) || !HasFrame(child)) return std::nullopt;
  // Breadth-first from `parent`: the pose of every reached frame in `parent`.
  struct Reached {
    Pose3 T_parent_frame;
    bool moving = false;
  };
  std::map<std::string, Reached> reached{{parent, {Pose3::Identity(), false}}};
  std::deque<std::string> frontier{parent};
  while (!frontier.empty()) {
    const std::string frame = frontier.front();
    frontier.pop_front();
    const Reached here = reached.at(frame);
    for (size_t i : links_of_frame_.at(frame)) {
      const Link& link = links_[i];
      const bool forward = link.parent == frame;
      const std::string& next = forward ? link.child : link.parent;
      if (reached.count(next)) continue;
      auto nearest = link.samples.lower_bound(stamp_ns);
      if (nearest == link.samples.end() ||
          (nearest != link.samples.begin() && nearest->first - stamp_ns > stamp_ns - std::prev(nearest)->first)) {
        nearest = std::prev(nearest);
      }
      const Pose3& T = nearest->second;  // next in frame (forward) or frame in next
      reached[next] = {here.T_parent_frame * (forward ? T : T.Inverse()), here.moving || !link.is_static};
      if (next == child) {
        if (through_moving != nullptr) *through_moving = reached[next].moving;
        return reached[next].T_parent_frame;
      }
      frontier.push_back(next);
    }
  }
  return std::nullopt;
}

std::optional<Pose3> InterpolatePose(const std::map<int64_t, Pose3>& samples, int64_t stamp_ns,
                                     int64_t max_extrapolation_ns) {
  if (samples.empty()) return std::nullopt;
  const auto after = samples.lower_bound(stamp_ns);
  if (after != samples.end() && after->first == stamp_ns) return after->second;
  if (after == samples.begin()) {
    return after->first - stamp_ns <= max_extrapolation_ns ? std::optional<Pose3>(after->second) : std::nullopt;
  }
  const auto before = std::prev(after);
  if (after == samples.end()) {
    return stamp_ns - before->first <= max_extrapolation_ns ? std::optional<Pose3>(before->second) : std::nullopt;
  }
  const double s = static_cast<double>(stamp_ns - before->first) / static_cast<double>(after->first - before->first);
  Pose3 p;
  p.translation = (1.0 - s) * before->second.translation + s * after->second.translation;
  p.rotation = before->second.rotation.slerp(s, after->second.rotation).normalized();
  return p;
}

std::optional<Pose3> LatestPose(const std::map<int64_t, Pose3>& samples, int64_t stamp_ns, int64_t max_age_ns) {
  if (samples.empty()) return std::nullopt;
  const auto after = samples.upper_bound(stamp_ns);
  if (after == samples.begin()) {  // before the first sample
    return after->first - stamp_ns <= max_age_ns ? std::optional<Pose3>(after->second) : std::nullopt;
  }
  const auto latest = std::prev(after);
  // Within the samples' span the latest one stands, however old (odometry at its own rate);
  // past the last one only for max_age_ns.
  if (after == samples.end() && stamp_ns - latest->first > max_age_ns) return std::nullopt;
  return latest->second;
}

}  // namespace tether::io::ros
