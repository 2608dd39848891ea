#include "frontend/service/scan_decode.h"

#include <cmath>
#include <cstring>
#include <string>
#include <vector>

#include "absl/strings/str_cat.h"
#include "common/io/zstd_codec.h"
#include "rpc/wire.h"

namespace tether::frontend {
namespace {

absl::Status ScanError(const v1::Scan& scan, const std::string& what) {
  return absl::InvalidArgumentError(absl::StrCat("scan ", scan.scan_id(), " of trajectory '",
                                                 scan.trajectory(), "': ", what));
}

absl::Status DecodePoints(const v1::Scan& scan, size_t max_points,
                          std::vector<Eigen::Vector3d>* points, std::vector<float>* times) {
  const v1::PointCloud& cloud = scan.points();
  const size_t time_index = cloud.has_intensity() ? 4 : 3;
  const size_t stride = time_index + (cloud.has_time() ? 1 : 0);
  const size_t count = cloud.point_count();
  if (count > max_points) {
    return ScanError(scan, absl::StrCat(count, " points exceed the limit of ", max_points));
  }
  const size_t bytes = count * stride * sizeof(float);
  std::string decompressed;
  const std::string* data = &cloud.data();
  if (cloud.compression() == v1::COMPRESSION_ZSTD) {
    auto raw = io::ZstdDecompress(cloud.data(), bytes);
    if (!raw.ok()) {
      return ScanError(scan, absl::StrCat(raw.status().message(), " (point_count ", count, ")"));
    }
    decompressed = std::move(*raw);
    data = &decompressed;
  } else if (cloud.compression() != v1::COMPRESSION_NONE) {
    return ScanError(scan, absl::StrCat("unknown compression ", cloud.compression()));
  }
  if (data->size() != bytes) {
    return ScanError(scan, absl::StrCat("points carry ", data->size(), " bytes; point_count ",
                                        count, " needs ", bytes));
  }
  points->reserve(count);
  for (size_t i = 0; i < count; ++i) {
    float record[5];  // little-endian on every platform this builds for
    std::memcpy(record, data->data() + i * stride * sizeof(float), stride * sizeof(float));
    if (!std::isfinite(record[0]) || !std::isfinite(record[1]) || !std::isfinite(record[2])) {
      continue;
    }
    if (cloud.has_time()) {
      const float t = record[time_index];
      if (!std::isfinite(t) || t < 0.0f || t > 1.0f) {
        return ScanError(scan, absl::StrCat("point ", i, " has time ", t,
                                            " s; times lie in [0, 1] s after the stamp"));
      }
      times->push_back(t);
    }
    points->emplace_back(record[0], record[1], record[2]);
  }
  return absl::OkStatus();
}

absl::Status DecodeLaser(const v1::Scan& scan, size_t max_points,
                         std::vector<Eigen::Vector3d>* points) {
  const v1::LaserScan& laser = scan.laser();
  if (static_cast<size_t>(laser.ranges_size()) > max_points) {
    return ScanError(scan, absl::StrCat(laser.ranges_size(), " ranges exceed the limit"));
  }
  if (!std::isfinite(laser.angle_min()) || !std::isfinite(laser.angle_increment())) {
    return ScanError(scan, "laser angles are not finite");
  }
  const double range_max = laser.range_max() > 0 ? laser.range_max() : INFINITY;
  for (int i = 0; i < laser.ranges_size(); ++i) {
    const double r = laser.ranges(i);
    if (!std::isfinite(r) || r < laser.range_min() || r >= range_max) continue;
    const double a = laser.angle_min() + static_cast<double>(i) * laser.angle_increment();
    points->emplace_back(r * std::cos(a), r * std::sin(a), 0.0);
  }
  return absl::OkStatus();
}

}  // namespace

absl::StatusOr<ScanRequest> DecodeScan(const v1::Scan& scan, size_t max_points,
                                       const loops::LoopClosureConfig& loop_defaults) {
  if (auto s = graph::ValidateMapName(scan.map()); !s.ok()) return s;
  if (auto s = graph::ValidateTrajectoryName(scan.trajectory()); !s.ok()) return s;
  ScanRequest r;
  r.map = scan.map();
  r.trajectory = scan.trajectory();
  r.scan_id = scan.scan_id();
  r.stamp_ns = scan.stamp_ns();
  switch (scan.data_case()) {
    case v1::Scan::kPoints:
      r.planar = scan.planar();
      if (auto s = DecodePoints(scan, max_points, &r.points_sensor, &r.time_offsets_s); !s.ok()) {
        return s;
      }
      break;
    case v1::Scan::kLaser:
      r.planar = true;
      if (auto s = DecodeLaser(scan, max_points, &r.points_sensor); !s.ok()) return s;
      break;
    default:
      return ScanError(scan, "carries neither points nor a laser scan");
  }
  if (scan.has_odometry()) {
    auto pose = wire::FromProto(scan.t_odom_base(), "T_odom_base");
    if (!pose.ok()) return ScanError(scan, std::string(pose.status().message()));
    r.T_odom_base = *pose;
  }
  if (scan.has_t_base_sensor()) {
    auto pose = wire::FromProto(scan.t_base_sensor(), "T_base_sensor");
    if (!pose.ok()) return ScanError(scan, std::string(pose.status().message()));
    r.T_base_sensor = *pose;
  }
  if (scan.has_loop_closure()) {
    const v1::LoopClosureOptions& o = scan.loop_closure();
    loops::LoopClosureConfig c = loop_defaults;
    c.enabled = !o.disabled();
    if (o.sample_every() > 0) c.sample_every = static_cast<int>(std::min(o.sample_every(), 1000u));
    if (o.max_distance_m() != 0) c.max_distance_m = o.max_distance_m();
    if (o.min_view_overlap() != 0) c.min_view_overlap = std::max(0.0, o.min_view_overlap());
    if (o.min_separation_m() != 0) c.min_separation_m = o.min_separation_m();
    if (!(c.max_distance_m > 0) || !std::isfinite(c.max_distance_m) || c.min_view_overlap > 1 ||
        !(c.min_separation_m >= 0) || !std::isfinite(c.min_separation_m)) {
      return ScanError(scan, "loop_closure: max_distance_m must be positive, min_view_overlap at "
                             "most 1, min_separation_m non-negative");
    }
    r.loop_closure = c;
  }
  return r;
}

}  // namespace tether::frontend
