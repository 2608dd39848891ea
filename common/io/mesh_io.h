#pragma once
// Triangle meshes as binary little-endian PLY: float x, y, z per vertex, faces as
// "list uchar int vertex_indices". The reader takes those files (and triangle-only ASCII PLY),
// which is what the simulator's world.ply and `tether reconstruct` write.

#include <array>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "absl/status/statusor.h"

namespace tether::io {

struct TriangleMesh {
  std::vector<Eigen::Vector3f> vertices;
  std::vector<std::array<int, 3>> faces;
};

absl::Status WriteMeshPly(const std::string& path, const TriangleMesh& mesh,
                          const std::string& comment = "");
absl::StatusOr<TriangleMesh> ReadMeshPly(const std::string& path);

}  // namespace tether::io
