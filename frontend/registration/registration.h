#pragma once
// Scan registration in the AICP style: point-to-point, point-to-plane or GICP Gauss-Newton
// with a robust kernel, correspondences trimmed by distance, the overlap they imply,
// alignability from the Hessian's eigenvalues, and the information matrix of the result; and
// VGICP (Koide et al. 2021), GICP against a Gaussian voxel map of the target, whose
// correspondence is a hash lookup instead of a nearest-neighbour search.
//
// Perturbations are on the right, T <- T Exp(delta), delta = [dt; dtheta] (metres, radians):
// the information matrix is that of delta, in [translation; rotation] order.

#include <memory>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "common/geometry.h"

namespace tether::registration {

// kVgicp needs VoxelizedClouds (their Align overload); Align on PreparedClouds runs it as GICP.
enum class Method { kPointToPoint, kPointToPlane, kGicp, kVgicp };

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
  // Where the clouds were seen from, in their own frame (a keyframe cloud in the base frame:
  // the sensor's position there); 3D normals are turned to face it. With same_side_pairs_only
  // (3D, for clouds whose viewpoint is known: the keyframe odometry's, odometry/), a source
  // point is paired only with a target point whose surface faces the same way. A wall seen
  // from both sides (through a doorway) otherwise pairs each face with the other: on a
  // simulated 3D office run such loop closures came out 0.2 m and up to 2.4 deg off the true
  // relative pose with every method, even started from it, and their neighbours agreed.
  Eigen::Vector3d viewpoint = Eigen::Vector3d::Zero();
  bool same_side_pairs_only = false;
  // VGICP: the voxel edge of the target's Gaussian map (Koide et al.'s 1 m), and the edge of the
  // cells whose 3x3x3 block (1.5 m across) gives each point its covariance. On the shared pair
  // at 0.25 m voxels, cells of 0.25 / 0.4 / 0.5 / 0.6 m give 0.58 / 0.31 / 0.15 / 0.13 deg of
  // rotation error (`bench/registration --method vgicp`); 0.5 m is also what kNN with k = 10
  // reaches at that density.
  double vgicp_resolution_m = 1.0;
  double vgicp_covariance_cell_m = 0.5;
  // Target voxels each source point is paired with: 1 (the voxel it falls in) or 7 (and its
  // six face neighbours; Koide et al.'s DIRECT7).
  int vgicp_neighbours = 1;
  // Planar scans (2D LiDAR, z = 0): point-to-line in the plane, estimating x, y and yaw only.
  bool planar = false;
};

// A cloud ready for registration: points, a search index, and per-point covariances
// (plane-regularised, Segal et al. 2009) and normals.
class PreparedCloud {
 public:
  // Planar clouds get in-plane normals (of the neighbours' xy scatter) and no GICP model; 3D
  // normals face `viewpoint` (RegistrationConfig::viewpoint).
  PreparedCloud(std::vector<Eigen::Vector3d> points, int covariance_neighbors, int num_threads,
                bool planar = false, const Eigen::Vector3d& viewpoint = Eigen::Vector3d::Zero());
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

// A cloud ready for VGICP: points with covariances from their neighbourhood (the points in the
// 3x3x3 block of cells of edge cell_m around each, plane-regularised like PreparedCloud's) and
// the Gaussian voxel map of edge resolution_m (per voxel: the mean of its points and the mean of
// their covariances, as in fast_gicp's VGICP). No search tree is built.
class VoxelizedCloud {
 public:
  struct Voxel {
    Eigen::Vector3d mean;
    Eigen::Matrix3d covariance;
    int count;
  };
  VoxelizedCloud(std::vector<Eigen::Vector3d> points, double cell_m, double resolution_m, int num_threads);
  ~VoxelizedCloud();
  const std::vector<Eigen::Vector3d>& points() const { return points_; }
  // Points of one cell share their covariance.
  const Eigen::Matrix3d& covariance(size_t i) const { return cell_covariances_[cell_of_point_[i]]; }
  const std::vector<Voxel>& voxels() const { return voxels_; }
  // The index in voxels() of the voxel that contains p (with `offset`, of the voxel that many
  // voxels away), or -1.
  int32_t FindIndex(const Eigen::Vector3d& p, const Eigen::Vector3i& offset = Eigen::Vector3i::Zero()) const;

 private:
  std::vector<Eigen::Vector3d> points_;
  std::vector<int32_t> cell_of_point_;
  std::vector<Eigen::Matrix3d> cell_covariances_;
  std::vector<Voxel> voxels_;
  double inverse_resolution_;
  std::unique_ptr<class VoxelHashIndex> voxel_index_;
};

// Centroid of the points in each voxel of edge `voxel_m` (order follows first appearance;
// non-finite points are dropped). Large clouds are split over num_threads.
std::vector<Eigen::Vector3d> VoxelDownsample(const std::vector<Eigen::Vector3d>& points,
                                             double voxel_m, int num_threads = 1);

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

// Along a degenerate result's unobserved direction (degenerate_direction: in the source's
// frame, the right perturbation's) the registration only followed its guess or the noise (AICP).
// GuessAlongDirection moves T_target_source's translation there to the guess's;
// InformationWithPriorAlong replaces the information there by a prior of sigma_m: with u the
// direction in the perturbation's coordinates and Q = I - u u^T, Omega' = Q Omega Q + u u^T /
// sigma^2.
Pose3 GuessAlongDirection(const Pose3& T_target_source, const Eigen::Vector3d& direction_source,
                          const Pose3& guess);
Matrix6d InformationWithPriorAlong(const Matrix6d& information, const Eigen::Vector3d& direction_source,
                                   double sigma_m);

RegistrationResult Align(const PreparedCloud& source, const PreparedCloud& target,
                         const Pose3& T_target_source_guess, const RegistrationConfig& config);

// The share of the source's points that lie on the target's surface under T_target_source:
// the nearest target point is within max_distance_m and the source point within tolerance_m of
// its plane (|n . (T p - q)|; planar clouds: of its line). Unlike overlap, which counts any
// point within the correspondence distance, it tells a place from a look-alike: a corridor
// shifted by a few doors or turned end for end still pairs most points within a metre, but its
// door jambs, partitions and the rooms seen through the doors no longer lie on the target's
// surfaces.
double SurfaceAgreement(const PreparedCloud& source, const PreparedCloud& target,
                        const Pose3& T_target_source, double tolerance_m, double max_distance_m);

// VGICP (config.method is not consulted; planar is not supported). Each source point is paired
// with the target voxel that contains it and weighted by the square root of the voxel's point
// count; overlap is the share of source points that fall in a target voxel, and rmse_m their
// RMS distance to the voxel means.
RegistrationResult Align(const VoxelizedCloud& source, const VoxelizedCloud& target,
                         const Pose3& T_target_source_guess, const RegistrationConfig& config);

}  // namespace tether::registration
