#pragma once
// 3D occupancy as an OctoMap octree (Hornung et al. 2013), written as the library's compact
// binary .bt (maximum-likelihood free/occupied per leaf), which octovis and ROS octomap_server
// read. Scans are inserted as rays from the sensor origin with the same inverse sensor model as
// the 2D grid; OctoMap keeps log-odds with a prior of 0.5, so other priors are refused.

#include <memory>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "absl/status/statusor.h"
#include "common/mapping/occupancy_grid.h"

namespace tether::mapping {

struct OctreeStats {
  size_t leaves = 0, occupied_leaves = 0;
  size_t memory_bytes = 0;
};

class OctreeMap {
 public:
  // InvalidArgument for a model OctoMap cannot represent.
  static absl::StatusOr<std::unique_ptr<OctreeMap>> Create(double resolution_m,
                                                           const InverseSensorModel& model,
                                                           double max_range_m = -1.0);
  ~OctreeMap();

  void InsertScan(const Eigen::Vector3d& origin, const std::vector<Eigen::Vector3d>& points_map);
  // Occupancy probability at a map point; the prior where unobserved.
  double Probability(const Eigen::Vector3d& p) const;
  OctreeStats Stats() const;
  absl::Status WriteBinary(const std::string& path) const;

 private:
  struct Impl;
  explicit OctreeMap(std::unique_ptr<Impl> impl);
  std::unique_ptr<Impl> impl_;
};

}  // namespace tether::mapping
