#pragma once
// Marching cubes (Lorensen & Cline 1987) case table, generated rather than typed in: for each
// of the 256 sign configurations of a cube's corners, the surface crosses the edges whose two
// corners differ in sign; on every face the crossings are joined into segments that cut off
// each inside corner run ("separate the inside corners", which both cubes sharing a face decide
// alike, so the surface is watertight across cubes); the segments chain into closed loops,
// which are fanned into triangles.
//
// Corner c of the unit cube sits at (c & 1, (c >> 1) & 1, (c >> 2) & 1). A corner is inside
// when its value is negative (behind the surface). Triangles wind counter-clockwise seen from
// outside, so their normals point towards positive values.

#include <array>
#include <cmath>
#include <cstdint>
#include <unordered_map>
#include <vector>

#include <Eigen/Core>

#include "common/io/mesh_io.h"

namespace tether::mapping {

// The two corners joined by each of the 12 cube edges.
const std::array<std::array<int, 2>, 12>& CubeEdges();

// The triangles of one configuration (bit c set: corner c inside), as triples of edge indices.
const std::vector<std::array<int, 3>>& CubeTriangles(uint8_t inside_corners);

// The zero level set of a field sampled on a lattice (lattice point ijk at origin + voxel * ijk),
// over the cubes whose corner 0 is listed. `value(ijk, &v)` returns false where the field is
// unknown; such cubes are skipped. A cube is also skipped when an edge the surface crosses
// changes by more than `max_edge_step` (a signed distance changes smoothly, so a large jump is
// the seam between two truncated regions, not a surface). Vertices are shared between cubes.
template <typename ValueFn>
io::TriangleMesh ExtractZeroSurface(const std::vector<Eigen::Vector3i>& cubes, ValueFn&& value,
                                    double voxel, const Eigen::Vector3d& origin,
                                    double max_edge_step) {
  io::TriangleMesh mesh;
  std::unordered_map<uint64_t, int> vertex_of_edge;
  const auto& edges = CubeEdges();
  const auto corner = [](const Eigen::Vector3i& base, int c) {
    return Eigen::Vector3i(base.x() + (c & 1), base.y() + ((c >> 1) & 1), base.z() + ((c >> 2) & 1));
  };
  for (const Eigen::Vector3i& base : cubes) {
    float v[8];
    bool known = true;
    uint8_t config = 0;
    for (int c = 0; c < 8 && known; ++c) {
      known = value(corner(base, c), &v[c]);
      if (v[c] < 0) config |= uint8_t(1u << c);
    }
    if (!known || config == 0 || config == 255) continue;
    bool seam = false;
    for (const auto& e : edges) {
      if ((v[e[0]] < 0) != (v[e[1]] < 0) && std::abs(v[e[0]] - v[e[1]]) > max_edge_step) seam = true;
    }
    if (seam) continue;
    int index[12];
    for (int e = 0; e < 12; ++e) {
      const int a = edges[e][0], b = edges[e][1];
      if ((v[a] < 0) == (v[b] < 0)) continue;
      const Eigen::Vector3i pa = corner(base, a);
      // The edge's key: its lower lattice point (20 bits a coordinate, +-2^19 voxels) and axis.
      const int axis = (a ^ b) == 1 ? 0 : (a ^ b) == 2 ? 1 : 2;
      const uint64_t key = (uint64_t(pa.x() + (1 << 19)) & 0xFFFFF) |
                           ((uint64_t(pa.y() + (1 << 19)) & 0xFFFFF) << 20) |
                           ((uint64_t(pa.z() + (1 << 19)) & 0xFFFFF) << 40) | (uint64_t(axis) << 60);
      auto [it, inserted] = vertex_of_edge.emplace(key, static_cast<int>(mesh.vertices.size()));
      if (inserted) {
        const double t = v[a] / (v[a] - v[b]);
        const Eigen::Vector3i pb = corner(base, b);
        const Eigen::Vector3d p = origin + voxel * (pa.cast<double>() + t * (pb - pa).cast<double>());
        mesh.vertices.push_back(p.cast<float>());
      }
      index[e] = it->second;
    }
    for (const auto& tri : CubeTriangles(config)) mesh.faces.push_back({index[tri[0]], index[tri[1]], index[tri[2]]});
  }
  return mesh;
}

}  // namespace tether::mapping
