#include "common/mapping/marching_cubes.h"

#include <algorithm>
#include <cmath>

#include <Eigen/Core>
#include <Eigen/Geometry>

namespace tether::mapping {
namespace {

Eigen::Vector3d Corner(int c) { return {double(c & 1), double((c >> 1) & 1), double((c >> 2) & 1)}; }

struct Tables {
  std::array<std::array<int, 2>, 12> edges;
  std::array<std::vector<std::array<int, 3>>, 256> triangles;

  Tables() {
    int n = 0;
    for (int a = 0; a < 8; ++a) {
      for (int bit : {1, 2, 4}) {
        if (!(a & bit)) edges[n++] = {a, a | bit};
      }
    }
    const auto edge_of = [&](int a, int b) {
      for (int e = 0; e < 12; ++e) {
        if ((edges[e][0] == a && edges[e][1] == b) || (edges[e][0] == b && edges[e][1] == a)) return e;
      }
      return -1;
    };
    // Each face's corners in counter-clockwise order seen from outside the cube.
    std::array<std::array<int, 4>, 6> faces;
    int f = 0;
    for (int axis = 0; axis < 3; ++axis) {
      for (int side = 0; side < 2; ++side) {
        std::vector<int> corners;
        for (int c = 0; c < 8; ++c) {
          if (((c >> axis) & 1) == side) corners.push_back(c);
        }
        Eigen::Vector3d normal = Eigen::Vector3d::Zero();
        normal[axis] = side ? 1.0 : -1.0;
        const Eigen::Vector3d centre = 0.5 * Eigen::Vector3d::Ones() + 0.5 * normal;
        Eigen::Vector3d u = Eigen::Vector3d::Zero();
        u[(axis + 1) % 3] = 1.0;
        const Eigen::Vector3d v = normal.cross(u);  // (u, v, normal) is right-handed
        std::sort(corners.begin(), corners.end(), [&](int a, int b) {
          const Eigen::Vector3d da = Corner(a) - centre, db = Corner(b) - centre;
          return std::atan2(da.dot(v), da.dot(u)) < std::atan2(db.dot(v), db.dot(u));
        });
        std::copy(corners.begin(), corners.end(), faces[f++].begin());
      }
    }
    for (int config = 0; config < 256; ++config) {
      const auto inside = [&](int c) { return (config >> c) & 1; };
      // next[e]: the segment that leaves crossing edge e on the face where the boundary walk
      // goes from an inside corner to an outside one there, ending at the edge where that
      // inside run was entered.
      std::array<int, 12> next;
      next.fill(-1);
      for (const auto& face : faces) {
        for (int k = 0; k < 4; ++k) {
          const int a = face[k], b = face[(k + 1) % 4];
          if (!(inside(a) && !inside(b))) continue;
          int j = k;  // walk back over the inside run to the edge where it was entered
          while (inside(face[j])) j = (j + 3) % 4;
          next[edge_of(a, b)] = edge_of(face[j], face[(j + 1) % 4]);
        }
      }
      std::array<bool, 12> used{};
      for (int start = 0; start < 12; ++start) {
        if (next[start] < 0 || used[start]) continue;
        std::vector<int> loop;
        for (int e = start; !used[e]; e = next[e]) {
          used[e] = true;
          loop.push_back(e);
        }
        for (size_t i = 1; i + 1 < loop.size(); ++i) triangles[config].push_back({loop[0], loop[i], loop[i + 1]});
      }
    }
    // The face walk fixes one winding for every case; point the normals towards the outside,
    // checked on corner 0 alone inside, whose surface must face away from corner 0.
    const auto& t = triangles[1][0];
    const auto mid = [&](int e) -> Eigen::Vector3d { return 0.5 * (Corner(edges[e][0]) + Corner(edges[e][1])); };
    const Eigen::Vector3d normal = (mid(t[1]) - mid(t[0])).cross(mid(t[2]) - mid(t[0]));
    if (normal.dot(Eigen::Vector3d::Ones()) < 0) {
      for (auto& list : triangles) {
        for (auto& tri : list) std::swap(tri[1], tri[2]);
      }
    }
  }
};

const Tables& GetTables() {
  static const Tables tables;
  return tables;
}

}  // namespace

const std::array<std::array<int, 2>, 12>& CubeEdges() { return GetTables().edges; }

const std::vector<std::array<int, 3>>& CubeTriangles(uint8_t inside_corners) {
  return GetTables().triangles[inside_corners];
}

}  // namespace tether::mapping
