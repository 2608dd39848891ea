#pragma once
// Scan registration in the AICP style: point-to-point, point-to-plane or GICP Gauss-Newton
// with a robust kernel, correspondences trimmed by distance, the overlap they imply,
// alignability from the Hessian's eigenvalues, and the information matrix of the result.
//
// Perturbations are on the right, T <- T Exp(delta), delta = [dt; dtheta] (metres, radians):
// the information matrix is that of delta, in [translation; rotation] order.

#include <memory>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "common/geometry.h"

namespace tether::registration {

enum class Method { kPointToPoint, kPointToPlane, kGicp };

struct RegistrationConfig {
  Method method = Method::kGicp;
  double max_correspondence_m = 1.0;
  int max_iterations = 50;
  double translation_tolerance_m = 1e-4;   // converged when a step is smaller than both
  double rotation_tolerance_rad = 1e-5;
  int covariance_neighbors = 10;  // k for normals and GICP covariances (as small_gicp; 20 cost
                                  // ~25 % more time on the shared pairs, no better accuracy)
  double robust_kernel_m = 0.25;           // Geman-McClure scale
  double degenerate_ratio = 0.02;          // alignability below this flags a degenerate direction
  // Length over which residuals are treated as correlated when the information is computed
  // (0: every point independent). See Align().
  double information_correlation_m = 0.0;
  int num_threads = 2;
  // Planar scans (2D LiDAR, z = 0): point-to-line in the plane, estimating x, y and yaw only.
  bool planar = false;
};

// A cloud ready for registration: points, a search index, and per-point covariances
// (plane-regularised, Segal et al. 2009) and normals.
class PreparedCloud {
 public:
  // Planar clouds get in-plane normals (of the neighbours' xy scatter) and no GICP model.
  PreparedCloud(std::vector<Eigen::Vector3d> points, int covariance_neighbors, int num_threads,
                bool planar = false);
  ~PreparedCloud();
  const std::vector<Eigen::Vector3d>& points() const { return points_; }
  const std::vector<Eigen::Matrix3d>& covariances() const { return covariances_; }
  const std::vector<Eigen::Vector3d>& normals() const { return normals_; }
  const class PointIndex& index() const { return *index_; }

 private:
  std::vector<Eigen::Vector3d> points_;
  std::vector<Eigen::Matrix3d> covariances_;
  std::vector<Eigen::Vector3d> normals_;
  std::unique_ptr<class PointIndex> index_;
};

// Centroid of the points in each voxel of edge `voxel_m` (order follows first appearance).
std::vector<Eigen::Vector3d> VoxelDownsample(const std::vector<Eigen::Vector3d>& points,
                                             double voxel_m);

struct RegistrationResult {
  Pose3 T_target_source;
  bool converged = false;
  int iterations = 0;
  size_t num_inliers = 0;
  double inlier_ratio = 0.0;  // inliers / source points
  double overlap = 0.0;       // source points with a target point within the max distance
  double rmse_m = 0.0;        // of the inlier distances
  // AICP alignability: smallest over largest eigenvalue of the translational block of the
  // Hessian; below degenerate_ratio the motion along degenerate_direction is not observed.
  double alignability = 0.0;
  bool degenerate = false;
  Eigen::Vector3d degenerate_direction = Eigen::Vector3d::Zero();
  // Hessian / residual variance, [t; r]. Planar: only x, y and yaw (indices 0, 1, 5) are
  // filled; PlanarInformation() gives that 3x3 block.
  Matrix6d information = Matrix6d::Zero();
  double seconds = 0.0;
};

// The (x, y, yaw) block of a planar result's information.
Eigen::Matrix3d PlanarInformation(const RegistrationResult& result);

RegistrationResult Align(const PreparedCloud& source, const PreparedCloud& target,
                         const Pose3& T_target_source_guess, const RegistrationConfig& config);

}  // namespace tether::registration
