#pragma once
// A simulated robot folder's scan as the frontend's keyframes hold it: in the base frame.

#include <cstdint>
#include <vector>

#include <Eigen/Core>

#include "absl/status/statusor.h"
#include "common/io/scan_source.h"

namespace tether::bench {

inline absl::StatusOr<std::vector<Eigen::Vector3d>> ScanPointsInBase(const io::ScanSource& source, uint64_t k) {
  auto scan = source.Read(k);
  if (!scan.ok()) return scan.status();
  std::vector<Eigen::Vector3d> points;
  points.reserve(scan->points.size());
  for (const Eigen::Vector3f& p : scan->points) points.push_back(source.T_base_sensor() * p.cast<double>());
  return points;
}

}  // namespace tether::bench
