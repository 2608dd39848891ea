#pragma once
// Nearest-neighbour queries on a fixed 3D point set (a k-d tree; nanoflann stays out of this
// header so that it is compiled once).

#include <memory>
#include <vector>

#include <Eigen/Core>

namespace tether::registration {

class PointIndex {
 public:
  explicit PointIndex(const std::vector<Eigen::Vector3d>& points);
  ~PointIndex();
  PointIndex(const PointIndex&) = delete;
  PointIndex& operator=(const PointIndex&) = delete;

  // Index of the nearest point and its squared distance; false when the set is empty.
  bool Nearest(const Eigen::Vector3d& query, size_t* index, double* squared_distance) const;
  // Up to k nearest points, nearest first.
  void KNearest(const Eigen::Vector3d& query, size_t k, std::vector<size_t>* indices,
                std::vector<double>* squared_distances) const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace tether::registration
