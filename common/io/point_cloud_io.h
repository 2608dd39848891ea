#pragma once
// Point-cloud files users bring: PCD (ascii, binary and binary_compressed), KITTI velodyne
// .bin (float32 x y z reflectance), and PLY (ply_io.h); and folders of such scans.

#include <string>
#include <string_view>
#include <vector>

#include "absl/status/statusor.h"
#include "common/io/ply_io.h"

namespace tether::io {

absl::StatusOr<PointCloud> ReadPcd(const std::string& path);
absl::StatusOr<PointCloud> ReadKittiBin(const std::string& path);
// By extension: .pcd, .bin, .ply.
absl::StatusOr<PointCloud> ReadPointCloud(const std::string& path);

// The scan files (.pcd, .ply, .bin) of a folder, in natural name order (NaturalLess).
absl::StatusOr<std::vector<std::string>> ListScans(const std::string& folder);

// a < b with runs of digits compared as numbers: scan2.pcd before scan10.pcd.
bool NaturalLess(std::string_view a, std::string_view b);

}  // namespace tether::io
