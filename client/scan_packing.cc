#include "client/scan_packing.h"

#include "rpc/wire.h"

namespace tether::client {

absl::Status PackScan(const io::ScanSource& source, uint64_t scan_id, const io::SourceScan& in, bool compress,
                      v1::Scan* out) {
  out->set_scan_id(scan_id);
  out->set_stamp_ns(in.stamp_ns);
  out->set_planar(source.planar());
  if (in.laser) {
    v1::LaserScan* laser = out->mutable_laser();
    laser->set_angle_min(static_cast<float>(in.laser->angle_min_rad));
    laser->set_angle_increment(static_cast<float>(in.laser->angle_increment_rad));
    laser->set_range_min(static_cast<float>(in.laser->range_min_m));
    laser->set_range_max(static_cast<float>(in.laser->range_max_m));
    laser->mutable_ranges()->Add(in.laser->ranges_m.begin(), in.laser->ranges_m.end());
  } else if (auto s = wire::PackPointCloud(in.points, in.time_offsets_s, compress, out->mutable_points());
             !s.ok()) {
    return s;
  }
  if (in.T_odom_base) {
    out->set_has_odometry(true);
    wire::ToProto(*in.T_odom_base, out->mutable_t_odom_base());
  }
  wire::ToProto(source.T_base_sensor(), out->mutable_t_base_sensor());
  return absl::OkStatus();
}

}  // namespace tether::client
