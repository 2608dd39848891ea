#include "common/io/cdr.h"

#include <cstring>

#include "absl/strings/str_cat.h"

namespace tether::io::ros {
namespace {

// Reads fields in order; the first read past the end or of a malformed length marks the
// reader failed, and every later read returns zeros, so a message is checked once at its end.
class CdrReader {
 public:
  CdrReader(const uint8_t* data, size_t size) : data_(data), size_(size) {
    if (size < 4 || data[0] != 0x00 || (data[1] != 0x00 && data[1] != 0x01)) {
      failed_ = true;
      return;
    }
    little_endian_ = data[1] == 0x01;
    position_ = 4;
  }
  bool ok() const { return !failed_; }
  bool little_endian() const { return little_endian_; }

  template <typename T>
  T Get() {
    T value{};
    Align(sizeof(T));
    if (!Have(sizeof(T))) return value;
    uint8_t bytes[sizeof(T)];
    std::memcpy(bytes, data_ + position_, sizeof(T));
    if (!little_endian_) {
      for (size_t i = 0; i < sizeof(T) / 2; ++i) std::swap(bytes[i], bytes[sizeof(T) - 1 - i]);
    }
    std::memcpy(&value, bytes, sizeof(T));
    position_ += sizeof(T);
    return value;
  }
  std::string String() {
    const uint32_t length = Get<uint32_t>();
    if (length == 0) return {};  // some writers send 0 for an empty string
    if (!Have(length)) return {};
    std::string s(reinterpret_cast<const char*>(data_ + position_), length - 1);
    position_ += length;
    return s;
  }
  // A sequence's element count, checked against what is left at `element_size` bytes each.
  uint32_t Count(size_t element_size) {
    const uint32_t n = Get<uint32_t>();
    if (failed_ || static_cast<uint64_t>(n) * element_size > size_ - position_) {
      failed_ = true;
      return 0;
    }
    return n;
  }
  // `n` bytes as they lie (uint8 sequences).
  const uint8_t* Bytes(size_t n) {
    if (!Have(n)) return nullptr;
    const uint8_t* at = data_ + position_;
    position_ += n;
    return at;
  }

 private:
  void Align(size_t n) {
    const size_t from_start = position_ - 4;
    position_ += (n - from_start % n) % n;
  }
  bool Have(size_t n) {
    if (failed_ || position_ > size_ || n > size_ - position_) {
      failed_ = true;
      return false;
    }
    return true;
  }

  const uint8_t* data_;
  size_t size_;
  size_t position_ = 0;
  bool little_endian_ = true;
  bool failed_ = false;
};

Header ReadHeader(CdrReader& in) {
  Header h;
  const int32_t sec = in.Get<int32_t>();
  const uint32_t nanosec = in.Get<uint32_t>();
  h.stamp_ns = static_cast<int64_t>(sec) * 1'000'000'000 + nanosec;
  h.frame_id = in.String();
  return h;
}

Pose3 ReadPose(CdrReader& in) {  // geometry_msgs/Pose or Transform: a Vector3/Point, a Quaternion
  Pose3 p;
  for (int i = 0; i < 3; ++i) p.translation[i] = in.Get<double>();
  const double x = in.Get<double>(), y = in.Get<double>(), z = in.Get<double>(), w = in.Get<double>();
  p.rotation = Eigen::Quaterniond(w, x, y, z);
  if (p.rotation.norm() > 0) p.rotation.normalize();
  return p;
}

LaserScan ReadLaserScan(CdrReader& in) {
  LaserScan s;
  s.header = ReadHeader(in);
  s.angle_min = in.Get<float>();
  s.angle_max = in.Get<float>();
  s.angle_increment = in.Get<float>();
  s.time_increment = in.Get<float>();
  s.scan_time = in.Get<float>();
  s.range_min = in.Get<float>();
  s.range_max = in.Get<float>();
  const uint32_t n = in.Count(4);
  s.ranges.resize(n);
  for (uint32_t i = 0; i < n; ++i) s.ranges[i] = in.Get<float>();
  const uint32_t intensities = in.Count(4);  // read past, unused
  for (uint32_t i = 0; i < intensities; ++i) in.Get<float>();
  return s;
}

PointCloud2 ReadPointCloud2(CdrReader& in) {
  PointCloud2 c;
  c.header = ReadHeader(in);
  c.height = in.Get<uint32_t>();
  c.width = in.Get<uint32_t>();
  const uint32_t fields = in.Count(13);  // at least a length, an offset, a type and a count each
  for (uint32_t i = 0; i < fields && in.ok(); ++i) {
    PointField f;
    f.name = in.String();
    f.offset = in.Get<uint32_t>();
    f.datatype = in.Get<uint8_t>();
    f.count = in.Get<uint32_t>();
    c.fields.push_back(std::move(f));
  }
  c.is_bigendian = in.Get<uint8_t>() != 0;
  c.point_step = in.Get<uint32_t>();
  c.row_step = in.Get<uint32_t>();
  const uint32_t n = in.Count(1);
  if (const uint8_t* bytes = in.Bytes(n)) c.data.assign(bytes, bytes + n);
  in.Get<uint8_t>();  // is_dense
  return c;
}

Odometry ReadOdometry(CdrReader& in) {
  Odometry o;
  o.header = ReadHeader(in);
  o.child_frame_id = in.String();
  o.pose = ReadPose(in);
  for (int i = 0; i < 36; ++i) in.Get<double>();  // pose covariance
  for (int i = 0; i < 6; ++i) in.Get<double>();   // twist
  for (int i = 0; i < 36; ++i) in.Get<double>();  // twist covariance
  return o;
}

TfMessage ReadTfMessage(CdrReader& in) {
  TfMessage m;
  const uint32_t n = in.Count(4 + 4 + 4 + 4 + 56);  // a stamp, two strings, a transform at least
  for (uint32_t i = 0; i < n && in.ok(); ++i) {
    Transform t;
    t.header = ReadHeader(in);
    t.child_frame_id = in.String();
    t.transform = ReadPose(in);
    m.transforms.push_back(std::move(t));
  }
  return m;
}

}  // namespace

absl::StatusOr<Message> DecodeCdr(const std::string& type, const uint8_t* data, size_t size) {
  const std::string name = Ros1TypeName(type);
  CdrReader in(data, size);
  if (!in.ok()) return absl::DataLossError(absl::StrCat(name, ": no CDR encapsulation header"));
  Message message;
  if (name == kLaserScanType) {
    message = ReadLaserScan(in);
  } else if (name == kPointCloud2Type) {
    message = ReadPointCloud2(in);
  } else if (name == kOdometryType) {
    message = ReadOdometry(in);
  } else if (name == kTfMessageType) {
    message = ReadTfMessage(in);
  } else {
    return absl::UnimplementedError(absl::StrCat("messages of type ", name, " are not read"));
  }
  if (!in.ok()) return absl::DataLossError(absl::StrCat(name, ": message of ", size, " bytes is truncated or malformed"));
  return message;
}

}  // namespace tether::io::ros
