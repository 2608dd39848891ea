#pragma once
// Point-cloud files users bring: PCD (ascii, binary and binary_compressed), KITTI velodyne
// .bin (float32 x y z reflectance), and PLY (ply_io.h); and folders of such scans.

#include <string>
#include <vector>

#include "absl/status/statusor.h"
#include "common/io/ply_io.h"

namespace tether::io {

absl::StatusOr<PointCloud> ReadPcd(const std::string& path);
absl::StatusOr<PointCloud> ReadKittiBin(const std::string& path);
// By extension: .pcd, .bin, .ply.
absl::StatusOr<PointCloud> ReadPointCloud(const std::string& path);

// The scan files (.pcd, .ply, .bin) of a folder, in name order (zero-padded sequence numbers
// or stamps sort correctly).
absl::StatusOr<std::vector<std::string>> ListScans(const std::string& folder);

}  // namespace tether::io
