#pragma once
// Reconstruction quality against a reference surface, as the usual TSDF evaluations state it:
// accuracy is the distance of each reconstructed vertex to the true surface; completeness is the
// share of points sampled uniformly over the true surface that lie within a tolerance of the
// reconstruction.

#include <cstdint>
#include <unordered_map>
#include <vector>

#include <Eigen/Core>

#include "common/eval/trajectory_metrics.h"  // Statistics, Summarize
#include "common/io/mesh_io.h"

namespace tether::eval {

// Exact distance from p to the triangle (a, b, c) (Ericson, Real-Time Collision Detection, 5.1.5).
double PointTriangleDistance(const Eigen::Vector3d& p, const Eigen::Vector3d& a,
                             const Eigen::Vector3d& b, const Eigen::Vector3d& c);

// Points on the mesh's triangles, area-uniform, one per `area_per_sample` square metres on
// average (seeded, deterministic).
std::vector<Eigen::Vector3d> SampleSurface(const io::TriangleMesh& mesh, double area_per_sample,
                                           uint64_t seed);

// Distances to a mesh of small triangles (a reconstruction) within a search radius: triangles
// are hashed into cubic cells of that size, a query looks at the 27 cells around it.
class MeshProximity {
 public:
  MeshProximity(const io::TriangleMesh& mesh, double radius);
  // The distance to the nearest triangle, or +infinity when none is within the radius.
  double Distance(const Eigen::Vector3d& p) const;

 private:
  uint64_t Key(const Eigen::Vector3i& cell) const;
  const io::TriangleMesh& mesh_;
  double cell_;
  std::unordered_map<uint64_t, std::vector<int>> cells_;
};

}  // namespace tether::eval
