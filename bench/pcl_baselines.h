#pragma once
// PCL 1.13's registrations, run with the same inputs and parameters as ours so that the
// registration benchmark can print both side by side. Only pcl_baselines.cc includes PCL.

#include <string>
#include <vector>

#include <Eigen/Core>

namespace tether::bench {

struct PclRun {
  Eigen::Matrix4d T_target_source = Eigen::Matrix4d::Identity();
  bool converged = false;
  double seconds = 0.0;  // voxel grid, normals (point-to-plane), alignment
};

// method: "point" (IterativeClosestPoint), "plane" (IterativeClosestPointWithNormals, normals
// from 20 neighbours), "gicp" (GeneralizedIterativeClosestPoint).
PclRun RunPcl(const std::string& method, const std::vector<Eigen::Vector3d>& source,
              const std::vector<Eigen::Vector3d>& target, double voxel_m,
              double max_correspondence_m, int max_iterations);

}  // namespace tether::bench
