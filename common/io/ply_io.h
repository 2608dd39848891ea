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

// A PLY header, parsed once for every reader (point clouds here, meshes in mesh_io.h): the
// format, the comments, the elements in file order with their properties.
struct PlyProperty {
  std::string name;
  std::string type;  // a scalar's type, or a list's element type
  bool is_list = false;
  std::string count_type;  // lists: the type of their length
};
struct PlyElement {
  std::string name;
  size_t count = 0;
  std::vector<PlyProperty> properties;
};
struct PlyHeader {
  bool binary = false;  // binary_little_endian; else ascii
  std::vector<std::pair<std::string, std::string>> comments;  // "comment KEY VALUE"
  std::vector<PlyElement> elements;
};
// InvalidArgument (prefixed with `path`) for a format other than ascii or binary_little_endian
// and for a property outside an element.
absl::StatusOr<PlyHeader> ParsePlyHeader(const PlyFile& ply, const std::string& path);
// A PLY file read and its header parsed, for the readers.
struct PlyDocument {
  PlyFile file;
  PlyHeader header;
};
absl::StatusOr<PlyDocument> ReadPlyDocument(const std::string& path);
// The size in bytes of a PLY scalar type (char .. double and their int8 .. float64 names).
size_t PlyTypeSize(const std::string& type);

}  // namespace tether::io
