#include "common/eval/mesh_metrics.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <random>

#include "common/voxel_key.h"

namespace tether::eval {

double PointTriangleDistance(const Eigen::Vector3d& p, const Eigen::Vector3d& a,
                             const Eigen::Vector3d& b, const Eigen::Vector3d& c) {
  // Voronoi regions of the vertices, then the edges, else the face.
  const Eigen::Vector3d ab = b - a, ac = c - a, ap = p - a;
  const double d1 = ab.dot(ap), d2 = ac.dot(ap);
  if (d1 <= 0 && d2 <= 0) return ap.norm();
  const Eigen::Vector3d bp = p - b;
  const double d3 = ab.dot(bp), d4 = ac.dot(bp);
  if (d3 >= 0 && d4 <= d3) return bp.norm();
  const double vc = d1 * d4 - d3 * d2;
  if (vc <= 0 && d1 >= 0 && d3 <= 0) return (p - (a + ab * (d1 / (d1 - d3)))).norm();
  const Eigen::Vector3d cp = p - c;
  const double d5 = ab.dot(cp), d6 = ac.dot(cp);
  if (d6 >= 0 && d5 <= d6) return cp.norm();
  const double vb = d5 * d2 - d1 * d6;
  if (vb <= 0 && d2 >= 0 && d6 <= 0) return (p - (a + ac * (d2 / (d2 - d6)))).norm();
  const double va = d3 * d6 - d5 * d4;
  if (va <= 0 && (d4 - d3) >= 0 && (d5 - d6) >= 0) {
    return (p - (b + (c - b) * ((d4 - d3) / ((d4 - d3) + (d5 - d6))))).norm();
  }
  const double denom = 1.0 / (va + vb + vc);
  return (p - (a + ab * (vb * denom) + ac * (vc * denom))).norm();
}

std::vector<Eigen::Vector3d> SampleSurface(const io::TriangleMesh& mesh, double area_per_sample,
                                           uint64_t seed) {
  std::vector<double> cumulative;
  cumulative.reserve(mesh.faces.size());
  double total = 0;
  for (const auto& f : mesh.faces) {
    const Eigen::Vector3d a = mesh.vertices[f[0]].cast<double>(), b = mesh.vertices[f[1]].cast<double>(),
                          c = mesh.vertices[f[2]].cast<double>();
    total += 0.5 * (b - a).cross(c - a).norm();
    cumulative.push_back(total);
  }
  std::vector<Eigen::Vector3d> samples;
  if (total <= 0 || area_per_sample <= 0) return samples;
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> unit(0.0, 1.0);
  const size_t n = static_cast<size_t>(std::ceil(total / area_per_sample));
  samples.reserve(n);
  for (size_t i = 0; i < n; ++i) {
    const double r = unit(rng) * total;
    const size_t k = std::min<size_t>(
        std::lower_bound(cumulative.begin(), cumulative.end(), r) - cumulative.begin(), mesh.faces.size() - 1);
    const auto& f = mesh.faces[k];
    double s = unit(rng), t = unit(rng);
    if (s + t > 1) {
      s = 1 - s;
      t = 1 - t;
    }
    const Eigen::Vector3d a = mesh.vertices[f[0]].cast<double>();
    samples.push_back(a + s * (mesh.vertices[f[1]].cast<double>() - a) +
                      t * (mesh.vertices[f[2]].cast<double>() - a));
  }
  return samples;
}

MeshProximity::MeshProximity(const io::TriangleMesh& mesh, double radius) : mesh_(mesh), cell_(radius) {
  for (size_t k = 0; k < mesh.faces.size(); ++k) {
    Eigen::Vector3f lo = mesh.vertices[mesh.faces[k][0]], hi = lo;
    for (int v : mesh.faces[k]) {
      lo = lo.cwiseMin(mesh.vertices[v]);
      hi = hi.cwiseMax(mesh.vertices[v]);
    }
    const Eigen::Vector3i c0 = (lo.cast<double>() / cell_).array().floor().cast<int>();
    const Eigen::Vector3i c1 = (hi.cast<double>() / cell_).array().floor().cast<int>();
    for (int x = c0.x(); x <= c1.x(); ++x) {
      for (int y = c0.y(); y <= c1.y(); ++y) {
        for (int z = c0.z(); z <= c1.z(); ++z) cells_[Key({x, y, z})].push_back(static_cast<int>(k));
      }
    }
  }
}

uint64_t MeshProximity::Key(const Eigen::Vector3i& c) const {
  return PackVoxelKey(c.x(), c.y(), c.z());
}

double MeshProximity::Distance(const Eigen::Vector3d& p) const {
  const Eigen::Vector3i c = (p / cell_).array().floor().cast<int>();
  double best = std::numeric_limits<double>::infinity();
  for (int dx = -1; dx <= 1; ++dx) {
    for (int dy = -1; dy <= 1; ++dy) {
      for (int dz = -1; dz <= 1; ++dz) {
        const auto it = cells_.find(Key(c + Eigen::Vector3i(dx, dy, dz)));
        if (it == cells_.end()) continue;
        for (int k : it->second) {
          const auto& f = mesh_.faces[k];
          best = std::min(best, PointTriangleDistance(p, mesh_.vertices[f[0]].cast<double>(),
                                                      mesh_.vertices[f[1]].cast<double>(),
                                                      mesh_.vertices[f[2]].cast<double>()));
        }
      }
    }
  }
  return best <= cell_ ? best : std::numeric_limits<double>::infinity();
}

}  // namespace tether::eval
