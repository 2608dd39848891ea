#pragma once
// Indoor worlds for the LiDAR simulator: axis-aligned boxes (walls, furniture, shelves),
// vertical cylinders (pillars) and a floor and ceiling, with a uniform 2D grid over the floor
// plan so that a ray only tests the primitives of the cells it crosses (Amanatides & Woo,
// "A fast voxel traversal algorithm for ray tracing", 1987).

#include <string>
#include <vector>

#include <Eigen/Core>

#include "absl/status/status.h"
#include "common/io/mesh_io.h"

namespace tether::sim {

struct Box {
  Eigen::Vector3d min, max;
};

struct Cylinder {
  Eigen::Vector2d center;
  double radius = 0.0;
  double z_min = 0.0, z_max = 0.0;
};

// Distance along unit `dir` to the side of a vertical cylinder, or +infinity.
double RayCylinderDistance(const Cylinder& c, const Eigen::Vector3d& origin,
                           const Eigen::Vector3d& dir);

class World {
 public:
  World() = default;
  World(std::vector<Box> boxes, std::vector<Cylinder> cylinders, double floor_z, double ceiling_z);

  // Distance along the unit direction `dir` to the first surface, or a value > max_range.
  double Raycast(const Eigen::Vector3d& origin, const Eigen::Vector3d& dir, double max_range) const;

  // The same answer by testing every primitive, without the grid (a reference for tests).
  double RaycastBruteForce(const Eigen::Vector3d& origin, const Eigen::Vector3d& dir,
                           double max_range) const;

  // True when some primitive meets the box [lo, hi] x [z_lo, z_hi] (floor and ceiling aside):
  // the ground truth of an occupancy cell.
  bool Occupied(const Eigen::Vector2d& lo, const Eigen::Vector2d& hi, double z_lo, double z_hi) const;

  // True when a disc of `radius` at height range [z0, z1] around (x, y) touches no primitive.
  bool IsFree(const Eigen::Vector2d& xy, double radius) const;

  const std::vector<Box>& boxes() const { return boxes_; }
  const std::vector<Cylinder>& cylinders() const { return cylinders_; }
  Eigen::Vector2d min_xy() const { return min_xy_; }
  Eigen::Vector2d max_xy() const { return max_xy_; }

  // Triangle mesh of every surface (boxes, 24-sided cylinders, floor and ceiling), and the same
  // written as binary PLY.
  io::TriangleMesh Mesh() const;
  absl::Status WriteMeshPly(const std::string& path) const;

  // Exact distance from p to the nearest surface (box faces, cylinder sides, floor and ceiling
  // over the floor plan); the reference for reconstruction accuracy.
  double SurfaceDistance(const Eigen::Vector3d& p) const;

 private:
  void BuildGrid();
  double HitPrimitive(int id, const Eigen::Vector3d& o, const Eigen::Vector3d& d) const;

  std::vector<Box> boxes_;
  std::vector<Cylinder> cylinders_;
  double floor_z_ = 0.0, ceiling_z_ = 3.0;
  Eigen::Vector2d min_xy_ = Eigen::Vector2d::Zero(), max_xy_ = Eigen::Vector2d::Zero();
  double cell_ = 1.0;
  int nx_ = 0, ny_ = 0;
  std::vector<std::vector<int>> cells_;  // primitive ids: boxes first, then cylinders
};

}  // namespace tether::sim
