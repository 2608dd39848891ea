#pragma once
// Point clouds as PLY: binary little-endian float x, y, z, optional float t (seconds since the
// scan's stamp) and ushort ring, with the scan stamp in a "comment stamp_ns N" header line.
// The reader accepts those files and other binary little-endian or ASCII PLY point clouds with
// float or double x, y, z.

#include <cstdint>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "absl/status/statusor.h"

namespace tether::io {

struct PointCloud {
  int64_t stamp_ns = 0;
  std::vector<Eigen::Vector3f> points;
  std::vector<float> time_offsets_s;  // empty, or one per point
  std::vector<uint16_t> rings;        // empty, or one per point
};

absl::Status WritePly(const std::string& path, const PointCloud& cloud);

// A PLY file read whole and split at "end_header\n": InvalidArgument naming the file unless it
// starts with "ply" and has that line.
struct PlyFile {
  std::string data;
  std::string header;  // up to end_header
  size_t body = 0;     // offset of the first byte after end_header
};
absl::StatusOr<PlyFile> ReadPlyFile(const std::string& path);
absl::StatusOr<PointCloud> ReadPly(const std::string& path);

}  // namespace tether::io
