#pragma once
// A reconstruction bundle: a folder that TSDF and mapping pipelines (VDBFusion-, Open3D- and
// KITTI-style readers, and `tether reconstruct` / `tether occupancy`) read as is.
//
//   poses.txt          KITTI, one line per scan: T_map_sensor as a 3x4 row-major [R | t]
//   times.txt          one stamp per line, seconds (KITTI odometry's times.txt)
//   scans/NNNNNN.ply   the scan of line NNNNNN, in the sensor frame (binary PLY, stamp_ns in the
//                      header)
//   meta.json          what the files hold: frames, source map and revision, per-scan
//                      trajectory, scan id, exact stamp and keyframe flag, each trajectory's
//                      T_base_sensor and whether it is planar
//
// Numbers in poses.txt are written in their shortest exact form, so reading a bundle back gives
// the poses that were written.

#include <cstdint>
#include <map>
#include <string>
#include <vector>

#include "absl/status/statusor.h"
#include "common/geometry.h"
#include "common/io/ply_io.h"

namespace tether::io {

struct BundleTrajectory {
  Pose3 T_base_sensor;
  bool planar = false;
};

struct BundleInfo {
  std::string map;
  uint64_t revision = 0;      // the backend revision the poses come from (0: not from one)
  std::string points = "full";  // "full": scans as captured; "keyframe": downsampled keyframes
  std::string pose_source = "optimized";  // or "odometry", "groundtruth"
  std::map<std::string, BundleTrajectory> trajectories;
};

struct BundleEntry {
  std::string trajectory;
  uint64_t scan_id = 0;
  int64_t stamp_ns = 0;
  bool keyframe = false;
  Pose3 T_map_sensor;
};

// Writes scans as they come; Finish() writes poses.txt, times.txt and meta.json.
class BundleWriter {
 public:
  // Creates DIR (and DIR/scans); refuses a DIR that already holds a bundle.
  static absl::StatusOr<BundleWriter> Create(const std::string& dir, BundleInfo info);
  // Trajectories may also be declared as they appear (a second declaration must agree).
  absl::Status AddTrajectory(const std::string& name, const BundleTrajectory& trajectory);
  absl::Status Add(const BundleEntry& entry, const PointCloud& cloud_sensor);
  // The backend revision of the poses, when it is known only after the scans.
  void set_revision(uint64_t revision) { info_.revision = revision; }
  absl::Status Finish();
  size_t size() const { return entries_.size(); }

 private:
  BundleWriter(std::string dir, BundleInfo info) : dir_(std::move(dir)), info_(std::move(info)) {}
  std::string dir_;
  BundleInfo info_;
  std::vector<BundleEntry> entries_;
};

struct Bundle {
  std::string dir;
  BundleInfo info;
  std::vector<BundleEntry> entries;
  std::string ScanPath(size_t index) const;
};

// Reads poses.txt and meta.json (every scan's pose and identity; clouds on demand).
absl::StatusOr<Bundle> ReadBundle(const std::string& dir);
absl::StatusOr<PointCloud> ReadBundleScan(const Bundle& bundle, size_t index);

}  // namespace tether::io
